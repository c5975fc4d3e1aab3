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
from dataclasses import dataclass, field

import numpy as np

from . import control, follow_path, sensing
from .follow_path import drive_path, path_done, path_gone, path_ready, start_path
from .tables import Transition

LEFT, RIGHT = 1, -1
SIDE_NAME = {LEFT: "left", RIGHT: "right"}
SIDE_OF = {"left": LEFT, "right": RIGHT}


@dataclass
class Memory:
    """What the loops remember between ticks; a new trial starts from a fresh one."""

    last_seen_t: float | None = None
    subject_xy: tuple[float, float] | None = None  # odometry frame, from the last sighting
    theta: float | None = None  # last subject direction in the body frame
    scan_dir: int = LEFT
    last_pose: tuple[float, float, float] | None = None
    last_w: float = 0.0
    head_target: float = 0.0
    # pathfinding and maneuver
    side: int | None = None  # committed side for the current encounter
    decisions: int = 0
    force_first: str | None = None
    pathfinding_pose: tuple[float, float] | None = None
    phase: str = ""
    maneuver_t0: float = 0.0
    travel: float = 0.0
    step_start: tuple[float, float] | None = None
    heading_ref: float = 0.0
    sweep: float = 0.0
    extended: bool = False
    wall_lost_turn: float = 0.0  # rad turned since the escape's wall was last in range
    # local-minimum escape
    aborts: int = 0
    waypoint: tuple[float, float] | None = None
    last_aborted_side: int | None = None
    returning: bool = False
    return_t0: float = 0.0
    # peeking past someone standing between: sidesteps across her line
    peek_points: list = field(default_factory=list)  # odometry-frame points still to visit
    peeking: bool = False
    round_t: float | None = None  # last tick the base was going round an obstruction
    # retreating sideways: she came too near and something stands behind the robot
    retreat_side: int | None = None
    retreat_angle: float = 0.0  # her bearing off the body's axis while retreating
    # searching: after a scan that found no one, back to where she was last held
    last_place: tuple[float, float] | None = None  # odometry frame, kept when a scan begins
    scan_t0: float | None = None
    searches: int = 0  # since she was last seen
    search_t: float | None = None  # when the current search began
    # following the planned path (map mode)
    path: np.ndarray | None = None  # the newest non-empty path, odometry frame
    path_t: float | None = None  # the last tick that brought one
    path_t0: float = 0.0  # when the path following began
    path_shut: bool = False  # the held path (none came this tick) met a lethal cell


@dataclass
class Ctx:
    """One tick: the inputs as numbers, the parameters, the memory, and the commands."""

    t: float
    p: dict
    mem: Memory
    base: str = "halted"  # loop 2's state as this tick begins
    subject: dict | None = None
    verdict: dict | None = None
    ranges: np.ndarray = field(default_factory=lambda: np.full(8, np.nan))
    bearings: np.ndarray = field(default_factory=lambda: np.arange(8) * (np.pi / 4))
    head: float = 0.0
    pose: tuple[float, float, float] | None = None
    grid: dict | None = None  # mapper/grid, for the path follower's own sweep check
    seen: bool = False
    theta: float | None = None  # subject direction, body frame (seen or dead-reckoned)
    range_m: float | None = None
    moved: float = 0.0  # odometry distance since the last tick
    turned: float = 0.0  # odometry yaw change since the last tick
    v: float = 0.0
    w: float = 0.0
    head_target: float = 0.0
    head_rate: float = 0.0
    scan_v: float = 0.0
    scan_w: float = 0.0
    decision: dict | None = None
    note: str = ""


# ---------------------------------------------------------------- loop 1 guards and actions


GOING_ROUND = ("pathfinding", "maneuver", "follow_path", "reset")


