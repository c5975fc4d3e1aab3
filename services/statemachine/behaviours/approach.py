"""Loop 2's basic driving: approach her on her range and bearing, stand in the zone, realign
the body to the head, halt while loop 1 scans; and the zone guards the other behaviours read.
It owns no memory of its own."""

import math

from .. import control, pursuit
from ..context import Ctx, diagonal_near, front_range
from .explore import arc_meets, arc_meets_any
from .view import view_hidden


def seen_by_marker(ctx: Ctx) -> bool:
    """Subject seen this tick by her marker: line of sight (a marker-less `hold` lock may be
    a re-used tracking id)."""
    by_marker = ctx.subject is not None and ctx.subject.get("how", "marker") == "marker"
    return ctx.seen and by_marker and ctx.range_m is not None


def in_zone(ctx: Ctx) -> bool:
    """Subject seen by her marker and well inside the follow zone, her chest in view or no
    plan to where it would be (view.py)."""
    lo, hi = control.inner_zone(ctx.p)
    return seen_by_marker(ctx) and lo <= ctx.range_m <= hi and not view_hidden(ctx)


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
    """Seen inside the follow zone (`zone_edge_tol_m` inside its near edge, where a retreat
    ends, `blocked_zone_margin_m` inside its far edge) with an obstruction within
    `obstacle_m` ahead or a stop (the ring's, the map's or an echo's) holding the drive
    forward: the inner zone cannot be reached straight on, and this is enough. A retreat
    whose way ahead was blocked 2.014 m from her, short of the 2.05 m this asked for on the
    near edge too, stood there to the time limit (room 9507-5); 2.83 m from her, a low box
    below the ring's beams before it, the approach went round by a plan 0.00 m long and
    back, for 180 s (choice room 9106-3); 2.87 m from her, a decoy 0.1 m off the body's
    front beside the front cone, the echo stop held the approach for 220 s (fresh room
    hidden-start-9118-89); 2.82 m from her, a wall 0.2 m off the front diagonal, the approach
    turned to her, `blocked_ahead` planned 0.16 m, the path turned it back, for 235 s (fresh
    room hidden-start-9127-117): the diagonal `blocked_ahead` goes round counts here too."""
    p, m = ctx.p, ctx.mem
    held = m.map_stop_t is not None or m.stop_t is not None
    ahead = front_range(ctx) < p["obstacle_m"] or held or diagonal_near(ctx)
    if not seen_by_marker(ctx) or not ahead or view_hidden(ctx):
        return False
    near = p["follow_min_m"] + p["zone_edge_tol_m"]
    return near <= ctx.range_m <= p["follow_max_m"] - p["blocked_zone_margin_m"]


def in_zone_held(ctx: Ctx) -> bool:
    """Seen inside the follow zone (not its inner part), her chest in view or no plan to
    where it would be, and a stop has held the drive back for `map_blocked_s`: nothing
    behind lets the range open further, and this is enough. Backed into a doorway 2.01 m
    from her, the robot stood there with its back to the jamb for 190 s (choice room
    9106-19)."""
    p, since = ctx.p, ctx.mem.back_stop_t
    if not seen_by_marker(ctx) or view_hidden(ctx) or since is None:
        return False
    held = ctx.t - since >= p["map_blocked_s"]
    return held and within_zone_edges(ctx.range_m, p)


def within_zone_edges(range_m: float, p: dict) -> bool:
    """The range lies in the follow zone by `zone_edge_tol_m` at least: a range read on the
    zone's very edge may be just outside it (she stopped 1.9999 m from the camera, read as
    2.0017 m; the robot idled there to the time limit, fresh room 9507-20)."""
    tol = p["zone_edge_tol_m"]
    return p["follow_min_m"] + tol <= range_m <= p["follow_max_m"] - tol


def out_of_zone(ctx: Ctx) -> bool:
    """Subject outside the follow zone (or no range at all), or on its edge (within_zone_edges)."""
    r = ctx.range_m
    return r is None or not within_zone_edges(r, ctx.p)


