"""Camera frames as the nodes take them from the bus."""

import numpy as np


def configured_depth_image(frame: dict, p: dict) -> np.ndarray:
    """The frame's depth image; ValueError naming both sizes if it is not the configured
    camera's `p["height"]` x `p["width"]` (tables made for one size must never half-use
    another: the shell counts the refusal)."""
    image = np.asarray(frame["image"])
    if image.shape != (p["height"], p["width"]):
        raise ValueError(f"depth image {image.shape} where {p['height']} x {p['width']}")
    return image
