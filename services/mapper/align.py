"""Holding the map to the odometry's yaw as it drifts, while the robot turns in place.

On by default (`align` in config.toml; docs/mapper.md says what it measured).

The grid lies in the odometry frame, and the odometry's yaw drifts: turning in place, the
wheels slip, and a few per cent of the angle turned is lost or gained (0.36 rad after 20 s of
turning back and forth beside a table top in one room). What the camera mapped before the
turn then lies rotated about the robot against what it maps now, and a table top mapped
before the turn, which the ring cannot see, is no longer where the body will meet it.

A robot turning where it stands sees the same room at every bearing; only its own yaw is in
doubt. So each depth frame is made a scan (each column's nearest band point, by bearing in the
room: yaw + head angle + the column's bearing) and laid against a keyframe's scan taken from
the same place: the shift of bearing that lays the two range profiles on each other is the
yaw the odometry drifted since the keyframe. Range profiles, not cells: a cell is 5 cm, half a
degree at 3 m, and a map matched cell by cell gave matches no better than that, biased by what
the turning view was still mapping. The keyframe is taken anew when the robot has moved
(`align_key_move_m`: a scan from elsewhere differs by parallax, not drift) or when too little
of it is still in view; each match chains on the last.

A clear shift (enough columns in both, not at the search's edge, within what the turning since
can explain) corrects the map frame: the robot's pose in the map turns about itself. Sensors
mark the map where the map pose places them; the grid is published in the odometry frame
(made anew from the map each time, so that no rounding adds up), and every consumer, which
reads it with the odometry's pose, goes on as before: Nav2's map -> odom, for a local map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


def search_angles(max_rad: float, step_rad: float) -> np.ndarray:
    """The angles tried, from -max_rad to max_rad in steps of step_rad, 0 among them."""
    k = int(math.floor(max_rad / step_rad + 1e-9))
    return np.arange(-k, k + 1) * step_rad


def nearest_per_column(cols: np.ndarray, ranges: np.ndarray, n_cols: int) -> np.ndarray:
    """(n_cols,) the nearest of the ranges given for each column, inf for a column with none:
    the frame as a laser scan across the body's band (what depthimage_to_laserscan makes)."""
    out = np.full(n_cols, np.inf)
    np.minimum.at(out, cols, ranges)
    return out


@dataclass(frozen=True)
class Keyframe:
    """A scan to lay later ones against: where it was taken (map x, y), the map yaw it is
    relative to, and its range profile (m, inf where a column saw no band point) over the
    bearings relative to that yaw (rad, increasing)."""

    x: float
    y: float
    yaw: float
    bearing: np.ndarray
    ranges: np.ndarray


def keyframe(pose, head: float, bearings: np.ndarray, scan: np.ndarray) -> Keyframe:
    """The scan as a keyframe (columns turned to increasing bearing)."""
    return Keyframe(pose[0], pose[1], pose[2], head + bearings[::-1], scan[::-1])


def profile_costs(key: Keyframe, bearing: np.ndarray, ranges: np.ndarray, angles, clip_m):
    """For each angle, the mean of |range - the keyframe's range at bearing + angle| (each
    clipped at clip_m: a person walking through spoils a column, not the match) over the
    columns both saw, and how many those were (A,), (A,)."""
    at = (bearing[None, :] + angles[:, None]).ravel()
    key_r = np.interp(at, key.bearing, key.ranges, left=np.inf, right=np.inf)
    key_r = key_r.reshape(-1, bearing.size)
    both = np.isfinite(key_r) & np.isfinite(ranges)[None, :]
    with np.errstate(invalid="ignore"):  # inf - inf where neither saw: not counted
        gap = np.where(both, np.minimum(np.abs(key_r - ranges[None, :]), clip_m), 0.0)
    count = both.sum(axis=1)
    return gap.sum(axis=1) / np.maximum(count, 1), count


def drift_of(costs: np.ndarray, counts: np.ndarray, angles: np.ndarray, p: dict) -> float:
    """The bearing shift (rad) that lays the scan on the keyframe, refined between its
    neighbours by a parabola; 0 when it is not clear: too few columns seen in both
    (align_min_points) or at the search's edge (drifted farther, or a wrong match)."""
    fair = counts >= p["align_min_points"]
    if not fair.any():
        return 0.0
    best = int(np.argmin(np.where(fair, costs, np.inf)))
    if not (0 < best < angles.size - 1 and fair[best - 1] and fair[best + 1]):
        return 0.0
    a, b, c = costs[best - 1], costs[best], costs[best + 1]
    bend = a - 2.0 * b + c
    shift = 0.5 * (a - c) / bend if bend > 0 else 0.0
    return float(angles[best] + shift * (angles[1] - angles[0]))


def budget_after_turn(budget: float, last_yaw: float | None, yaw: float, p: dict) -> float:
    """The drift the odometry may have gathered and not yet been matched (rad): what it had,
    and align_turn_share of the angle turned since the last frame, to at most align_max_rad.
    Wheels drift only as they turn the body, so a robot that has not turned has nothing to
    correct, and a match that says otherwise is a wrong one (a new object, a moving one)."""
    if last_yaw is None:
        return budget
    turned = abs(math.remainder(yaw - last_yaw, 2.0 * math.pi))
    return min(budget + p["align_turn_share"] * turned, p["align_max_rad"])


def within(angle: float, limit: float) -> float:
    """angle clamped to [-limit, limit]."""
    return max(-limit, min(limit, angle))


IDENTITY = (0.0, 0.0, 0.0)  # (theta, tx, ty): the map frame where the odometry's is


def to_map(frame, pose):
    """An odometry pose (x, y, yaw) in the map frame: p_map = R(theta) p_odom + t."""
    th, tx, ty = frame
    c, s = math.cos(th), math.sin(th)
    x, y, yaw = pose
    return (c * x - s * y + tx, s * x + c * y + ty, yaw + th)


def turned_about(frame, centre, angle: float):
    """The frame after the map pose of everything is turned by angle about centre (map x, y):
    p_map' = centre + R(angle) (p_map - centre)."""
    th, tx, ty = frame
    c, s = math.cos(angle), math.sin(angle)
    dx, dy = tx - centre[0], ty - centre[1]
    return (th + angle, centre[0] + c * dx - s * dy, centre[1] + s * dx + c * dy)


def odom_view(layers, frame, origin, res: float) -> list[np.ndarray]:
    """The layers (in the map frame) as the odometry frame sees them, on the same cells
    (origin, res): the cell about odom point q shows the map's cell about R(theta) q + t.
    Nearest cell, so that no cost is blended into another (a lethal wall a cell thick stays
    lethal), and made anew each time from the map, so that rounding never adds up; what comes
    from outside the map is unknown (255)."""
    th, tx, ty = frame
    c, s = math.cos(th), math.sin(th)
    ox, oy = origin
    # u_map = R u + b in cell coordinates (a cell's centre at origin + res (u + 0.5))
    bx = (c * (ox + 0.5 * res) - s * (oy + 0.5 * res) + tx - ox) / res - 0.5
    by = (s * (ox + 0.5 * res) + c * (oy + 0.5 * res) + ty - oy) / res - 0.5
    m = np.array([[c, -s, bx], [s, c, by]])
    flags = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
    size = layers[0].shape[::-1]
    return [
        cv2.warpAffine(a, m, size, flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=fill)
        for a, fill in zip(layers, (255, 0), strict=False)
    ]