def lost_too_long(ctx: Ctx) -> bool:
    """The subject has been unseen for longer than `occluded_lost_s` while the base goes
    round an obstruction or peeks past one: that is when she is expected to be hidden behind
    it (or beyond the head's reach on a way out of a trap), and dead reckoning still knows
    where. Otherwise longer than `lost_s`, counted from the end of the last encounter when
    that is later than her last sighting."""
    m = ctx.mem
    if m.last_seen_t is None:
        return True
    if going_round(ctx) or m.peeking:
        return ctx.t - last_lead(m) > ctx.p["occluded_lost_s"]
    return ctx.t - hidden_since(m) > ctx.p["lost_s"]


def going_round(ctx: Ctx) -> bool:
    """The base is going round an obstruction as this tick begins."""
    return encounter_on(ctx.base, ctx.mem)


def encounter_on(base: str, m: Memory) -> bool:
    """In a going-round state, or a side still committed: an encounter not yet over."""
    return base in GOING_ROUND or m.side is not None


def last_lead(m: Memory) -> float:
    """Her last sighting, or the start of a search for her last place if later."""
    return max(m.last_seen_t, m.search_t if m.search_t is not None else -math.inf)


def hidden_since(m: Memory) -> float:
    """Since when dead reckoning has had to hold her: her last sighting (or search), or the
    end of the last encounter if later (she is often still hidden just after going round)."""
    return max(last_lead(m), m.round_t if m.round_t is not None else -math.inf)


def track(ctx: Ctx) -> None:
    """Head rate proportional to the subject's bearing; the body's turn fed forward."""
    ctx.mem.searches, ctx.mem.search_t = 0, None
    bearing = float(ctx.subject["bearing"])
    ctx.head_target, ctx.head_rate = control.head_command(ctx.head, bearing, ctx.mem.last_w, ctx.p)


def hold_estimate(ctx: Ctx) -> None:
    """Subject briefly unseen: point the head where dead reckoning says she is."""
    if ctx.theta is None:
        ctx.head_target, ctx.head_rate = ctx.mem.head_target, ctx.p["head_rate_min"]
        return
    bearing = sensing.wrap(ctx.theta - ctx.head)
    ctx.head_target, ctx.head_rate = control.head_command(ctx.head, bearing, ctx.mem.last_w, ctx.p)


def sweep(ctx: Ctx) -> None:
    ctx.head_target, ctx.head_rate, ctx.scan_w = control.scan_command(
        ctx.head, ctx.mem.scan_dir, ctx.p
    )


def creep(ctx: Ctx) -> None:
    """Marker in view but no body locked yet (beyond the depth camera's body range): stop the
    sweep, turn the body under the head (the head counter-turns, so the view holds still)
    and creep ahead until the depth camera finds her body, or the front is too near."""
    p = ctx.p
    w = control.turn_rate(ctx.head, p)
    ctx.head_target, ctx.head_rate = 0.0, max(abs(w), p["head_rate_min"])
    if front_range(ctx) < p["obstacle_m"] or diagonal_range(ctx) < p["obstacle_diag_m"]:
        sweep(ctx)  # no way ahead: scan on rather than stand before the obstruction for ever
        return
    cap = control.obstacle_speed_cap(front_range(ctx), p)
    ctx.scan_v = min(p["creep_v"] * control.alignment_factor(ctx.head, p), cap)
    ctx.scan_w = w


def start_scan(ctx: Ctx) -> None:
    """Sweep first toward the side the subject was last seen on; her last place is kept
    for a search."""
    m = ctx.mem
    if m.theta is not None:
        m.scan_dir = LEFT if m.theta >= 0 else RIGHT
    m.last_place = m.subject_xy or m.last_place
    m.subject_xy, m.scan_t0 = None, ctx.t
    sweep(ctx)


def search_due(ctx: Ctx) -> bool:
    """A scan of `search_after_s` found no one, her last place is known, and fewer than
    `search_max` searches were made since she was last seen. Standing and scanning shows
    nothing new while furniture or another child stands between: in the alternates of
    nonuniform-scatter-right the robot scanned in place from 67 s to the time limit."""
    m, p = ctx.mem, ctx.p
    if m.last_place is None or m.scan_t0 is None or ctx.pose is None:
        return False
    return m.searches < p["search_max"] and ctx.t - m.scan_t0 >= p["search_after_s"]


