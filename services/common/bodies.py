"""The depth camera's bodies (`kinect/bodies`) as the locker and the depth node read them."""

import math

import numpy as np

from services.common.optics import pixel_to_bearing
from services.common.viewspace import midpoint_origin, to_midpoint_frame


def body_range(position) -> float:
    """Range (m) of a camera-frame position [x_right, y_up, z_forward]: its norm."""
    return float(np.linalg.norm(np.asarray(position, dtype=float)))


def normalise_bodies(bodies, width: int, height: int, hfov: float) -> list[dict]:
    """Each body with `offset` (midpoint-frame pixel, eq 2), `range_m`, `bearing` (+ left)
    and `chest_state` (`tracked` when the camera did not say)."""
    origin = midpoint_origin(width, height)
    out = []
    for body in bodies or []:
        u, v = (float(x) for x in body["pixel"])
        out.append(
            {
                "id": int(body["id"]),
                "pixel": [u, v],
                "offset": to_midpoint_frame([u, v], origin)[0].tolist(),
                "range_m": body_range(body["position"]),
                "bearing": pixel_to_bearing(u, width, hfov),
                "chest_state": body.get("chest_state", "tracked"),
            }
        )
    return out


def camera_xy(pose, head: float, forward_m: float) -> tuple[float, float, float]:
    """Camera (x, y) in odom and the yaw of the head's axis."""
    yaw = pose[2] + head
    return pose[0] + forward_m * math.cos(yaw), pose[1] + forward_m * math.sin(yaw), yaw


def body_near(body: dict, max_m: float) -> bool:
    """A body no farther than max_m ahead or aside (the ones `bodies_xy` places)."""
    return abs(body["position"][0]) <= max_m and abs(body["position"][2]) <= max_m


def bodies_xy(bodies, pose, head: float, forward_m: float, max_m: float) -> np.ndarray:
    """Odom (x, y) of each body's chest (M, 2) from its camera-frame [x_right, y_up, z_fwd],
    the bodies farther than max_m ahead or aside left out (body_near: farther than the
    grid's side a body clears nothing, and at 1e300 m its squares overflowed)."""
    near = [b for b in bodies if body_near(b, max_m)]
    if not near:
        return np.zeros((0, 2))
    cx, cy, yaw = camera_xy(pose, head, forward_m)
    pos = np.asarray([b["position"] for b in near], dtype=float)
    fwd, left = pos[:, 2], -pos[:, 0]
    x = cx + fwd * math.cos(yaw) - left * math.sin(yaw)
    y = cy + fwd * math.sin(yaw) + left * math.cos(yaw)
    return np.stack([x, y], axis=1)
