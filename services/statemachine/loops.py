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

from . import control, sensing
from .behaviours import approach, head, peek, retreat, search
from .behaviours.approach import diverged, drive_approach, drive_toward, realign
from .context import LEFT, RIGHT, SIDE_NAME, SIDE_OF, Ctx, diagonal_range, front_range, side_echoes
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


def side_chosen(ctx: Ctx) -> bool:
    return ctx.mem.side is not None


def maneuver_spent(ctx: Ctx, factor: float) -> bool:
    p, m = ctx.p, ctx.mem
    return (
        ctx.t - m.maneuver_t0 > factor * p["maneuver_budget_s"]
        or m.travel > factor * p["maneuver_budget_m"]
    )


def abort_needed(ctx: Ctx) -> bool:
    """A normal maneuver gives up: heading away from the subject, or over its budget."""
    return not ctx.mem.extended and (diverged(ctx) or maneuver_spent(ctx, 1.0))


def escape_due(ctx: Ctx) -> bool:
    """A second abort with a waypoint remembered from the first: go back and escape."""
    return abort_needed(ctx) and ctx.mem.waypoint is not None


def extended_spent(ctx: Ctx) -> bool:
    """The extended (escape) maneuver ran past its longer budget."""
    return ctx.mem.extended and maneuver_spent(ctx, ctx.p["extended_factor"])


def wall_gone(ctx: Ctx) -> bool:
    """The escape's wall follow turned `wall_gone_rad` without a wall in range: it is
    circling in open floor (curving round a lost corner never ends there)."""
    m = ctx.mem
    return m.extended and m.phase == "wall" and m.wall_lost_turn >= ctx.p["wall_gone_rad"]


def toward_subject_clear(ctx: Ctx, clear_m: float) -> bool:
    """The sensors in the subject's direction read beyond `clear_m` (or her own range), and
    no echo lies in the body's corridor to her over the distance the approach will drive."""
    if ctx.theta is None or ctx.range_m is None:
        return False
    p = ctx.p
    near = sensing.sensors_near(ctx.bearings, ctx.theta, p["clear_window_rad"])
    need = sensing.way_clear_threshold(clear_m, ctx.range_m, p["subject_clear_m"])
    if sensing.nearest_in(ctx.ranges, near) <= need:
        return False
    # only as far as the approach will drive: from inside the zone it turns in place
    drive_m = min(need, ctx.range_m - control.inner_zone(p)[1])
    return not sensing.echo_in_corridor(
        ctx.ranges, ctx.bearings, ctx.theta, drive_m, p["corridor_half_m"], p["ring_radius_m"]
    )


def way_clear(ctx: Ctx) -> bool:
    """At a standpoint, the way to the subject is clear; on the escape's wall, it must be
    clear much farther and she must be ahead of the body, else approach turns back in."""
    m, p = ctx.mem, ctx.p
    if m.phase == "evaluate":
        return toward_subject_clear(ctx, p["clear_m"])
    if m.phase != "wall" or m.travel < p["wall_min_travel_m"]:
        return False
    ahead = ctx.theta is not None and abs(ctx.theta) <= p["escape_exit_rad"]
    return ahead and toward_subject_clear(ctx, p["clear_m"] * p["extended_factor"])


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


def record_decision(ctx: Ctx, taken: int, why: str) -> None:
    v = ctx.verdict or {}
    ctx.mem.decisions += 1
    ctx.decision = {
        "left": float(v.get("left") or 0.0),
        "right": float(v.get("right") or 0.0),
        "verdict": SIDE_NAME[taken],
        "decider": v.get("verdict"),
        "why": why,
    }


def decide(ctx: Ctx) -> None:
    """Pathfinding: stop, take this tick's verdict (or a forced first one), commit to it."""
    m = ctx.mem
    ctx.v, ctx.w = 0.0, 0.0
    if ctx.pose is not None:
        m.pathfinding_pose = ctx.pose[:2]
    if m.side is not None:
        ctx.note = f"kept {SIDE_NAME[m.side]} (committed)"
        return
    if ctx.verdict is None:
        ctx.note = "waiting for a verdict"
        return
    said = ctx.verdict.get("verdict")
    if m.decisions == 0 and m.force_first in SIDE_OF:
        taken, why = SIDE_OF[m.force_first], "forced"
    elif said in SIDE_OF:
        taken, why = SIDE_OF[said], "decider"
    else:  # the decider had no subject: go round on the subject's side
        taken, why = (LEFT if (ctx.theta or 0.0) >= 0 else RIGHT), "subject side"
    m.side = taken
    record_decision(ctx, taken, why)
    ctx.note = f"took {SIDE_NAME[taken]} ({why})"