def start_search(ctx: Ctx) -> None:
    """Hold her last place again: the base approaches it as if she stood there (going
    round what is in the way), and peeks once she should be in the zone."""
    m = ctx.mem
    m.subject_xy, m.searches, m.search_t = m.last_place, m.searches + 1, ctx.t
    ctx.range_m, ctx.theta = sensing.polar_from(ctx.pose, m.subject_xy)
    m.theta = ctx.theta
    ctx.note = f"search {m.searches}: her last place"
    hold_estimate(ctx)


HEAD_TABLE = (
    Transition("scan", "seen", "locked", None, track),
    Transition("scan", "glimpsed", "scan", None, creep),
    Transition("scan", "unseen", "locked", search_due, start_search),
    Transition("scan", "unseen", "scan", None, sweep),
    Transition("locked", "seen", "locked", None, track),
    Transition("locked", "glimpsed", "scan", lost_too_long, start_scan),
    Transition("locked", "glimpsed", "locked", None, hold_estimate),
    Transition("locked", "unseen", "scan", lost_too_long, start_scan),
    Transition("locked", "unseen", "locked", None, hold_estimate),
)


# ---------------------------------------------------------------- loop 2 guards


def front_range(ctx: Ctx) -> float:
    return sensing.echo(ctx.ranges, sensing.FRONT)


def diagonal_range(ctx: Ctx) -> float:
    """Nearer of the two front-diagonal (+-45 deg) echoes."""
    return min(side_echoes(ctx.ranges, sensing.diagonal_index))


def seen_by_marker(ctx: Ctx) -> bool:
    """Subject seen this tick by her marker: line of sight (a marker-less `hold` lock may be
    a re-used tracking id)."""
    by_marker = ctx.subject is not None and ctx.subject.get("how", "marker") == "marker"
    return ctx.seen and by_marker and ctx.range_m is not None


def in_zone(ctx: Ctx) -> bool:
    """Subject seen by her marker and well inside the follow zone."""
    lo, hi = control.inner_zone(ctx.p)
    return seen_by_marker(ctx) and lo <= ctx.range_m <= hi


def creep_gain(ctx: Ctx) -> float:
    """How much nearer she gets (m) if the robot creeps on to `creep_gap_m` short of the
    front echo: its way ahead times the cosine of her bearing off the body's axis."""
    ahead = max(0.0, front_range(ctx) - ctx.p["creep_gap_m"])
    return ahead * math.cos(ctx.theta or 0.0) if math.isfinite(ahead) else math.inf


def within_creep_reach(ctx: Ctx) -> bool:
    """Seen, and creeping up to the obstruction ahead brings her inside the follow zone
    (by `blocked_zone_margin_m`): going round it would only lengthen the route. In the
    generated rooms most first decisions were taken 2.9-3.7 m from her, where the oracle
    found a standpoint at most 0.8 m away, and the routes round the obstacle were 1-13 m."""
    if not seen_by_marker(ctx):
        return False
    reach = ctx.p["follow_max_m"] - ctx.p["blocked_zone_margin_m"]
    return ctx.range_m - creep_gain(ctx) <= reach


def in_zone_blocked(ctx: Ctx) -> bool:
    """Seen inside the follow zone (the margin inside either edge) with an obstruction within
    `obstacle_m` ahead: the inner zone cannot be reached straight on, and this is enough."""
    p = ctx.p
    if not seen_by_marker(ctx) or front_range(ctx) >= p["obstacle_m"]:
        return False
    margin = p["blocked_zone_margin_m"]
    return p["follow_min_m"] + margin <= ctx.range_m <= p["follow_max_m"] - margin


