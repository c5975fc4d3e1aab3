"""Plain geometry on the ultrasonic ring and the subject's direction (no state, no I/O)."""

import math

import numpy as np

FRONT = 0  # sensor i sits at body bearing i * 45 deg (an 8-ring)


def wrap(angle: float) -> float:
    """Angle folded into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def echo(ranges_m, i: int) -> float:
    """Range of sensor i, inf where it had no echo (nan) or the index is out of the ring."""
    r = float(ranges_m[i % len(ranges_m)])
    return math.inf if math.isnan(r) else r


def sensors_near(bearings, direction: float, window: float) -> list[int]:
    """Sensors whose bearing lies within `window` of `direction`; the nearest one if none."""
    offsets = [abs(wrap(float(b) - direction)) for b in bearings]
    near = [i for i, off in enumerate(offsets) if off <= window]
    return near or [int(np.argmin(offsets))]


def nearest_in(ranges_m, indices) -> float:
    """The least echo of a set of sensors (inf when none of them echoed)."""
    return min((echo(ranges_m, i) for i in indices), default=math.inf)


def front_indices(n: int = 8) -> tuple[int, int, int]:
    """Front sensor and its two neighbours (the +-45 deg diagonals on an 8-ring)."""
    return (n - 1, 0, 1)


def back_indices(n: int = 8) -> tuple[int, int, int]:
    half = n // 2
    return (half - 1, half, half + 1)


def side_index(side: int, n: int = 8) -> int:
    """Sensor at body bearing side * 90 deg (side +1 = left, -1 = right)."""
    return (side * n // 4) % n


def diagonal_index(side: int, n: int = 8) -> int:
    """Front-diagonal sensor at body bearing side * 45 deg."""
    return (side * n // 8) % n


def back_diagonal_index(side: int, n: int = 8) -> int:
    """Back-diagonal sensor at body bearing side * 135 deg."""
    return (side * 3 * n // 8) % n


def subject_body_bearing(head_angle: float, bearing: float) -> float:
    """Subject direction in the body frame: head angle plus the head-frame bearing, not
    folded into [-pi, pi): she lies the way the head looks, so the body turning to her
    turns that way and the head keeps her. Folded, with the head at its left limit and
    her just past it she read behind on the right; the body turned right, out of the
    head's reach, a peek turned it back, and so on for 205 s (fresh room table-9533-77)."""
    return head_angle + bearing


def subject_world(pose, head_angle: float, bearing: float, range_m: float):
    """Subject position in the odometry frame from the robot pose (x, y, yaw)."""
    x, y, yaw = pose
    a = yaw + head_angle + bearing
    return (x + range_m * math.cos(a), y + range_m * math.sin(a))


def polar_from(pose, point) -> tuple[float, float]:
    """(distance, body-frame bearing) of a point seen from the pose (x, y, yaw)."""
    x, y, yaw = pose
    dx, dy = point[0] - x, point[1] - y
    return math.hypot(dx, dy), wrap(math.atan2(dy, dx) - yaw)


def way_clear_threshold(clear_m: float, subject_range: float, subject_clear_m: float) -> float:
    """Clear distance toward the subject, shortened so the subject's own echo does not block."""
    return max(0.0, min(clear_m, subject_range - subject_clear_m))


def echo_in_corridor(
    ranges_m, bearings, direction: float, length_m: float, half_width_m: float, ring_m: float
) -> bool:
    """An echo lies in the straight strip `half_width_m` either side of `direction`, within
    `length_m` ahead of the body centre. Each echo is put on its sensor's axis, `ring_m` (the
    ring's radius) plus its range from the centre: the window of sensors toward her misses a
    corner beside the body that the body's own width would hit on the way."""
    for r, b in zip(ranges_m, bearings, strict=True):
        if math.isnan(r):
            continue
        reach, off = ring_m + float(r), wrap(float(b) - direction)
        along, lateral = reach * math.cos(off), reach * math.sin(off)
        if 0.0 < along <= length_m and abs(lateral) < half_width_m:
            return True
    return False
