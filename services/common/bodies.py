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


def bodies_xy(bodies, pose, head: float, forward_m: float, max_m: float) -> np.ndarray:
    """Odom (x, y) of each body's chest (M, 2) from its camera-frame [x_right, y_up, z_fwd],
    the bodies farther than max_m ahead or aside left out."""
    if not bodies:
        return np.zeros((0, 2))
    yaw = pose[2] + head
    cx, cy = pose[0] + forward_m * math.cos(yaw), pose[1] + forward_m * math.sin(yaw)
    pos = np.asarray([b["position"] for b in bodies], dtype=float)
    # farther than the grid's side a body clears nothing; at 1e300 m its squares overflowed
    near = (np.abs(pos[:, 0]) <= max_m) & (np.abs(pos[:, 2]) <= max_m)
    fwd, left = pos[near, 2], -pos[near, 0]
    x = cx + fwd * math.cos(yaw) - left * math.sin(yaw)
    y = cy + fwd * math.sin(yaw) + left * math.cos(yaw)
    return np.stack([x, y], axis=1)
