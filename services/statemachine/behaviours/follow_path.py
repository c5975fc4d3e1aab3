"""Loop 2's `follow_path` state: going round along the decider's plan in map mode.

In decider mode `map` the verdict carries a planned path round what blocks the way to the
follow zone round her (docs/path-following.md). Where the paper's robot steps from
standpoint to standpoint (the `maneuver`, the Wandering Standpoint Algorithm), the robot in
map mode follows that path with pure pursuit (pursuit.py), always the newest: the decider
replans every tick as the map changes, so a path that something new blocks is replaced by one
round it, and the escape from a local minimum is not needed. Loop 1 is unchanged: the head
stays on her while the base drives the path, so the body may turn far from her; the 120 deg
reset rule (`diverged`) is not applied in this state (the plan may lead away from her round a
long obstruction), only when the approach takes over again.

Every mode other than `map`, and map mode without a path (no plan: the decider fell back to
the paper's verdict), never enters this state: the guards below read `mode == "map"` and a
non-empty path, so the paper's trajectories are unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import control, pursuit
from ..context import SIDE_NAME, SIDE_OF, Ctx, front_range
from .maneuver import end_maneuver
from .view import map_path

MOVED_M, TURNED_RAD = 0.005, 0.005  # per tick: less is standing still (0.05 m/s, rad/s at 10 Hz)


def body_moving(ctx: Ctx) -> bool:
    """The body moved or turned since the last tick (by odometry)."""
    return ctx.moved > MOVED_M or abs(ctx.turned) > TURNED_RAD


@dataclass
class FollowPathMemory:
    path: np.ndarray | None = None  # the newest non-empty path, odometry frame
    t: float | None = None  # the last tick that brought one
    t0: float = 0.0  # when the path following began
    shut: bool = False  # the held path (none came this tick) met a lethal cell
    turn_dir: int = 0  # last tick's turn in place (+1 left, -1 right, 0 none)
    moving_t: float = 0.0  # the last tick the body moved or turned
    moved_t: float = 0.0  # the last tick the body moved

    def stop(self) -> None:
        self.path, self.t, self.shut, self.turn_dir = None, None, False, 0


def path_ready(ctx: Ctx) -> bool:
    """Map mode, a side committed, this tick's verdict has a path and the pose is known."""
    return ctx.mem.side is not None and ctx.pose is not None and len(map_path(ctx)) > 0


def current_path(ctx: Ctx) -> np.ndarray:
    """The newest path: this tick's, else the last one held (a tick may come without)."""
    path = map_path(ctx)
    return path if len(path) else ctx.mem.follow_path.path


def path_gone(ctx: Ctx) -> bool:
    """The decider has no plan any more, so the paper's maneuver goes round on the committed
    side: no path for longer than `path_hold_s` while she is seen (the decider had her and
    found no way), or, while she is hidden (the decider plans to her last place for its
    `hidden_plan_s`, then not), for longer than `path_hidden_hold_s` or once the held path
    is shut by a lethal cell; at once without a pose or a path."""
    m, p = ctx.mem.follow_path, ctx.p
    if ctx.pose is None or m.path is None:
        return True
    if len(map_path(ctx)):
        return False
    age = ctx.t - m.t
    if ctx.seen:
        return age > p["path_hold_s"]
    return age > p["path_hidden_hold_s"] or m.shut


def path_stuck(ctx: Ctx) -> bool:
    """The body has neither moved nor turned for `path_stuck_s`: a safety stop holds it (the
    ring's stop in nonuniform-scatter-right, 0.07 m beside a block the plan hugged) while the
    path still leads on; or it has only turned for `path_turning_s`, longer than a full turn
    takes (it turned one way and back at a corner every arc off which met the map's stop).
    The paper's maneuver, which reads the ring, takes over; a plan comes back at its next
    standpoint (`plan_at_standpoint`)."""
    m, p = ctx.mem.follow_path, ctx.p
    return ctx.t - m.moving_t > p["path_stuck_s"] or ctx.t - m.moved_t > p["path_turning_s"]


def plan_at_standpoint(ctx: Ctx) -> bool:
    """In the paper's maneuver (no plan, or stuck on one), at a standpoint, a plan is ready."""
    return ctx.mem.maneuver.phase == "evaluate" and path_ready(ctx)


def path_done(ctx: Ctx) -> bool:
    """Within `path_goal_tol_m` of the newest path's end: the approach takes over (she is
    not in the inner zone yet, or `in_zone` would have fired: e.g. hidden, or the goal is at
    the zone's edge)."""
    path = current_path(ctx)
    return pursuit.path_end_distance(ctx.pose, path) <= ctx.p["path_goal_tol_m"]


def start_path(ctx: Ctx) -> None:
    """Entering the state: the plan's length and side in the note, then the first tick."""
    plan = (ctx.verdict or {}).get("plan") or {}
    chosen, length = plan.get("chosen"), None
    if chosen in ("left", "right"):
        length = plan.get(f"{chosen}_m")
    m = ctx.mem.follow_path
    m.t0 = m.moving_t = m.moved_t = ctx.t
    ctx.note = f"plan {chosen or '?'}" + (f" {length:.2f} m" if length is not None else "")
    drive_path(ctx)


def drive_path(ctx: Ctx) -> None:
    """One tick of pure pursuit along the newest path, the head left to loop 1."""
    m = ctx.mem.follow_path
    if body_moving(ctx):
        m.moving_t = ctx.t
    if ctx.moved > MOVED_M:
        m.moved_t = ctx.t
    path = map_path(ctx) if takes_newest(ctx) else np.zeros((0, 2))
    if len(path):
        m.path, m.t = path, ctx.t
    cmd = pursuit.follow(ctx.pose, m.path, front_range(ctx), ctx.grid, ctx.p, m.turn_dir)
    # a held path (no new one this tick) that meets a lethal cell is not replanned round it
    m.shut = not len(path) and cmd.v == 0.0 and cmd.note.startswith("turn in place")
    m.turn_dir = int(math.copysign(1, cmd.w)) if cmd.v == 0.0 and cmd.w != 0.0 else 0
    ctx.v, ctx.w = cmd.v, control.spare_flank(cmd.v, cmd.w, ctx.ranges, ctx.p["stop_m"])
    if cmd.note and not ctx.note:
        ctx.note = cmd.note


def takes_newest(ctx: Ctx) -> bool:
    """This tick's path is followed: it goes round on the committed side (or says no side),
    or the paths have been on the other side for `path_hold_s` (the side is switched then).
    Two plans of about the same length flip from tick to tick (a tie goes to the paper's
    verdict, which flips with the sensor noise); without this hysteresis the robot turned
    one way and the other in the local-minimum room and never left it."""
    m = ctx.mem
    chosen = ((ctx.verdict or {}).get("plan") or {}).get("chosen")
    if chosen not in SIDE_OF or m.side is None or chosen == SIDE_NAME[m.side]:
        return True
    fp = m.follow_path
    if fp.path is not None and ctx.t - fp.t <= ctx.p["path_hold_s"]:
        return False
    m.side = SIDE_OF[chosen]
    ctx.note = ctx.note or f"plan switched to {chosen}"
    return True


def end_path(ctx: Ctx) -> None:
    """The planned path's end reached: the approach takes over, the side still committed."""
    ctx.mem.follow_path.stop()
    end_maneuver(ctx)