def diverged(ctx: Ctx) -> bool:
    """Body and head (on the subject) more than `reset_angle_rad` apart, and no peek on (its
    sidestep turns the body off her line while the head stays on her: realigning undid
    each sidestep, and the robot turned to one and back for 100 s in fresh room
    hidden-start-9116-193)."""
    if ctx.mem.peek.on():
        return False
    return ctx.theta is not None and abs(ctx.theta) > ctx.p["reset_angle_rad"]


def aligned(ctx: Ctx) -> bool:
    return ctx.theta is not None and abs(ctx.theta) <= ctx.p["align_tol_rad"]


def map_held(ctx: Ctx) -> bool:
    """The map's footprint stop has held a forward command for `map_blocked_s` or more: an
    obstacle the ring does not see (between its cones, above its beams) is in the way, and
    waiting gains nothing (room 7101-3 waited 44 s before a door jamb)."""
    since = ctx.mem.map_stop_t
    return since is not None and ctx.t - since >= ctx.p["map_blocked_s"]


def blocked_ahead(ctx: Ctx) -> bool:
    """About to drive forward and an obstruction (not the subject) is closer than obstacle_m
    ahead (unless she is within creeping reach) or than obstacle_diag_m on a diagonal, or the
    map's stop has held the way ahead (map_held)."""
    p, r = ctx.p, ctx.range_m
    if r is None or ctx.theta is None or abs(ctx.theta) >= p["drive_align_rad"]:
        return False
    if approach_target_speed(ctx) <= 0.0:
        return False
    if diagonal_near(ctx) or map_held(ctx):
        return True
    near = front_range(ctx) < min(p["obstacle_m"], r - p["subject_clear_m"])
    return near and not within_creep_reach(ctx)


def halt(ctx: Ctx) -> None:
    """Loop 1 scans: the base follows no one; it only carries the scan on (the body turn
    at the head's limit, or the creep toward a marker seen without a body)."""
    ctx.mem.end_encounter()
    ctx.mem.escape.returning = False  # the trap is remembered: the escape may come yet
    ctx.v, ctx.w = ctx.scan_v, ctx.scan_w


def hold_still(ctx: Ctx) -> None:
    """Idle: align the body with the head, then stand still."""
    settled = ctx.theta is None or abs(ctx.theta) < ctx.p["align_tol_rad"] / 2
    ctx.v, ctx.w = 0.0, 0.0 if settled else _realign_w(ctx)


def arrive(ctx: Ctx) -> None:
    """Reached the follow zone: the encounter and any trap memory are over."""
    ctx.mem.end_encounter()
    ctx.mem.escape.forget_trap()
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
    ctx.mem.retreat.stop()
    ctx.w = _realign_w(ctx)
    if ctx.range_m is None or ctx.theta is None:
        ctx.v = 0.0
        return
    v = approach_target_speed(ctx) * control.alignment_factor(ctx.theta, p)
    if v > 0.0:
        v = min(v, control.obstacle_speed_cap(front_range(ctx), p))
    ctx.v = v
    if v > 0.0 and ctx.pose is not None and arc_meets(ctx, v, ctx.w):
        pass_beside(ctx)


def pass_beside(ctx: Ctx) -> None:
    """The approach's arc meets a kept echo or a person the camera saw (off the map, so the
    map's plans do not go round them): the arc of the fan (pursuit.fan_turn) at half the
    speed that comes nearer her and meets neither them nor a lethal cell; with none, the
    command stands and the echo stop holds it. A child standing 0.11 m inside the margin
    beside the straight way held the approach for all 236 s of fresh room room-9534-1."""
    aim = ctx.mem.subject_xy
    if aim is None:
        return
    v = 0.5 * ctx.v
    w = pursuit.fan_turn(ctx.pose, aim, v, lambda v, w: arc_meets_any(ctx, v, w), ctx.p)
    if w is not None:
        ctx.v, ctx.w = v, w


def realign(ctx: Ctx) -> None:
    """Reset: turn the body in place toward the head (still on the subject)."""
    ctx.v, ctx.w = 0.0, _realign_w(ctx)


def drive_toward(ctx: Ctx, dist: float, bearing: float) -> None:
    """Turn, then drive, to a point (distance, body bearing), slowed near a front echo."""
    ctx.v, ctx.w = control.goto_command(dist, bearing, ctx.p)
    ctx.v = min(ctx.v, control.obstacle_speed_cap(front_range(ctx), ctx.p))
