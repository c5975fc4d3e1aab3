"""Peeking past someone (or something) standing between: she is hidden while dead reckoning
puts her near the zone, so sidestep across her line, one side, the other, then farther."""

import math
from dataclasses import dataclass, field

from .. import sensing
from ..context import LEFT, SIDE_NAME, Ctx, front_range
from .approach import drive_toward


@dataclass
class PeekMemory:
    points: list = field(default_factory=list)  # odometry-frame points still to visit
    active: bool = False  # a peek began in this encounter (none begins again until it ends)

    def stop(self) -> None:
        self.active, self.points = False, []

    def on(self) -> bool:
        """A peek is under way: begun, with points still to visit. One whose points are
        all visited is over, though it stays `active` so that no other begins."""
        return self.active and bool(self.points)


def peek_due(ctx: Ctx) -> bool:
    """Hidden for `peek_after_s` while dead reckoning puts her in the follow zone or at most
    `peek_reach_m` beyond it (or a peek is on): someone or something stands on the line
    between, and only moving across that line can show her again. Without it the robot
    stood there until loop 1 gave up and scanned in place, where she stays hidden (the
    alternates of uniform-scatter-right)."""
    p, m, r = ctx.p, ctx.mem, ctx.range_m
    if ctx.seen or p["peek_step_m"] <= 0 or ctx.pose is None or m.subject_xy is None:
        return False
    if m.peek.active:
        return m.peek.on()
    if m.last_seen_t is None or r is None:
        return False
    near = p["follow_min_m"] <= r <= p["follow_max_m"] + p["peek_reach_m"]
    return near and ctx.t - m.last_seen_t >= p["peek_after_s"]


def peek_points(pose, subject_xy, first_side: int, step_m: float) -> list:
    """Sidestep targets on the perpendicular to her line through the start: one step to the
    first side, one step to the other side of the start, two steps to the first side."""
    dx, dy = subject_xy[0] - pose[0], subject_xy[1] - pose[1]
    norm = math.hypot(dx, dy) or 1.0
    left = (-dy / norm, dx / norm)  # left of the line from the robot to her
    offsets = [first_side * step_m, -first_side * step_m, first_side * 2 * step_m]
    return [(pose[0] + k * left[0], pose[1] + k * left[1]) for k in offsets]


def peek(ctx: Ctx) -> None:
    """Sidestep to the next peek point (the head stays on her estimate, loop 1); a point
    reached, or blocked ahead, gives way to the next."""
    m, p, peeking = ctx.mem, ctx.p, ctx.mem.peek
    if not peeking.active:
        first = m.side if m.side is not None else LEFT  # on round the way it went
        peeking.points = peek_points(ctx.pose, m.subject_xy, first, p["peek_step_m"])
        peeking.active = True
        ctx.note = f"peek {SIDE_NAME[first]} first"
    dist, bearing = sensing.polar_from(ctx.pose, peeking.points[0])
    blocked = abs(bearing) < p["drive_align_rad"] and front_range(ctx) < p["obstacle_m"]
    if dist <= p["waypoint_tol_m"] or blocked:
        peeking.points.pop(0)
        ctx.v, ctx.w = 0.0, 0.0
        return
    drive_toward(ctx, dist, bearing)
