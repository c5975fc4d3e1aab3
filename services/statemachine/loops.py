"""The two concurrent loops of the paper's Figure 6 as transition tables.

Loop 1 (head) gets one event per tick: `seen` when the locker holds the subject this
tick, `glimpsed` when only her marker is in view (no body locked), `unseen` otherwise.
Loop 2 (base) gets `lost` while loop 1 scans (it halts) and `sense` while loop 1 is
locked. Guards are named functions of the tick's context; actions write the tick's
commands (`ctx.v`, `ctx.w`, `ctx.head_target`, `ctx.head_rate`) and the memory that
outlives a tick (`ctx.mem`). Exactly one row fires per loop per tick, so every tick has
commands.
"""

import math

from . import sensing
from .behaviours import approach, head, maneuver, pathfinding, peek, retreat, search
from .behaviours.approach import diverged, drive_toward, realign
from .behaviours.maneuver import maneuver_spent
from .behaviours.pathfinding import record_decision
from .context import LEFT, RIGHT, SIDE_NAME, Ctx, diagonal_range, front_range, side_echoes
from .tables import Transition

# ---------------------------------------------------------------- loop 1

HEAD_TABLE = (
    Transition("scan", "seen", "locked", None, head.track),
    Transition("scan", "glimpsed", "scan", None, head.creep),
    Transition("scan", "unseen", "locked", search.search_due, search.start_search),
    Transition("scan", "unseen", "scan", None, head.sweep),
    Transition("locked", "seen", "locked", None, head.track),
    Transition("locked", "glimpsed", "scan", head.lost_too_long, head.start_scan),
    Transition("locked", "glimpsed", "locked", None, head.hold_estimate),
    Transition("locked", "unseen", "scan", head.lost_too_long, head.start_scan),
    Transition("locked", "unseen", "locked", None, head.hold_estimate),
)


# ---------------------------------------------------------------- loop 2 guards


def abort_needed(ctx: Ctx) -> bool:
    """A normal maneuver gives up: heading away from the subject, or over its budget."""
    return not ctx.mem.maneuver.extended and (diverged(ctx) or maneuver_spent(ctx, 1.0))


def escape_due(ctx: Ctx) -> bool:
    """A second abort with a waypoint remembered from the first: go back and escape."""
    return abort_needed(ctx) and ctx.mem.waypoint is not None


def extended_spent(ctx: Ctx) -> bool:
    """The extended (escape) maneuver ran past its longer budget."""
    return ctx.mem.maneuver.extended and maneuver_spent(ctx, ctx.p["extended_factor"])


def wall_gone(ctx: Ctx) -> bool:
    """The escape's wall follow turned `wall_gone_rad` without a wall in range: it is
    circling in open floor (curving round a lost corner never ends there)."""
    m = ctx.mem.maneuver
    return m.extended and m.phase == "wall" and m.wall_lost_turn >= ctx.p["wall_gone_rad"]


def returning(ctx: Ctx) -> bool:
    return ctx.mem.returning


def back_at_waypoint(ctx: Ctx) -> bool:
    """Driving back and there (or driven back long enough, or the way back shut: escape from
    where it is)."""
    m = ctx.mem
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
    m, p = ctx.mem, ctx.p
    if ctx.pose is None or m.waypoint is None:
        return False
    dist, bearing = sensing.polar_from(ctx.pose, m.waypoint)
    if abs(bearing) > p["drive_align_rad"]:
        return False
    return front_range(ctx) < min(dist, p["return_blocked_m"]) or diagonal_range(ctx) < p["stop_m"]


# ---------------------------------------------------------------- loop 2 actions


def decide_escape(ctx: Ctx) -> None:
    """Back at the waypoint: extended pathfinding on the other side, no abort condition."""
    m = ctx.mem
    taken = escape_side(ctx) if m.returning and return_blocked(ctx) else None
    taken = taken or -(m.last_aborted_side or LEFT)
    m.side, m.maneuver.extended = taken, True
    m.returning, m.waypoint, m.aborts = False, None, 0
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


def abort(ctx: Ctx) -> None:
    """First abort: remember where this pathfinding began, then realign and try again."""
    m = ctx.mem
    m.aborts += 1
    m.waypoint = m.pathfinding.start_xy or (ctx.pose[:2] if ctx.pose else None)
    m.last_aborted_side, m.side, m.maneuver.phase = m.side, None, ""
    ctx.note = "abort 1: waypoint set"
    realign(ctx)


def start_return(ctx: Ctx) -> None:
    """Second abort: drive back to the waypoint before an extended pathfinding."""
    m = ctx.mem
    m.aborts += 1
    m.last_aborted_side, m.side, m.maneuver.phase = m.side, None, ""
    m.returning, m.return_t0 = True, ctx.t
    ctx.note = "abort 2: back to the waypoint"
    drive_to_waypoint(ctx)


def give_up(ctx: Ctx) -> None:
    """The extended maneuver ran out too: forget the trap and start over."""
    m = ctx.mem
    m.side, m.aborts, m.waypoint = None, 0, None
    m.maneuver.stop()
    realign(ctx)


def drive_to_waypoint(ctx: Ctx) -> None:
    if ctx.pose is None or ctx.mem.waypoint is None:
        ctx.v, ctx.w = 0.0, 0.0
        return
    drive_toward(ctx, *sensing.polar_from(ctx.pose, ctx.mem.waypoint))


# ---------------------------------------------------------------- the maneuver (WSA, wall)


# ---------------------------------------------------------------- loop 2 table

BASE_STATES = ("halted", "idle", "approach", "pathfinding", "maneuver", "reset")

BASE_TABLE = tuple(Transition(s, "lost", "halted", None, approach.halt) for s in BASE_STATES) + (
    Transition("halted", "sense", "idle", approach.in_zone, approach.arrive),
    Transition("halted", "sense", "approach", None, approach.drive_approach),
    Transition("idle", "sense", "approach", approach.out_of_zone, approach.drive_approach),
    Transition("idle", "sense", "idle", None, approach.hold_still),
    Transition("approach", "sense", "reset", approach.diverged, approach.realign),
    Transition("approach", "sense", "idle", approach.in_zone, approach.arrive),
    Transition("approach", "sense", "approach", retreat.retreat_due, retreat.retreat),
    Transition("approach", "sense", "idle", approach.in_zone_blocked, approach.arrive),
    Transition("approach", "sense", "approach", peek.peek_due, peek.peek),
    Transition("approach", "sense", "pathfinding", approach.blocked_ahead, pathfinding.decide),
    Transition("approach", "sense", "approach", None, approach.drive_approach),
    Transition(
        "pathfinding", "sense", "maneuver", pathfinding.side_chosen, maneuver.start_maneuver
    ),
    Transition("pathfinding", "sense", "pathfinding", None, pathfinding.decide),
    Transition("maneuver", "sense", "reset", escape_due, start_return),
    Transition("maneuver", "sense", "reset", abort_needed, abort),
    Transition("maneuver", "sense", "reset", extended_spent, give_up),
    Transition("maneuver", "sense", "reset", wall_gone, give_up),
    Transition("maneuver", "sense", "approach", maneuver.way_clear, maneuver.end_maneuver),
    Transition("maneuver", "sense", "maneuver", None, maneuver.wander),
    Transition("reset", "sense", "pathfinding", back_at_waypoint, decide_escape),
    Transition("reset", "sense", "reset", returning, drive_to_waypoint),
    Transition("reset", "sense", "approach", approach.aligned, approach.drive_approach),
    Transition("reset", "sense", "reset", None, approach.realign),
)
