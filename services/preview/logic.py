"""Preview: camera frames -> compressed previews at a low rate, for monitors over Wi-Fi.

Pure logic: no Zenoh. A preview goes out when `rate_hz` allows (by the frames' own time, so
that lock-step runs are the same whatever the machine's speed): the IR frame as a JPEG,
the depth frame as a colour-mapped JPEG (a picture to look at) or as a lossless 16-bit PNG
(the millimetres themselves).
"""

import cv2
import numpy as np

from services.common.params import ParamLogic

FORMATS = ("jpeg", "png")
# a frame stamped within this of a whole period after the last preview is due (sensor
# stamps are rounded to the nanosecond)
DUE_SLACK_S = 1e-6


def due(t: float, last_t: float | None, rate_hz: float) -> bool:
    """A preview is due at t: the first, one a whole period after the last, or after time
    went back (a new trial, a replay started again). rate_hz <= 0: every frame."""
    if last_t is None or rate_hz <= 0 or t < last_t:
        return True
    return t - last_t >= 1.0 / rate_hz - DUE_SLACK_S


def encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return data.tobytes()


def encode_png16(depth_mm: np.ndarray, level: int) -> bytes:
    image = np.ascontiguousarray(depth_mm, dtype=np.uint16)
    ok, data = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, int(level)])
    if not ok:
        raise ValueError("PNG encoding failed")
    return data.tobytes()


def depth_colours(depth_mm: np.ndarray, max_mm: float) -> np.ndarray:
    """Depth -> 8-bit BGR through the turbo colour map, 0 mm (no return) black."""
    scaled = np.clip(np.asarray(depth_mm, dtype=np.float32) * (255.0 / max_mm), 0, 255)
    colours = cv2.applyColorMap(scaled.astype(np.uint8), cv2.COLORMAP_TURBO)
    colours[np.asarray(depth_mm) == 0] = 0
    return colours


def preview(image: np.ndarray, fmt: str, encoding: str, data: bytes, **extra) -> dict:
    height, width = image.shape[:2]
    return {"format": fmt, "encoding": encoding, "width": width, "height": height, "data": data,
            **extra}  # fmt: skip


class Logic(ParamLogic):
    """`airmt/frame`, `kinect/depth` -> `preview/ir`, `preview/depth` at `rate_hz`."""

    name = "preview"

    def __init__(self, params: dict | None = None):
        # the service's life: empty frames (0 pixels), which no encoder takes
        self.counters = {"empty_frame": 0}
        super().__init__(params)

    def reset(self, seed: int = 0, overrides: dict | None = None) -> None:
        p = self.trial_params(overrides)
        if p["depth_format"] not in FORMATS:
            raise ValueError(f"preview: depth_format {p['depth_format']!r} not one of {FORMATS}")
        self.last_t: dict[str, float | None] = {"preview/ir": None, "preview/depth": None}

    def snapshot(self):
        """What a step may change, to put back when it raised (see ServiceShell)."""
        return dict(self.last_t)

    def restore(self, saved) -> None:
        self.last_t = saved

    def ir_preview(self, image: np.ndarray) -> dict:
        return preview(image, "jpeg", "mono8", encode_jpeg(image, self.p["ir_quality"]))

    def depth_preview(self, depth_mm: np.ndarray) -> dict:
        p = self.p
        if p["depth_format"] == "png":
            return preview(depth_mm, "png", "mono16", encode_png16(depth_mm, p["png_compression"]))
        colours = depth_colours(depth_mm, p["depth_max_mm"])
        data = encode_jpeg(colours, p["depth_quality"])
        return preview(depth_mm, "jpeg", "bgr8", data, depth_max_mm=float(p["depth_max_mm"]))

    def step(self, inputs: dict, t: float) -> dict:
        out = {}
        for topic, source, make in (
            ("preview/ir", "airmt/frame", self.ir_preview),
            ("preview/depth", "kinect/depth", self.depth_preview),
        ):
            frame = inputs.get(source)
            if frame is None or not due(t, self.last_t[topic], self.p["rate_hz"]):
                continue
            image = np.asarray(frame["image"])
            if image.size == 0:  # OpenCV's encoders raise on it: nothing to show
                self.counters["empty_frame"] += 1
                continue
            out[topic] = make(image)
            self.last_t[topic] = t
        return out