def out_of_zone(ctx: Ctx) -> bool:
    """Subject outside the follow zone (or no range at all)."""
    r = ctx.range_m
    return r is None or not ctx.p["follow_min_m"] <= r <= ctx.p["follow_max_m"]


def back_blocked(ctx: Ctx) -> bool:
    """Something behind nearer than `retreat_clear_m`: backing off would stop at once."""
    back = sensing.back_indices(len(ctx.ranges))
    return sensing.nearest_in(ctx.ranges, back) < ctx.p["retreat_clear_m"]


def retreat_due(ctx: Ctx) -> bool:
    """She is seen nearer than the follow zone and the way back is blocked (or a retreat
    is on: until she is inside the inner zone, or inside the zone with the way ahead
    blocked, where in_zone_blocked takes over): backing off cannot open the range. In a
    generated room she walked up to the robot, whose back was to a wall; it stood there,
    stopped by the back echo, until the time limit."""
    p = ctx.p
    if p["retreat_v"] <= 0 or not seen_by_marker(ctx):
        return False
    if ctx.mem.retreat_side is None:
        return ctx.range_m < p["follow_min_m"] and back_blocked(ctx)
    near_edge = p["follow_min_m"] + p["blocked_zone_margin_m"]
    stopped = front_range(ctx) < p["obstacle_m"] and ctx.range_m >= near_edge
    return ctx.range_m < control.inner_zone(p)[0] and not stopped


def diverged(ctx: Ctx) -> bool:
    """Body and head (on the subject) more than `reset_angle_rad` apart."""
    return ctx.theta is not None and abs(ctx.theta) > ctx.p["reset_angle_rad"]


def aligned(ctx: Ctx) -> bool:
    return ctx.theta is not None and abs(ctx.theta) <= ctx.p["align_tol_rad"]


def blocked_ahead(ctx: Ctx) -> bool:
    """About to drive forward and an obstruction (not the subject) is closer than obstacle_m
    ahead (unless she is within creeping reach) or than obstacle_diag_m on a diagonal."""
    p, r = ctx.p, ctx.range_m
    if r is None or ctx.theta is None or abs(ctx.theta) >= p["drive_align_rad"]:
        return False
    if approach_target_speed(ctx) <= 0.0:
        return False
    if diagonal_range(ctx) < p["obstacle_diag_m"]:
        return True
    near = front_range(ctx) < min(p["obstacle_m"], r - p["subject_clear_m"])
    return near and not within_creep_reach(ctx)


def peek_due(ctx: Ctx) -> bool:
    """Hidden for `peek_after_s` while dead reckoning puts her in the follow zone or at most
    `peek_reach_m` beyond it (or a peek is on): someone or something stands on the line
    between, and only moving across that line can show her again. Without it the robot
    stood there until loop 1 gave up and scanned in place, where she stays hidden (the
    alternates of uniform-scatter-right)."""
    p, m, r = ctx.p, ctx.mem, ctx.range_m
    if ctx.seen or p["peek_step_m"] <= 0 or ctx.pose is None or m.subject_xy is None:
        return False
    if m.peeking:
        return bool(m.peek_points)
    if m.last_seen_t is None or r is None:
        return False
    near = p["follow_min_m"] <= r <= p["follow_max_m"] + p["peek_reach_m"]
    return near and ctx.t - m.last_seen_t >= p["peek_after_s"]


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


def halt(ctx: Ctx) -> None:
    """Loop 1 scans: the base follows no one; it only carries the scan on (the body turn
    at the head's limit, or the creep toward a marker seen without a body)."""
    m = ctx.mem
    m.side, m.phase, m.extended, m.returning = None, "", False, False
    m.peeking, m.peek_points, m.retreat_side = False, [], None
    follow_path.forget_path(m)
    ctx.v, ctx.w = ctx.scan_v, ctx.scan_w


def hold_still(ctx: Ctx) -> None:
    """Idle: align the body with the head, then stand still."""
    settled = ctx.theta is None or abs(ctx.theta) < ctx.p["align_tol_rad"] / 2
    ctx.v, ctx.w = 0.0, 0.0 if settled else _realign_w(ctx)


