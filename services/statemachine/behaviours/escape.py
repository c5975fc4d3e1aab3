"""The local-minimum escape: a maneuver that fails twice drives back to where the first failed
pathfinding began and goes round on the other side, following the wall (the extended
maneuver, no abort), until that too runs out and the trap is forgotten."""

import math
from dataclasses import dataclass

from .. import sensing
from ..context import LEFT, RIGHT, SIDE_NAME, Ctx, diagonal_range, front_range, side_echoes
from .approach import diverged, drive_toward, realign
from .maneuver import maneuver_spent
from .pathfinding import record_decision


@dataclass
class EscapeMemory:
    aborts: int = 0  # maneuvers given up in this trap
    waypoint: tuple[float, float] | None = None  # odometry frame, set by the first abort
    last_aborted_side: int | None = None
    returning: bool = False  # driving back to the waypoint
    return_t0: float = 0.0  # when the drive back began

    def forget_trap(self) -> None:
        self.aborts, self.waypoint = 0, None


# ---------------------------------------------------------------- guards


def abort_needed(ctx: Ctx) -> bool:
    """A normal maneuver gives up: heading away from the subject, or over its budget."""
    return not ctx.mem.maneuver.extended and (diverged(ctx) or maneuver_spent(ctx, 1.0))


def escape_due(ctx: Ctx) -> bool:
    """A second abort with a waypoint remembered from the first: go back and escape."""
    return abort_needed(ctx) and ctx.mem.escape.waypoint is not None


def extended_spent(ctx: Ctx) -> bool:
    """The extended (escape) maneuver ran past its longer budget."""
    return ctx.mem.maneuver.extended and maneuver_spent(ctx, ctx.p["extended_factor"])


def wall_gone(ctx: Ctx) -> bool:
    """The escape's wall follow turned `wall_gone_rad` without a wall in range: it is
    circling in open floor (curving round a lost corner never ends there)."""
    m = ctx.mem.maneuver
    return m.extended and m.phase == "wall" and m.wall_lost_turn >= ctx.p["wall_gone_rad"]


def wall_stalled(ctx: Ctx) -> bool:
    """The escape's wall follow came less than `wall_stall_m` farther in `wall_stall_s`: a
    stop holds it. Beside a post at the edge of a diagonal cone, turning away lost the post
    and the lost wall's curve turned back onto it, tick by tick, for 177 s until the budget
    ran out (choice room hidden-start-9130-99)."""
    m = ctx.mem.maneuver
    return m.extended and m.phase == "wall" and ctx.t - m.stall_t >= ctx.p["wall_stall_s"]


def returning(ctx: Ctx) -> bool:
    return ctx.mem.escape.returning


def back_at_waypoint(ctx: Ctx) -> bool:
    """Driving back and there (or driven back long enough, or the way back shut: escape from
    where it is)."""
    m = ctx.mem.escape
    if not m.returning:
        return False
    if ctx.t - m.return_t0 > ctx.p["retreat_budget_s"] or return_blocked(ctx):
        return True
    return ctx.pose is not None and (
        math.dist(ctx.pose[:2], m.waypoint or ctx.pose[:2]) <= ctx.p["waypoint_tol_m"]
    )


def return_blocked(ctx: Ctx) -> bool:
    """Facing the waypoint, a front echo nearer than `return_blocked_m` before it, or a
    diagonal one inside the safety stop: the drive back is a straight line, so it would wait
    there until the budget ran out."""
    m, p = ctx.mem.escape, ctx.p
    if ctx.pose is None or m.waypoint is None:
        return False
    dist, bearing = sensing.polar_from(ctx.pose, m.waypoint)
    if abs(bearing) > p["drive_align_rad"]:
        return False
    return front_range(ctx) < min(dist, p["return_blocked_m"]) or diagonal_range(ctx) < p["stop_m"]


# ---------------------------------------------------------------- actions


def abort(ctx: Ctx) -> None:
    """First abort: remember where this pathfinding began, then realign and try again."""
    m, trap = ctx.mem, ctx.mem.escape
    trap.aborts += 1
    trap.waypoint = m.pathfinding.start_xy or (ctx.pose[:2] if ctx.pose else None)
    trap.last_aborted_side, m.side, m.maneuver.phase = m.side, None, ""
    ctx.note = "abort 1: waypoint set"
    realign(ctx)


def start_return(ctx: Ctx) -> None:
    """Second abort: drive back to the waypoint before an extended pathfinding."""
    m, trap = ctx.mem, ctx.mem.escape
    trap.aborts += 1
    trap.last_aborted_side, m.side, m.maneuver.phase = m.side, None, ""
    trap.returning, trap.return_t0 = True, ctx.t
    ctx.note = "abort 2: back to the waypoint"
    drive_to_waypoint(ctx)


def drive_to_waypoint(ctx: Ctx) -> None:
    waypoint = ctx.mem.escape.waypoint
    if ctx.pose is None or waypoint is None:
        ctx.v, ctx.w = 0.0, 0.0
        return
    drive_toward(ctx, *sensing.polar_from(ctx.pose, waypoint))


def decide_escape(ctx: Ctx) -> None:
    """Back at the waypoint: extended pathfinding on the other side, no abort condition."""
    m, trap = ctx.mem, ctx.mem.escape
    taken = escape_side(ctx) if trap.returning and return_blocked(ctx) else None
    taken = taken or -(trap.last_aborted_side or LEFT)
    m.side, m.maneuver.extended, trap.returning = taken, True, False
    trap.forget_trap()
    record_decision(ctx, taken, "escape")
    ctx.v, ctx.w = 0.0, 0.0
    ctx.note = f"escape: extended {SIDE_NAME[taken]}"


def escape_side(ctx: Ctx) -> int | None:
    """Away from the nearer front-diagonal echo (None when they are equal): an escape that
    starts where the way back was shut goes round what shut it, keeping it on that side."""
    left, right = side_echoes(ctx.ranges, sensing.diagonal_index)
    if left == right:
        return None
    return LEFT if right < left else RIGHT


def give_up(ctx: Ctx) -> None:
    """The extended maneuver ran out too: forget the trap and start over."""
    m = ctx.mem
    m.side = None
    m.escape.forget_trap()
    m.maneuver.stop()
    realign(ctx)
