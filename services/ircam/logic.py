"""ircam: the IR camera's frames -> `airmt/frame` (8-bit grey, the camera's own resolution).

Pure logic: what a device name means, which V4L2 controls the config asks for and whether
the device took them, how a file is paced, and how a captured frame becomes the grey image
airmt reads. The capture itself (cv2.VideoCapture) is opened by the shell (service.py).
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from services.common.params import ParamLogic

# The V4L2 controls the marker needs, in the order they are set: the pixel format and size
# first (they may reset the others), auto exposure off before the exposure itself.
CONTROLS = (
    ("width", cv2.CAP_PROP_FRAME_WIDTH),
    ("height", cv2.CAP_PROP_FRAME_HEIGHT),
    ("fps", cv2.CAP_PROP_FPS),
    ("auto_exposure", cv2.CAP_PROP_AUTO_EXPOSURE),
    ("exposure", cv2.CAP_PROP_EXPOSURE),
    ("gain", cv2.CAP_PROP_GAIN),
)


def parse_device(text) -> int | str:
    """A config's device: "0" -> index 0 (/dev/video0), anything else a path or URL."""
    text = str(text).strip()
    return int(text) if text.isdigit() else text


def source_kind(device: int | str) -> str:
    """'v4l2' (an index or a /dev node), 'stream' (a URL) or 'file' (anything else)."""
    if isinstance(device, int) or device.startswith("/dev/"):
        return "v4l2"
    return "stream" if "://" in device else "file"


def device_node(device: int | str) -> str:
    """The /dev node a V4L2 device name stands for."""
    return f"/dev/video{device}" if isinstance(device, int) else device


def missing_reason(device: int | str, kind: str) -> str | None:
    """Why `device` cannot be opened before OpenCV is asked (its own warnings are noise), or
    None when it may be there (a URL is only known by trying)."""
    if kind == "stream":
        return None
    path = Path(device_node(device))
    if not path.exists():
        if kind == "v4l2":
            return (
                f"no V4L2 device {path} (plug the IR camera in; deploy/install.sh with"
                " CARMI_IRCAM_USB=vendor:product names it /dev/carmi-ircam; or set device in"
                " the [params] of ircam's config)"
            )
        return f"no such file {path} (set device in the [params] of ircam's config)"
    return None


def requested_controls(p: dict) -> list[tuple[str, int, float]]:
    """(name, OpenCV property, value) of every control the config sets; < 0 or 0 leaves one
    as the device has it (0 only for the size and rate, where 0 is no value at all)."""
    out = []
    for name, prop in CONTROLS:
        value = float(p[name])
        unset = value <= 0 if name in ("width", "height", "fps") else value < 0
        if not unset:
            out.append((name, prop, value))
    return out


def control_outcome(name: str, asked: float, accepted: bool, readback: float) -> str | None:
    """None when the device took `asked` (read back within 1 % or 1 unit), else the log line.

    A device without the control refuses it (accepted False) or reads back -1 or 0; a device
    that has it may round it to its own steps, which counts as taken.
    """
    if accepted and math.isfinite(readback) and abs(readback - asked) <= max(1.0, 0.01 * asked):
        return None
    if not accepted:
        return f"{name}: the device has no such control (asked {asked:g}): left as it is"
    return f"{name}: asked {asked:g}, the device reads back {readback:g}: left as it reads"


def fourcc_code(text: str) -> int | None:
    """OpenCV's code of a four-character pixel format ("GREY", "Y800", "MJPG"), None for ""."""
    text = str(text)
    if not text:
        return None
    if len(text) != 4:
        raise ValueError(f"fourcc {text!r}: four characters expected")
    return cv2.VideoWriter_fourcc(*text)


def frame_due(start: float, index: int, fps: float) -> float:
    """When frame `index` (0 first) of a file played at `fps` is due, on start's clock."""
    return start + index / fps


def playback_fps(p: dict, file_fps: float) -> float:
    """The rate a file plays at: the config's file_fps, else the file's own; 0 = no pacing
    (the `fast` option, or a file that states no rate)."""
    if p["fast"]:
        return 0.0
    fps = float(p["file_fps"]) or float(file_fps)
    return fps if math.isfinite(fps) and fps > 0 else 0.0


def to_grey(frame: np.ndarray | None, shift: int) -> np.ndarray | None:
    """A captured frame as 8-bit grey (rows, columns), or None when it is not an image.

    OpenCV hands colour as BGR (a grey file decodes to three equal channels: their weighted
    sum is the grey value again); a 16-bit IR format (Y16) keeps its top bits (>> shift).
    """
    if frame is None or frame.size == 0 or frame.ndim not in (2, 3):
        return None
    if frame.ndim == 3:
        if frame.shape[2] == 1:
            frame = frame[:, :, 0]
        elif frame.shape[2] in (3, 4):
            code = cv2.COLOR_BGR2GRAY if frame.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
            frame = cv2.cvtColor(frame, code)
        else:
            return None
    if frame.dtype == np.uint16:
        frame = (frame >> shift).clip(0, 255).astype(np.uint8)
    if frame.dtype != np.uint8:
        return None
    return np.ascontiguousarray(frame)


class Logic(ParamLogic):
    """{"frame": captured image} -> {"airmt/frame": {"image": grey}}; a frame that is no image
    is dropped and counted (never half-used)."""

    name = "ircam"

    def reset(self, seed: int = 0, overrides: dict | None = None) -> None:
        self.trial_params(overrides)
        self.dropped = 0

    def step(self, inputs: dict, t: float) -> dict:
        grey = to_grey(inputs.get("frame"), int(self.p["y16_shift"]))
        if grey is None:
            self.dropped += 1
            return {}
        return {"airmt/frame": {"image": grey}}
