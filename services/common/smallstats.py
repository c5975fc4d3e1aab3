"""Medians of the few values a frame gives (a vest's 2-16 blobs, their gaps and rows).

`np.median` costs 60-70 us a call on this machine whatever the size, most of it argument
handling; a frame of airmt's needed six. Sorting a Python list of a dozen floats costs a
couple of microseconds and gives the same value to the last bit: the middle one, or for an
even count the two middle ones added and halved, the operations numpy does.
"""

import numpy as np


def median(values) -> float:
    """The median of a non-empty sequence or array of numbers, as np.median gives it."""
    ordered = sorted(np.asarray(values, dtype=float).ravel().tolist())
    n = len(ordered)
    if n == 0:
        raise ValueError("median of no values")
    mid = n // 2
    return ordered[mid] if n % 2 else (ordered[mid - 1] + ordered[mid]) / 2


def column_medians(points) -> np.ndarray:
    """Per-column medians of a (k, d) array, k >= 1: np.median(points, axis=0)."""
    points = np.asarray(points, dtype=float)
    return np.array([median(column) for column in points.T])
