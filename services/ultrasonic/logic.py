"""Ultrasonic ring -> head-aligned perimeter array (eq 15-16) -> perimeter repulsion (eq 17).

Geometry. Sensor i sits at body bearing i * 45 deg (0 front, 2 left, 4 back, 6 right;
bearings + left). Cell i of the n-cell array has the head-frame bearing phi_i of the depth
camera's column centre u = (i + 0.5) * W / n through its pinhole (so cell 0 is the left
edge of the view). Eq 15: the cell takes the range of the sensor whose sector covers the
body bearing phi_i + head_angle + k_R. A sector is +-22.5 deg around its sensor, i.e. the
nearest sensor by bearing, so the ring covers the whole circle; the real cone is only
~15 deg wide, so a cell between two cones gets the nearer sensor's echo, which may come
from a direction a few degrees off. No echo -> `max_range_m` (repels weakly).

Eq 16, the trim, read precisely. The ring sees the whole circle, the array only the head's
field of view (+-hfov/2 around the head's axis). When the head is turned left
(head_angle > deadband), the side turned away from is the right: a cell is dropped when
the sensor it takes has its centre bearing, in the head frame, to the RIGHT of the view's
right edge (sensor bearing - head_angle - k_R < -hfov/2). Mirror image for a head turned
right. Such a sensor mostly looks at what the head has turned away from ("the head turned
past the ring's sensors"); its cells become nan and their repulsion 0. With the head
within the deadband of straight ahead no side is turned away from and nothing is dropped
(the two 45-deg sensors then fill the view's edges on both sides alike).

Eq 17 (choice): c_R = r_min^2 with r_min = 0.2 m (not the sensor's 2 cm minimum) and R
held at >= r_min, so R' stays in [-1, 0) as the paper asks, and an obstruction at the
pathfinding distance (0.5 m) already gives -0.16 per cell; see the decider's config.toml
for how this sets the size of the sums.
"""

from __future__ import annotations

import math

import numpy as np

from services.common.forces import REPULSIVE, inverse_square_force
from services.common.optics import focal_px
from services.common.params import ParamLogic


def wrap_angle(angle):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(angle, dtype=float) + np.pi) % (2 * np.pi) - np.pi


def sensor_bearings(count: int = 8) -> np.ndarray:
    """Body-frame bearing (rad, + left) of each ring sensor: i * 2 pi / count, wrapped."""
    return wrap_angle(np.arange(count) * (2 * np.pi / count))


def ranges_to_m(ranges_mm) -> np.ndarray:
    """Raw ranges (mm, 0 = no echo) -> metres with nan for no echo."""
    ranges = np.asarray(ranges_mm, dtype=float) / 1000.0
    return np.where(ranges > 0, ranges, np.nan)


def cell_bearings(cells: int, width: float, hfov: float) -> np.ndarray:
    """Head-frame bearing phi_i (rad, + left) of each cell's centre column (pinhole)."""
    u = (np.arange(cells) + 0.5) * (width / cells)
    return np.arctan((width / 2.0 - u) / focal_px(width, hfov))


def nearest_sensor(body_bearing, count: int) -> np.ndarray:
    """Index of the sensor whose +-(180/count) deg sector covers each body bearing."""
    step = 2 * np.pi / count
    return np.rint(wrap_angle(body_bearing) / step).astype(int) % count


def perimeter_array(ranges_m, phi, head_angle: float, k_r: float, max_range_m: float):
    """Eq 15: R_i = range of the sensor covering phi_i + head_angle + k_R; no echo -> max."""
    ranges = np.asarray(ranges_m, dtype=float)
    picked = ranges[nearest_sensor(np.asarray(phi) + head_angle + k_r, len(ranges))]
    return np.where(np.isnan(picked), max_range_m, picked)


def trim_mask(phi, head_angle: float, k_r: float, hfov: float, count: int, deadband: float):
    """Eq 16: True for cells whose sensor lies beyond the view's edge on the side turned away."""
    index = nearest_sensor(np.asarray(phi) + head_angle + k_r, count)
    sensor_in_head = wrap_angle(sensor_bearings(count)[index] - head_angle - k_r)
    if head_angle > deadband:
        return sensor_in_head < -hfov / 2.0
    if head_angle < -deadband:
        return sensor_in_head > hfov / 2.0
    return np.zeros(len(index), dtype=bool)


def trim_perimeter(perimeter_m, drop) -> np.ndarray:
    """Eq 16 applied: dropped cells become nan."""
    return np.where(drop, np.nan, np.asarray(perimeter_m, dtype=float))


def perimeter_repulsion(perimeter_m, r_min_m: float) -> np.ndarray:
    """Eq 17: R'_i = -c_R / R_i^2, c_R = r_min^2, R held at >= r_min; 0 where trimmed (nan)."""
    perimeter = np.asarray(perimeter_m, dtype=float)
    force = inverse_square_force(np.maximum(perimeter, r_min_m), r_min_m**2, REPULSIVE)
    return np.where(np.isnan(perimeter), 0.0, force)


class Logic(ParamLogic):
    """`ultrasonic/raw` + `state/turntable` -> `ultrasonic/ranges`."""

    name = "ultrasonic"

    def reset(self, seed: int = 0, overrides: dict | None = None) -> None:
        p = self.trial_params(overrides)
        self.hfov = math.radians(p["hfov_deg"])
        self.k_r = math.radians(p["k_r_deg"])
        self.deadband = math.radians(p["trim_deadband_deg"])
        self.phi = cell_bearings(p["cells"], p["width"], self.hfov)
        self.bearings = sensor_bearings(p["sensors"])
        self.head_angle = 0.0  # last measured head angle, used while state/turntable is missing

    def ranges(self, ranges_mm, head_angle: float) -> dict:
        p = self.p
        ranges = ranges_to_m(ranges_mm)
        perimeter = perimeter_array(ranges, self.phi, head_angle, self.k_r, p["max_range_m"])
        drop = trim_mask(self.phi, head_angle, self.k_r, self.hfov, len(ranges), self.deadband)
        perimeter = trim_perimeter(perimeter, drop)
        return {
            "ranges_m": ranges,
            "bearings": self.bearings.copy(),
            "head_angle": float(head_angle),
            "perimeter_m": perimeter,
            "repulsion": perimeter_repulsion(perimeter, p["r_min_m"]),
        }

    def snapshot(self):
        """What a step may change, to put back when it raised (see ServiceShell)."""
        return self.head_angle

    def restore(self, saved) -> None:
        self.head_angle = saved

    def step(self, inputs: dict, t: float) -> dict:
        raw = inputs.get("ultrasonic/raw")
        turntable = inputs.get("state/turntable")
        if turntable is not None:
            self.head_angle = float(turntable["angle"])
        if raw is None:
            return {}
        return {"ultrasonic/ranges": self.ranges(raw["ranges_mm"], self.head_angle)}
