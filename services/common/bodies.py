"""The depth camera's bodies (`kinect/bodies`) as the locker and the depth node read them."""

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
