"""The ircam service's shell: cv2.VideoCapture on a V4L2 device, a file or a URL.

`python -m services.ircam [--device DEV] [--config FILE]`. A V4L2 device gets the
config's controls (format, size, rate, auto exposure off, exposure, gain), each checked by
reading it back: one log line for each the device does not take. A file plays at its own
rate (or `file_fps`, or as fast as it decodes with `fast`), and once or in a loop.
"""

from __future__ import annotations

import argparse
import logging
import time

import cv2

from services.common.launch import params_file
from services.common.params import load_params
from services.common.source import SourceShell, SourceUnavailable
from services.ircam.logic import (
    Logic,
    control_outcome,
    device_node,
    fourcc_code,
    frame_due,
    missing_reason,
    parse_device,
    playback_fps,
    requested_controls,
    source_kind,
)

log = logging.getLogger("carmi.ircam")


def apply_controls(capture, p: dict, name: str) -> dict[str, float]:
    """Set the config's controls on a V4L2 capture; what each reads back afterwards."""
    code = fourcc_code(p["fourcc"])
    if code is not None and not capture.set(cv2.CAP_PROP_FOURCC, code):
        log.warning(
            "ircam: %s: fourcc: the device has no format %s: left as it is", name, p["fourcc"]
        )
    readback = {}
    for control, prop, value in requested_controls(p):
        accepted = bool(capture.set(prop, value))
        readback[control] = float(capture.get(prop))
        problem = control_outcome(control, value, accepted, readback[control])
        if problem:
            log.warning("ircam: %s: %s", name, problem)
    return readback


class CaptureSource:
    """Frames from one cv2.VideoCapture; `read()` gives the next one (paced for a file)."""

    def __init__(self, p: dict, factory=cv2.VideoCapture, clock=time.monotonic, sleep=time.sleep):
        self.p, self.clock, self.sleep = p, clock, sleep
        self.device = parse_device(p["device"])
        self.kind = source_kind(self.device)
        self.finished, self.loops, self.index = False, 0, 0
        reason = missing_reason(self.device, self.kind)
        if reason:
            raise SourceUnavailable(reason)
        backend = cv2.CAP_V4L2 if self.kind == "v4l2" else cv2.CAP_ANY
        target = device_node(self.device) if self.kind == "v4l2" else self.device
        self.capture = factory(target, backend)
        if not self.capture.isOpened():
            raise SourceUnavailable(
                f"OpenCV cannot open {self.describe()} (is it a camera or video?)"
            )
        self.controls = (
            apply_controls(self.capture, p, self.describe()) if self.kind == "v4l2" else {}
        )
        self.fps = (
            playback_fps(p, self.capture.get(cv2.CAP_PROP_FPS)) if self.kind == "file" else 0.0
        )
        self.start = self.last_frame = self.clock()
        self.size: tuple[int, int] | None = None

    def describe(self) -> str:
        return f"{self.kind} {self.device}"

    def read(self):
        ok, frame = self.capture.read()
        if not ok and self.kind == "file" and self.p["loop"] and self.index > 0:
            self.capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
            self.loops, self.index, self.start = self.loops + 1, 0, self.clock()
            ok, frame = self.capture.read()
        if not ok:
            return self._no_frame()
        if self.fps > 0:
            wait = frame_due(self.start, self.index, self.fps) - self.clock()
            if wait > 0:
                self.sleep(wait)
        self.index += 1
        self.last_frame = self.clock()
        self._note_size(frame)
        return frame

    def _no_frame(self):
        if self.kind == "file":
            self.finished = True
            return None
        if self.clock() - self.last_frame > float(self.p["lost_after_s"]):
            raise RuntimeError(f"no frame for {self.p['lost_after_s']} s")
        self.sleep(0.01)
        return None

    def _note_size(self, frame) -> None:
        size = (int(frame.shape[1]), int(frame.shape[0]))
        if size != self.size:
            log.info("ircam: %s gives %d x %d frames", self.describe(), *size)
            self.size = size

    def status(self) -> dict:
        return {
            "device": str(self.device),
            "kind": self.kind,
            "size": list(self.size) if self.size else None,
            "controls": self.controls,
            "playback_fps": self.fps,
            "loops": self.loops,
        }

    def close(self) -> None:
        self.capture.release()


def ircam_params(args: argparse.Namespace | None) -> dict:
    """Shipped defaults, the --config file's [params], then --device."""
    params = load_params("ircam", params_file(getattr(args, "config", None)))
    if getattr(args, "device", None):
        params["device"] = args.device
    return params


def make_shell(session, args: argparse.Namespace | None = None, *, factory=None, **kw):
    kw.pop("realtime", None)  # a source is free-running whatever the launcher says
    params = ircam_params(args)
    source = CaptureSource(params, factory or cv2.VideoCapture)
    return SourceShell(session, "ircam", Logic(params), source, **kw)


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--device", help="V4L2 device, index, file or URL (default: config)")
