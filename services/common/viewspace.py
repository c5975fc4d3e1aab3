"""View spaces (paper eq 1-2): raw pixels of a camera image and their midpoint frame.

Both cameras' pixels start at the top-left corner; the paper moves the origin to the image
centre so that the IR marker and the depth camera's bodies can be compared (eq 4-8).
"""

import numpy as np


def midpoint_origin(width: float, height: float) -> np.ndarray:
    """Eq 1: the midpoint-adjusted origin O = (W/2, H/2) of a W x H view."""
    return np.array([width / 2.0, height / 2.0])


def to_midpoint_frame(points, origin) -> np.ndarray:
    """Eq 2: raw pixels (k, 2) -> midpoint frame p' = p - O (x grows right, y grows down)."""
    return np.asarray(points, dtype=float).reshape(-1, 2) - np.asarray(origin, dtype=float)
