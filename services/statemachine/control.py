"""Control laws of both loops, each a plain function of numbers (no state, no I/O)."""

import math

from .sensing import diagonal_index, echo, side_index


def clip(x: float, lo: float, hi: float) -> float:
    return max(lo, min(hi, x))


def head_command(head: float, bearing: float, body_w: float, p: dict) -> tuple[float, float]:
    """Head target and rate that turn the head so the subject's bearing goes to zero.

    Proportional on the rate (`head_gain * |bearing|`), plus the body's own turn rate so a
    turning body does not drag the head off the subject; never above the rate limit.
    """
    limit = p["head_limit_rad"]
    target = clip(head + bearing, -limit, limit)
    rate = p["head_gain"] * abs(bearing) + abs(body_w)
    return target, clip(rate, p["head_rate_min"], p["head_rate_max"])


def scan_command(head: float, direction: int, p: dict) -> tuple[float, float, float]:
    """Sweep the head to its limit on `direction` (+1 left); at the limit turn the body on.

    Returns (head target, head rate, body turn rate).
    """
    limit = direction * p["head_limit_rad"]
    at_limit = abs(head - limit) <= p["scan_limit_tol"]
    body_w = direction * p["scan_body_w"] if at_limit else 0.0
    return limit, p["scan_rate"], body_w


def turn_rate(error: float, p: dict) -> float:
    """Body turn rate that closes an angle error (rad), proportional and limited."""
    return clip(p["turn_gain"] * error, -p["w_max"], p["w_max"])


def obstacle_speed_cap(front_m: float, p: dict, top: float | None = None) -> float:
    """Top forward speed that still stops before `stop_m` (a linear ramp down), at most
    `top` (default `v_max`)."""
    top = p["v_max"] if top is None else top
    return clip(p["slow_gain"] * (front_m - p["stop_m"]), 0.0, top)


def spare_flank(v: float, w: float, ranges_m, stop_m: float) -> float:
    """The turn rate w, 0 when driving forward it turns toward a side whose side sensor
    reads nearer than `stop_m`: the body's flank would close on what is there, as the
    front would on an echo the ring's stop holds (a disc turning on the spot closes on
    nothing; backing off, the ring's back stop reads). Orbiting a decoy, the right sensor
    read 0.15 m, then less, for 2.7 s, and the turn brought the flank onto her (fresh room
    hidden-start-9113-131, a collision)."""
    n = len(ranges_m)
    if v <= 0.0 or w == 0.0 or n == 0:
        return w
    near = echo(ranges_m, side_index(1 if w > 0 else -1, n))
    return 0.0 if near < stop_m else w


def inner_zone(p: dict) -> tuple[float, float]:
    """The follow zone shrunk by the margin: where the approach stops and idle begins."""
    return p["follow_min_m"] + p["zone_margin_m"], p["follow_max_m"] - p["zone_margin_m"]


def approach_speed(range_m: float, p: dict) -> float:
    """Speed profile: + forward when too far, - back when too near, 0 inside the inner zone.

    Proportional to the range error from the goal, at least `v_min` outside the inner
    zone (so it arrives), at most `v_max`.
    """
    lo, hi = inner_zone(p)
    if lo <= range_m <= hi:
        return 0.0
    v = p["approach_gain"] * (range_m - p["approach_goal_m"])
    v = math.copysign(max(abs(v), p["v_min"]), v)
    return clip(v, -p["v_max"], p["v_max"])


def alignment_factor(error: float, p: dict) -> float:
    """Share of the forward speed allowed while the body is `error` rad off the subject."""
    if abs(error) >= p["drive_align_rad"]:
        return 0.0
    return math.cos(error)


def wall_lateral(ranges_m, side: int) -> float:
    """Distance to a wall on `side` (+1 left) estimated from the side and diagonal echoes."""
    return min(echo(ranges_m, side_index(side)), echo(ranges_m, diagonal_index(side)) * 0.7071)


def wall_follow(ranges_m, wall_side: int, p: dict) -> tuple[float, float]:
    """(v, w) keeping a wall on `wall_side` (+1 left, -1 right) at `wall_dist_m`.

    Front blocked: turn in place away from the wall. Wall lost: curve toward it round its
    corner. Otherwise drive on, turning proportionally to the distance error.
    """
    if echo(ranges_m, 0) < p["wall_front_m"]:
        return 0.0, -wall_side * p["maneuver_w"]
    lateral = wall_lateral(ranges_m, wall_side)
    if lateral > p["wall_lost_m"]:
        return p["wall_v"], wall_side * p["wall_v"] / p["wall_turn_radius_m"]
    w = wall_side * p["wall_gain"] * (lateral - p["wall_dist_m"])
    return p["wall_v"], clip(w, -p["maneuver_w"], p["maneuver_w"])


def goto_command(distance: float, bearing: float, p: dict) -> tuple[float, float]:
    """(v, w) toward a point at (distance, body bearing): turn first, then drive."""
    v = min(p["maneuver_v"], distance) * alignment_factor(bearing, p)
    return v, turn_rate(bearing, p)