def decide_escape(ctx: Ctx) -> None:
    """Back at the waypoint: extended pathfinding on the other side, no abort condition."""
    m = ctx.mem
    taken = escape_side(ctx) if m.returning and return_blocked(ctx) else None
    taken = taken or -(m.last_aborted_side or LEFT)
    m.side, m.extended, m.returning, m.waypoint, m.aborts = taken, True, False, None, 0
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


def start_maneuver(ctx: Ctx) -> None:
    m = ctx.mem
    m.phase, m.sweep, m.travel, m.maneuver_t0 = "turn", 0.0, 0.0, ctx.t
    m.wall_lost_turn = 0.0
    wander(ctx)


def end_maneuver(ctx: Ctx) -> None:
    ctx.mem.phase, ctx.mem.extended = "", False
    drive_approach(ctx)


def abort(ctx: Ctx) -> None:
    """First abort: remember where this pathfinding began, then realign and try again."""
    m = ctx.mem
    m.aborts += 1
    m.waypoint = m.pathfinding_pose or (ctx.pose[:2] if ctx.pose else None)
    m.last_aborted_side, m.side, m.phase = m.side, None, ""
    ctx.note = "abort 1: waypoint set"
    realign(ctx)


def start_return(ctx: Ctx) -> None:
    """Second abort: drive back to the waypoint before an extended pathfinding."""
    m = ctx.mem
    m.aborts += 1
    m.last_aborted_side, m.side, m.phase = m.side, None, ""
    m.returning, m.return_t0 = True, ctx.t
    ctx.note = "abort 2: back to the waypoint"
    drive_to_waypoint(ctx)


def give_up(ctx: Ctx) -> None:
    """The extended maneuver ran out too: forget the trap and start over."""
    m = ctx.mem
    m.side, m.phase, m.extended, m.aborts, m.waypoint = None, "", False, 0, None
    realign(ctx)


def drive_to_waypoint(ctx: Ctx) -> None:
    if ctx.pose is None or ctx.mem.waypoint is None:
        ctx.v, ctx.w = 0.0, 0.0
        return
    drive_toward(ctx, *sensing.polar_from(ctx.pose, ctx.mem.waypoint))


# ---------------------------------------------------------------- the maneuver (WSA, wall)


def front_clear_for_step(ctx: Ctx) -> bool:
    p = ctx.p
    return front_range(ctx) > p["standpoint_step_m"] + p["step_margin_m"]


def wander(ctx: Ctx) -> None:
    """One tick of the maneuver: its phase decides what to do (see docs/statemachine.md)."""
    m = ctx.mem
    m.travel += ctx.moved
    if m.phase not in PHASES:
        m.phase, m.sweep = "turn", 0.0
    PHASES[m.phase](ctx)


def phase_seek(ctx: Ctx) -> None:
    """Standpoint: turn toward the subject and a sweep past her, while the front stays clear.

    The goal heading lies `clear_sweep_rad` beyond the subject's direction on the obstacle
    side, so that the turn back (phase `turn`) leaves a swept corridor either side of the
    heading: the ring's cones have blind gaps between them, the sweeping front cone has none.
    """
    m, p = ctx.mem, ctx.p
    ctx.v = 0.0
    error = (ctx.theta or 0.0) - m.side * p["clear_sweep_rad"]
    if not front_clear_for_step(ctx) or abs(error) <= p["align_tol_rad"] / 2:
        m.phase, m.sweep = "turn", 0.0
        ctx.w = m.side * p["maneuver_w"]
        return
    ctx.w = control.clip(control.turn_rate(error, p), -p["maneuver_w"], p["maneuver_w"])


