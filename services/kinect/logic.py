"""Kinect: depth frame (uint16 mm) -> column means (eq 13) -> depth repulsion D' (eq 14).

Speed: the means are a masked sum done by hand (the sum of each column and the count of
its nonzero pixels), not `np.ma`, so a 512 x 424 frame takes well under a millisecond.
"""

from __future__ import annotations

import math

import numpy as np

from services.common.forces import REPULSIVE, inverse_square_force
from services.common.frames import configured_depth_image
from services.common.optics import focal_px
from services.common.params import ParamLogic


def depth_column_means(depth_mm: np.ndarray, top: int, bottom: int, far_m: float) -> np.ndarray:
    """Eq 13: D_i = mean of column i over rows [top, H - bottom), 0 (invalid) left out, in m.

    Readings beyond `far_m` (the Kinect v2's reliable limit, 4.5 m; it reports to about
    8 m) count as `far_m`: left out, a far wall would leave a column's mean to whatever
    near pixels it has, so a person standing in front of the wall would make her column
    read farther. A column without one valid pixel reads as `far_m` (choice).
    """
    rows = depth_mm[top : depth_mm.shape[0] - bottom]
    rows = np.minimum(rows, np.uint16(round(far_m * 1000.0)))
    total = rows.sum(axis=0, dtype=np.int64)
    count = np.count_nonzero(rows, axis=0)
    means = np.full(total.shape, float(far_m))
    seen = count > 0
    means[seen] = total[seen] / count[seen] / 1000.0
    return means


def floor_trim_rows(height: int, vfov: float, camera_height_m: float, far_m: float) -> int:
    """Bottom rows whose centre sees the floor nearer than far_m (a level camera, pinhole).

    The floor at forward distance z shows at v = H/2 + f_v * h / z; the bottom trim should
    be at least this, so the column means weigh obstacles, not the floor (paper: trims leave
    out "objects too low").
    """
    first = height / 2.0 + focal_px(height, vfov) * camera_height_m / far_m - 0.5
    return int(height - math.ceil(first))


def cell_edges(columns: int, cells: int) -> np.ndarray:
    """First column of each of `cells` near-equal groups of `columns` columns."""
    return (np.arange(cells) * columns) // cells


def average_cells(values: np.ndarray, cells: int) -> np.ndarray:
    """Average neighbouring entries of `values` into `cells` cells (identity when equal)."""
    values = np.asarray(values, dtype=float)
    if cells == len(values):
        return values
    edges = cell_edges(len(values), cells)
    return np.add.reduceat(values, edges) / np.diff(np.append(edges, len(values)))


def depth_repulsion(means_m: np.ndarray, d_min_m: float) -> np.ndarray:
    """Eq 14: D'_i = -c_D / D_i^2 with c_D = d_min^2; D is held at >= d_min so D' >= -1."""
    c_d = d_min_m**2
    return inverse_square_force(
        np.maximum(np.asarray(means_m, dtype=float), d_min_m), c_d, REPULSIVE
    )


class Logic(ParamLogic):
    """`kinect/depth` -> `kinect/depth_array`."""

    name = "kinect"

    def depth_array(self, depth_mm: np.ndarray) -> dict:
        p = self.p
        means = depth_column_means(depth_mm, p["top_trim"], p["bottom_trim"], p["far_m"])
        means = average_cells(means, p["cells"])
        return {"means_m": means, "repulsion": depth_repulsion(means, p["d_min_m"])}

    def step(self, inputs: dict, t: float) -> dict:
        frame = inputs.get("kinect/depth")
        if frame is None:
            return {}
        image = configured_depth_image(frame, self.p)
        return {"kinect/depth_array": self.depth_array(image)}
