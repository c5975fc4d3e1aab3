"""The maneuver round an obstruction on the committed side: the paper's Wandering Standpoint
Algorithm in phases (turn, step, evaluate, seek), and the escape's wall follow (`wall`),
until the way to her is clear (see docs/statemachine.md)."""

import math
from dataclasses import dataclass

from .. import control, sensing
from ..context import Ctx, diagonal_near, front_range
from .approach import drive_approach


@dataclass
class ManeuverMemory:
    phase: str = ""  # a key of PHASES while a maneuver is on
    t0: float = 0.0  # when it began
    travel: float = 0.0  # m driven since it began
    step_start: tuple[float, float] | None = None  # odometry frame, where this step began
    heading_ref: float = 0.0  # rad, odometry heading this step holds
    sweep: float = 0.0  # rad turned with the front clear
    extended: bool = False  # the escape's maneuver: wall follow, longer budgets, no abort
    wall_lost_turn: float = 0.0  # rad turned since the escape's wall was last in range
    stall_t: float = 0.0  # when the wall follow last came `wall_stall_m` farther
    stall_travel: float = 0.0  # m, its travel then

    def stop(self) -> None:
        self.phase, self.extended = "", False


def maneuver_spent(ctx: Ctx, factor: float) -> bool:
    """Time or travel over `factor` times the maneuver's budget."""
    p, m = ctx.p, ctx.mem.maneuver
    return (
        ctx.t - m.t0 > factor * p["maneuver_budget_s"] or m.travel > factor * p["maneuver_budget_m"]
    )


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
    m, p = ctx.mem.maneuver, ctx.p
    if m.phase == "evaluate":
        return toward_subject_clear(ctx, p["clear_m"])
    if m.phase != "wall" or m.travel < p["wall_min_travel_m"]:
        return False
    ahead = ctx.theta is not None and abs(ctx.theta) <= p["escape_exit_rad"]
    return ahead and toward_subject_clear(ctx, p["clear_m"] * p["extended_factor"])


def start_maneuver(ctx: Ctx) -> None:
    m = ctx.mem.maneuver
    m.phase, m.sweep, m.travel, m.t0 = "turn", 0.0, 0.0, ctx.t
    m.wall_lost_turn = 0.0
    wander(ctx)


def end_maneuver(ctx: Ctx) -> None:
    ctx.mem.maneuver.stop()
    drive_approach(ctx)


def front_clear_for_step(ctx: Ctx) -> bool:
    p = ctx.p
    return front_range(ctx) > p["standpoint_step_m"] + p["step_margin_m"]


def wander(ctx: Ctx) -> None:
    """One tick of the maneuver: its phase decides what to do (see docs/statemachine.md)."""
    m = ctx.mem.maneuver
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
    m, p = ctx.mem.maneuver, ctx.p
    ctx.v = 0.0
    error = (ctx.theta or 0.0) - ctx.mem.side * p["clear_sweep_rad"]
    if not front_clear_for_step(ctx) or abs(error) <= p["align_tol_rad"] / 2:
        m.phase, m.sweep = "turn", 0.0
        ctx.w = ctx.mem.side * p["maneuver_w"]
        return
    ctx.w = control.clip(control.turn_rate(error, p), -p["maneuver_w"], p["maneuver_w"])


def phase_turn(ctx: Ctx) -> None:
    """Turn toward the chosen side until the front stayed clear over `clear_sweep_rad`."""
    m = ctx.mem.maneuver
    m.sweep = m.sweep + abs(ctx.turned) if front_clear_for_step(ctx) else 0.0
    if m.sweep >= ctx.p["clear_sweep_rad"]:
        if m.extended:
            m.phase, m.stall_t, m.stall_travel = "wall", ctx.t, m.travel
            phase_wall(ctx)
        else:
            begin_step(ctx)
        return
    ctx.v, ctx.w = 0.0, ctx.mem.side * ctx.p["maneuver_w"]


def begin_step(ctx: Ctx) -> None:
    """Step on a heading `step_back_rad` back inside the swept corridor, not at its end: the
    end of the sweep is its edge toward the chosen side. On the paper suite (2 trials with
    alternates) 0.1 rad made every chosen route shorter, 0.2 made some much longer."""
    m = ctx.mem.maneuver
    m.phase = "step"
    m.step_start = ctx.pose[:2] if ctx.pose else None
    back = ctx.mem.side * ctx.p["step_back_rad"]
    m.heading_ref = sensing.wrap(ctx.pose[2] - back) if ctx.pose else 0.0
    phase_step(ctx)


def phase_step(ctx: Ctx) -> None:
    """Drive one standpoint step straight on; an obstruction ends it early."""
    m, p = ctx.mem.maneuver, ctx.p
    done = ctx.pose is None or m.step_start is None
    if not done:
        done = math.dist(ctx.pose[:2], m.step_start) >= p["standpoint_step_m"]
    if front_range(ctx) < p["obstacle_m"] or diagonal_near(ctx):
        m.phase, m.sweep = "turn", 0.0
        ctx.v, ctx.w = 0.0, ctx.mem.side * p["maneuver_w"]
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
    ctx.mem.maneuver.phase = "seek"
    phase_seek(ctx)


def phase_wall(ctx: Ctx) -> None:
    """Extended maneuver: follow the obstruction's wall, kept on the far side of `side`."""
    m, p = ctx.mem.maneuver, ctx.p
    if m.travel - m.stall_travel >= p["wall_stall_m"]:
        m.stall_t, m.stall_travel = ctx.t, m.travel
    lost = control.wall_lateral(ctx.ranges, -ctx.mem.side) > p["wall_lost_m"]
    m.wall_lost_turn = m.wall_lost_turn + abs(ctx.turned) if lost else 0.0
    ctx.v, ctx.w = control.wall_follow(ctx.ranges, -ctx.mem.side, p)
    ctx.v = min(ctx.v, control.obstacle_speed_cap(front_range(ctx), p))


PHASES = {
    "seek": phase_seek,
    "turn": phase_turn,
    "step": phase_step,
    "evaluate": phase_evaluate,
    "wall": phase_wall,
}