def arrive(ctx: Ctx) -> None:
    """Reached the follow zone: the encounter and any trap memory are over."""
    m = ctx.mem
    m.side, m.phase, m.extended, m.aborts, m.waypoint = None, "", False, 0, None
    m.peeking, m.peek_points, m.retreat_side = False, [], None
    follow_path.forget_path(m)
    hold_still(ctx)


def _realign_w(ctx: Ctx) -> float:
    return control.turn_rate(ctx.theta, ctx.p) if ctx.theta is not None else 0.0


def approach_target_speed(ctx: Ctx) -> float:
    """The speed profile on her range. While she is hidden (dead reckoning): at least `v_min`
    ahead when not too near (standing still without line of sight gains nothing), and no
    backing off while the estimate is still inside the follow zone. Without that dead band
    the robot crept ahead and backed off by turns on the zone's near edge, every other tick."""
    p, r = ctx.p, ctx.range_m
    if r is None:
        return 0.0
    v = control.approach_speed(r, p)
    if ctx.seen:
        return v
    if r > p["follow_min_m"] + p["zone_margin_m"]:
        return max(v, p["v_min"])
    if r >= p["follow_min_m"]:
        return max(v, 0.0)
    return v


def drive_approach(ctx: Ctx) -> None:
    """Align the body to the subject; forward when too far, back when too near."""
    p = ctx.p
    ctx.mem.retreat_side = None
    ctx.w = _realign_w(ctx)
    if ctx.range_m is None or ctx.theta is None:
        ctx.v = 0.0
        return
    v = approach_target_speed(ctx) * control.alignment_factor(ctx.theta, p)
    if v > 0.0:
        v = min(v, control.obstacle_speed_cap(front_range(ctx), p))
    ctx.v = v


def roomier_side(ranges_m) -> int:
    """LEFT or RIGHT, whichever side sensor (+-90 deg, across the way a sideways retreat
    will drive) has the farther echo; a tie goes left. The back diagonals are left out:
    they see the same wall that blocks backing off."""
    left, right = side_echoes(ranges_m, sensing.side_index)
    return LEFT if left >= right else RIGHT


def side_echoes(ranges_m, index_of) -> tuple[float, float]:
    """(left, right) echoes of the sensor pair `index_of(side, n)` names (side, diagonal)."""
    n = len(ranges_m)
    return sensing.echo(ranges_m, index_of(LEFT, n)), sensing.echo(ranges_m, index_of(RIGHT, n))


def retreat(ctx: Ctx) -> None:
    """Turn until she is `retreat_angle_rad` off the body's axis, behind on the other side
    from the roomier one, and drive forward: the range grows while the head stays on her
    (loop 1). Less than the 120 deg of a reset, so the body never counts as diverged. When
    the back diagonal on that side is nearer than `obstacle_m`, the wall behind runs that
    way too: drive along it, her 90 deg off the axis, not into it."""
    m, p = ctx.mem, ctx.p
    if m.retreat_side is None:
        m.retreat_side = roomier_side(ctx.ranges)
        m.retreat_angle = retreat_heading(ctx.ranges, m.retreat_side, p)
        ctx.note = f"retreat {SIDE_NAME[m.retreat_side]}"
    error = sensing.wrap(ctx.theta + m.retreat_side * m.retreat_angle)
    ctx.w = control.turn_rate(error, p)
    v = p["retreat_v"] * control.alignment_factor(error, p)
    ctx.v = min(v, control.obstacle_speed_cap(front_range(ctx), p))


