"""Following the decider's planned path in map mode: pure pursuit (no state, no I/O).

The path is the verdict's `path` (k, 2), odometry frame, from about the robot's position to
the goal in the follow zone round her, replanned every tick. Each tick the follower takes the
newest path, finds the point of it nearest to the robot (so a path whose first waypoints lie
behind the robot, planned a tick ago, is joined where the robot is), and steers on the arc
through the point `lookahead` further on (pure pursuit: curvature 2 y / d^2 in the body frame).
The speed is capped by the curvature (Nav2's regulated pure pursuit: below `path_min_radius_m`
in proportion to the radius), by the turn-rate limit (the arc is kept, the speed lowered), and
by the front echo (the approach's slow-down, `control.obstacle_speed_cap`). A lookahead point
more than `path_rotate_rad` off the body's axis is turned to in place first.

The arc is checked against the mapper's lethal cells as the map safety stop checks it
(footprint.swept_hits): an arc that would enter one is replaced by the arc to a nearer point
(half the lookahead, which hugs the path where it bends round a corner), else by the best arc
of a fan of turn rates that comes nearer the lookahead point (a door's jamb beside the body),
else by a turn in place toward the path; the follower never commands a motion into a lethal
cell it knows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import control, footprint
from .sensing import polar_from, wrap


@dataclass(frozen=True)
class PathCommand:
    v: float
    w: float
    point: tuple[float, float]  # the lookahead point steered at (odometry frame)
    note: str = ""


def as_path(path) -> np.ndarray:
    """The verdict's path as a float (k, 2) array; (0, 2) when absent or not finite."""
    if path is None:
        return np.zeros((0, 2))
    a = np.asarray(path, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2 or not np.isfinite(a).all():
        return np.zeros((0, 2))
    return a


def closest_point(path: np.ndarray, xy) -> tuple[int, float]:
    """(segment k, fraction s in [0, 1]) of the point of the polyline nearest to xy; a path of
    one waypoint is that waypoint (0, 0.0)."""
    if len(path) < 2:
        return 0, 0.0
    a, d = path[:-1], np.diff(path, axis=0)
    length2 = (d**2).sum(axis=1)
    rel = np.asarray(xy, dtype=float) - a
    s = np.where(length2 > 0, (rel * d).sum(axis=1) / np.where(length2 > 0, length2, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)
    gap = np.hypot(*(a + s[:, None] * d - xy).T)
    k = int(np.argmin(gap))
    return k, float(s[k])


def point_at(path: np.ndarray, k: int, s: float) -> np.ndarray:
    if len(path) < 2:
        return path[0].copy()
    return path[k] + s * (path[k + 1] - path[k])


def circle_exit(start, end, xy, radius: float) -> float | None:
    """Fraction u in [0, 1] where the segment start -> end, begun inside the circle of `radius`
    round xy, leaves it; None when it ends inside."""
    e = np.asarray(end, dtype=float) - start
    f = np.asarray(start, dtype=float) - xy
    ee, fe, ff = float(e @ e), float(f @ e), float(f @ f)
    if float((np.asarray(end) - xy) @ (np.asarray(end) - xy)) < radius * radius or ee == 0.0:
        return None
    return (-fe + math.sqrt(max(0.0, fe * fe - ee * (ff - radius * radius)))) / ee


def lookahead_point(path: np.ndarray, xy, lookahead_m: float) -> np.ndarray:
    """The first point of the path, on from the point nearest to xy, `lookahead_m` from xy
    (the circle's exit); the path's end when all of the rest is nearer; the nearest point
    itself when the robot is farther than that from the path (it steers back onto it)."""
    k, s = closest_point(path, xy)
    here = point_at(path, k, s)
    if math.dist(here, xy) >= lookahead_m or len(path) < 2:
        return here
    start = here
    for j in range(k, len(path) - 1):
        u = circle_exit(start, path[j + 1], xy, lookahead_m)
        if u is not None:
            return start + u * (path[j + 1] - start)
        start = path[j + 1]
    return path[-1].copy()


def curvature_to(pose, point) -> float:
    """Curvature (1/m, + left) of the arc from the pose, tangent to its heading, through point."""
    x, y, yaw = pose
    dx, dy = point[0] - x, point[1] - y
    lateral = -math.sin(yaw) * dx + math.cos(yaw) * dy
    d2 = dx * dx + dy * dy
    return 2.0 * lateral / d2 if d2 > 0 else 0.0


def regulated_speed(curvature: float, front_m: float, p: dict) -> float:
    """Top speed on an arc of this curvature: `path_v`, lowered in proportion to the radius
    below `path_min_radius_m`, and by the front echo's slow-down."""
    v = p["path_v"]
    radius = 1.0 / abs(curvature) if curvature != 0.0 else math.inf
    if radius < p["path_min_radius_m"]:
        v *= radius / p["path_min_radius_m"]
    return min(v, control.obstacle_speed_cap(front_m, p))


def rotate_rate(bearing: float, turn_dir: int, p: dict) -> float:
    """Turn rate in place toward a point at `bearing`: the short way, but on in `turn_dir`
    (+1 left, -1 right, 0 none) while the point lies within `path_rotate_rad` of straight
    behind, where the short way flips with every small change of heading or path (in the
    local-minimum room the robot rocked +-0.03 rad for good, two plans either side)."""
    if turn_dir and abs(bearing) > math.pi - p["path_rotate_rad"]:
        return turn_dir * abs(control.turn_rate(abs(bearing), p))
    return control.turn_rate(bearing, p)


def arc_command(pose, point, front_m: float, p: dict, turn_dir: int = 0) -> tuple[float, float]:
    """(v, w) of pure pursuit toward point: in place while it is beyond `path_rotate_rad`
    (see rotate_rate); else on the arc, the speed lowered so the turn rate stays within
    `w_max`."""
    _, bearing = polar_from(pose, point)
    if abs(bearing) > p["path_rotate_rad"]:
        return 0.0, rotate_rate(bearing, turn_dir, p)
    k = curvature_to(pose, point)
    v = regulated_speed(k, front_m, p)
    if abs(v * k) > p["w_max"]:
        v = p["w_max"] / abs(k)
    return v, v * k


def sweep_hits(grid, pose, v: float, w: float, p: dict) -> bool:
    """The body's disc swept by (v, w) over the map horizon enters a lethal cell."""
    if grid is None or v == 0.0:
        return False
    radius, horizon, margin = p["map_radius_m"], p["map_horizon_s"], p["map_margin_m"]
    hits = footprint.swept_hits(grid, pose, v, w, radius, horizon, margin)
    return hits.size > 0


def tangent_bearing(pose, path: np.ndarray) -> float:
    """Body bearing of the path's direction at its point nearest to the robot (of the line
    to the only waypoint for a one-point path)."""
    k, _ = closest_point(path, pose[:2])
    if len(path) < 2:
        return polar_from(pose, path[0])[1]
    d = path[k + 1] - path[k]
    return wrap(math.atan2(d[1], d[0]) - pose[2])


def follow(pose, path: np.ndarray, front_m: float, grid, p: dict, turn_dir: int = 0) -> PathCommand:
    """One tick of the follower on a non-empty path: the lookahead arc, else the arc to the
    point at half or a quarter of the lookahead (they hug the path where the full one cuts a
    corner), each at full and at half its speed (a slower sweep reaches less far), else a
    turn in place onto the path's own direction where the robot is: not toward a point of
    an arc that was refused, which kept the robot facing the block it had stopped at (the
    nonuniform-scatter-right room). No command sweeps the body into a known lethal cell;
    `turn_dir` is the last tick's turn in place (rotate_rate)."""
    xy = np.asarray(pose[:2], dtype=float)
    lookahead = p["path_lookahead_m"]
    for reach in (lookahead, lookahead / 2.0, lookahead / 4.0):
        point = lookahead_point(path, xy, reach)
        v, w = arc_command(pose, point, front_m, p, turn_dir)
        for share in (1.0, 0.5):
            if not sweep_hits(grid, pose, v * share, w * share, p):
                note = "" if reach == lookahead and share == 1.0 else "a nearer or slower arc"
                return PathCommand(v * share, w * share, (float(point[0]), float(point[1])), note)
            if v == 0.0:
                break
    fan = fan_command(pose, path, front_m, grid, p)
    if fan is not None:
        return fan
    here = point_at(path, *closest_point(path, xy))
    return PathCommand(
        0.0,
        rotate_rate(tangent_bearing(pose, path), turn_dir, p),
        (float(here[0]), float(here[1])),
        "turn in place: every arc met a lethal cell",
    )


def fan_command(pose, path: np.ndarray, front_m: float, grid, p: dict) -> PathCommand | None:
    """The arc of the fan (`fan_turn`) at half the path's speed toward the lookahead point,
    among those that meet no lethal cell; else None. Pure pursuit's arcs all bend toward
    the path, and where the body stood beside a door's jamb every one of them met the
    jamb's corner while an arc turning away from it passed: the turn in place onto the path,
    aligned already, held it there (choice room hidden-start-9106-38)."""
    point = lookahead_point(path, np.asarray(pose[:2], dtype=float), p["path_lookahead_m"])
    v = min(0.5 * p["path_v"], control.obstacle_speed_cap(front_m, p))
    w = fan_turn(pose, point, v, lambda v, w: sweep_hits(grid, pose, v, w, p), p)
    if w is None:
        return None
    return PathCommand(v, w, (float(point[0]), float(point[1])), "an arc of the fan")


def fan_turn(pose, aim, v: float, meets, p: dict) -> float | None:
    """Of `path_fan` turn rates from -w_max to w_max at speed v, the one whose arc's end
    after `map_horizon_s` lies nearest `aim` among those `meets(v, w)` refuses not, when it
    is at least `path_fan_gain_m` nearer than the body is now; else None."""
    if v <= 0.0 or p["path_fan"] < 2:
        return None
    best, nearest = None, math.dist(pose[:2], aim) - p["path_fan_gain_m"]
    for w in np.linspace(-p["w_max"], p["w_max"], int(p["path_fan"])):
        end = footprint.arc_poses(pose, v, float(w), p["map_horizon_s"], 0.05)[-1]
        d = math.dist(end, aim)
        if d < nearest and not meets(v, float(w)):
            best, nearest = float(w), d
    return best


def path_end_distance(pose, path: np.ndarray) -> float:
    """Straight distance from the robot to the path's last waypoint (inf without a path)."""
    return math.dist(pose[:2], path[-1]) if len(path) else math.inf
