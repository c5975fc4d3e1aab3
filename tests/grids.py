"""Grids the state machine's tests hand it as `mapper/grid`."""

import numpy as np

FREE, UNKNOWN = 0, 255


def uniform_grid(value: int = FREE, centre=(0.0, 0.0), size_m: float = 10.0, res: float = 0.05):
    """A square grid of one cost round `centre` (odom frame), the robot at its centre."""
    n = int(round(size_m / res))
    return {
        "origin": [centre[0] - size_m / 2, centre[1] - size_m / 2],
        "resolution": res,
        "frame": "odom",
        "width": n,
        "height": n,
        "robot": [centre[0], centre[1], 0.0],
        "cells": np.full((n, n), value, dtype=np.uint8),
        "top": np.zeros((n, n), dtype=np.uint8),
    }