def retreat_heading(ranges_m, side: int, p: dict) -> float:
    """Her bearing off the body's axis for a retreat on `side`: `retreat_angle_rad`, or 90 deg
    when the back diagonal on that side reads nearer than `obstacle_m`."""
    back_diagonal = sensing.echo(ranges_m, sensing.back_diagonal_index(side, len(ranges_m)))
    return math.pi / 2 if back_diagonal < p["obstacle_m"] else p["retreat_angle_rad"]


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
    m, p = ctx.mem, ctx.p
    if not m.peeking:
        first = m.side if m.side is not None else LEFT  # on round the way it went
        m.peek_points = peek_points(ctx.pose, m.subject_xy, first, p["peek_step_m"])
        m.peeking = True
        ctx.note = f"peek {SIDE_NAME[first]} first"
    dist, bearing = sensing.polar_from(ctx.pose, m.peek_points[0])
    blocked = abs(bearing) < p["drive_align_rad"] and front_range(ctx) < p["obstacle_m"]
    if dist <= p["waypoint_tol_m"] or blocked:
        m.peek_points.pop(0)
        ctx.v, ctx.w = 0.0, 0.0
        return
    drive_toward(ctx, dist, bearing)


def realign(ctx: Ctx) -> None:
    """Reset: turn the body in place toward the head (still on the subject)."""
    ctx.v, ctx.w = 0.0, _realign_w(ctx)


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


def end_path(ctx: Ctx) -> None:
    """The planned path's end reached: the approach takes over, the side still committed."""
    follow_path.forget_path(ctx.mem)
    end_maneuver(ctx)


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


def drive_toward(ctx: Ctx, dist: float, bearing: float) -> None:
    """Turn, then drive, to a point (distance, body bearing), slowed near a front echo."""
    ctx.v, ctx.w = control.goto_command(dist, bearing, ctx.p)
    ctx.v = min(ctx.v, control.obstacle_speed_cap(front_range(ctx), ctx.p))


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

BASE_STATES = ("halted", "idle", "approach", "pathfinding", "maneuver", "reset", "follow_path")

BASE_TABLE = tuple(Transition(s, "lost", "halted", None, halt) for s in BASE_STATES) + (
    Transition("halted", "sense", "idle", in_zone, arrive),
    Transition("halted", "sense", "approach", None, drive_approach),
    Transition("idle", "sense", "approach", out_of_zone, drive_approach),
    Transition("idle", "sense", "idle", None, hold_still),
    Transition("approach", "sense", "reset", diverged, realign),
    Transition("approach", "sense", "idle", in_zone, arrive),
    Transition("approach", "sense", "approach", retreat_due, retreat),
    Transition("approach", "sense", "idle", in_zone_blocked, arrive),
    Transition("approach", "sense", "approach", peek_due, peek),
    Transition("approach", "sense", "pathfinding", blocked_ahead, decide),
    Transition("approach", "sense", "approach", None, drive_approach),
    Transition("pathfinding", "sense", "follow_path", path_ready, start_path),
    Transition("pathfinding", "sense", "maneuver", side_chosen, start_maneuver),
    Transition("pathfinding", "sense", "pathfinding", None, decide),
    Transition("maneuver", "sense", "follow_path", path_ready, start_path),
    Transition("maneuver", "sense", "reset", escape_due, start_return),
    Transition("maneuver", "sense", "reset", abort_needed, abort),
    Transition("maneuver", "sense", "reset", extended_spent, give_up),
    Transition("maneuver", "sense", "reset", wall_gone, give_up),
    Transition("maneuver", "sense", "approach", way_clear, end_maneuver),
    Transition("maneuver", "sense", "maneuver", None, wander),
    Transition("follow_path", "sense", "idle", in_zone, arrive),
    Transition("follow_path", "sense", "maneuver", path_gone, start_maneuver),
    Transition("follow_path", "sense", "approach", path_done, end_path),
    Transition("follow_path", "sense", "follow_path", None, drive_path),
    Transition("reset", "sense", "pathfinding", back_at_waypoint, decide_escape),
    Transition("reset", "sense", "reset", returning, drive_to_waypoint),
    Transition("reset", "sense", "approach", aligned, drive_approach),
    Transition("reset", "sense", "reset", None, realign),
)
