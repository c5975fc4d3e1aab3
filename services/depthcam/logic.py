"""depthcam: a depth camera's frames -> `kinect/depth` (uint16 mm) and `kinect/bodies`.

Pure logic: how an SDK's depth becomes millimetres in uint16 (0 = no return), how a skeleton
becomes a `kinect.bodies` item, and the frame a driver hands over ({"depth", "ir", "bodies"},
see drivers.py). The drivers (the SDKs, the recorded files) are I/O, in drivers.py.
"""

from __future__ import annotations

import numpy as np

from services.common.params import ParamLogic

MAX_BODIES = 6  # kinect.bodies holds at most six, as the Kinect tracks
UINT16_MAX = 65535


def depth_to_mm(depth) -> np.ndarray:
    """An SDK's depth (mm, float or integer) as uint16 mm: no return (NaN, inf, <= 0, or past
    what 16 bits hold) reads 0, as on the Kinect."""
    depth = np.asarray(depth)
    if depth.dtype == np.uint16:
        return np.ascontiguousarray(depth)
    value = depth.astype(np.float64)
    valid = np.isfinite(value) & (value > 0) & (value <= UINT16_MAX)
    return np.where(valid, np.rint(np.where(valid, value, 0)), 0).astype(np.uint16)


def depth_problem(depth) -> str | None:
    """Why a frame is not a depth image (the field and reason), or None."""
    if not isinstance(depth, np.ndarray):
        return f"depth: not an array ({type(depth).__name__})"
    if depth.ndim != 2 or min(depth.shape) == 0:
        return f"depth: shape {depth.shape}, expected rows x columns"
    if depth.dtype != np.uint16:
        return f"depth: dtype {depth.dtype}, expected uint16 mm"
    return None


def chest_mm(neck, torso) -> np.ndarray:
    """The chest joint from NiTE2's neck and torso (mm): their midpoint. NiTE2 has no spine-
    chest joint; the Kinect's lies between its neck and its mid-spine (NiTE's torso)."""
    return (np.asarray(neck, dtype=float) + np.asarray(torso, dtype=float)) / 2.0


def body_item(body_id: int, pixel, position_mm, tracked: bool) -> dict:
    """A kinect.bodies item: pixel [u, v] continuous depth-view px (the centre of column i
    is i + 0.5), position [x_right, y_up, z_forward] m from mm."""
    return {
        "id": int(body_id),
        "pixel": [float(pixel[0]), float(pixel[1])],
        "position": [float(c) / 1000.0 for c in position_mm],
        "chest_state": "tracked" if tracked else "inferred",
    }


def nite_pixel(depth_xy) -> list[float]:
    """NiTE2's depth coordinates (pixel indices, float) -> continuous pixels (+0.5)."""
    return [float(depth_xy[0]) + 0.5, float(depth_xy[1]) + 0.5]


def order_bodies(bodies: list[dict]) -> list[dict]:
    """Left to right in the depth view, at most MAX_BODIES (the nearest kept when more)."""
    nearest = sorted(bodies, key=lambda b: b["position"][2])[:MAX_BODIES]
    return sorted(nearest, key=lambda b: b["pixel"][0])


def mirror_depth(depth: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(depth[:, ::-1])


class Logic(ParamLogic):
    """{"frame": {"depth", "ir", "bodies"}} -> kinect/depth (and kinect/bodies when the driver
    gives bodies). A frame that is no depth image is dropped and counted."""

    name = "depthcam"

    def reset(self, seed: int = 0, overrides: dict | None = None) -> None:
        self.trial_params(overrides)
        self.dropped = 0

    def step(self, inputs: dict, t: float) -> dict:
        frame = inputs.get("frame") or {}
        depth = frame.get("depth")
        if depth_problem(depth) is not None:
            self.dropped += 1
            return {}
        width = depth.shape[1]
        mirrored = bool(self.p["mirror"])
        out = {"kinect/depth": {"image": mirror_depth(depth) if mirrored else depth}}
        bodies = frame.get("bodies")
        if bodies is not None:
            if mirrored:
                bodies = [mirror_body(b, width) for b in bodies]
            out["kinect/bodies"] = {"bodies": order_bodies(bodies)}
        return out


def mirror_body(body: dict, width: int) -> dict:
    """A body seen in a mirrored image: u -> W - u, x -> -x."""
    u, v = body["pixel"]
    x, y, z = body["position"]
    return {**body, "pixel": [float(width) - u, v], "position": [-x, y, z]}