def phase_turn(ctx: Ctx) -> None:
    """Turn toward the chosen side until the front stayed clear over `clear_sweep_rad`."""
    m = ctx.mem
    m.sweep = m.sweep + abs(ctx.turned) if front_clear_for_step(ctx) else 0.0
    if m.sweep >= ctx.p["clear_sweep_rad"]:
        if m.extended:
            m.phase = "wall"
            phase_wall(ctx)
        else:
            begin_step(ctx)
        return
    ctx.v, ctx.w = 0.0, m.side * ctx.p["maneuver_w"]


def begin_step(ctx: Ctx) -> None:
    """Step on a heading `step_back_rad` back inside the swept corridor, not at its end: the
    end of the sweep is its edge toward the chosen side. On the paper suite (2 trials with
    alternates) 0.1 rad made every chosen route shorter, 0.2 made some much longer."""
    m = ctx.mem
    m.phase = "step"
    m.step_start = ctx.pose[:2] if ctx.pose else None
    back = m.side * ctx.p["step_back_rad"]
    m.heading_ref = sensing.wrap(ctx.pose[2] - back) if ctx.pose else 0.0
    phase_step(ctx)


def phase_step(ctx: Ctx) -> None:
    """Drive one standpoint step straight on; an obstruction ends it early."""
    m, p = ctx.mem, ctx.p
    done = ctx.pose is None or m.step_start is None
    if not done:
        done = math.dist(ctx.pose[:2], m.step_start) >= p["standpoint_step_m"]
    if front_range(ctx) < p["obstacle_m"] or diagonal_range(ctx) < p["obstacle_diag_m"]:
        m.phase, m.sweep = "turn", 0.0
        ctx.v, ctx.w = 0.0, m.side * p["maneuver_w"]
        return
    if done:
        m.phase = "evaluate"
        ctx.v, ctx.w = 0.0, 0.0
        return
    heading_error = sensing.wrap(m.heading_ref - ctx.pose[2])
    ctx.v = min(p["maneuver_v"], control.obstacle_speed_cap(front_range(ctx), p))
    ctx.w = control.turn_rate(heading_error, p)


def phase_evaluate(ctx: Ctx) -> None:
    """Standpoint reached and the way is not clear yet: look for the next one."""
    ctx.mem.phase = "seek"
    phase_seek(ctx)


def phase_wall(ctx: Ctx) -> None:
    """Extended maneuver: follow the obstruction's wall, kept on the far side of `side`."""
    m, p = ctx.mem, ctx.p
    lost = control.wall_lateral(ctx.ranges, -m.side) > p["wall_lost_m"]
    m.wall_lost_turn = m.wall_lost_turn + abs(ctx.turned) if lost else 0.0
    ctx.v, ctx.w = control.wall_follow(ctx.ranges, -m.side, p)
    ctx.v = min(ctx.v, control.obstacle_speed_cap(front_range(ctx), p))


PHASES = {
    "seek": phase_seek,
    "turn": phase_turn,
    "step": phase_step,
    "evaluate": phase_evaluate,
    "wall": phase_wall,
}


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
    Transition("approach", "sense", "pathfinding", approach.blocked_ahead, decide),
    Transition("approach", "sense", "approach", None, approach.drive_approach),
    Transition("pathfinding", "sense", "maneuver", side_chosen, start_maneuver),
    Transition("pathfinding", "sense", "pathfinding", None, decide),
    Transition("maneuver", "sense", "reset", escape_due, start_return),
    Transition("maneuver", "sense", "reset", abort_needed, abort),
    Transition("maneuver", "sense", "reset", extended_spent, give_up),
    Transition("maneuver", "sense", "reset", wall_gone, give_up),
    Transition("maneuver", "sense", "approach", way_clear, end_maneuver),
    Transition("maneuver", "sense", "maneuver", None, wander),
    Transition("reset", "sense", "pathfinding", back_at_waypoint, decide_escape),
    Transition("reset", "sense", "reset", returning, drive_to_waypoint),
    Transition("reset", "sense", "approach", approach.aligned, approach.drive_approach),
    Transition("reset", "sense", "reset", None, approach.realign),
)
