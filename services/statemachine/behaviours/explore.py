"""Exploring: she was never seen, or the searches of her last place are spent. Look round
through a full circle (head and body), then drive on the map to the best viewpoint not yet
scanned from (a frontier of seen space, the far side of something that could hide her, her
last place or where she was heading), look round there, and so on until she is seen.

Loop 1 runs it (the head state `explore`); loop 2 stays `halted` and carries its drive out
(`ctx.scan_v`, `ctx.scan_w`), under the ring's and the map's stops as every command.
The grid work is in `gridplan.py` (docs/search.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .. import control, footprint, gridplan, pursuit, sensing
from ..context import LEFT, RIGHT, Ctx, front_range, held_since
from .head import creep, sweep, track


@dataclass
class ExploreMemory:
    phase: str = ""  # "" (not exploring), "look" or "travel"
    direction: int = LEFT  # the way a look turns the gaze
    turned: float = 0.0  # rad, gaze turned so far in this look
    last_gaze: float | None = None  # rad, odom frame: body yaw + head angle last tick
    goal: tuple[float, float] | None = None  # odom frame, the viewpoint driven to
    kind: str = ""  # what the goal is: frontier, far side, lead
    path: list = field(default_factory=list)  # odom points from where it planned to the goal
    visited: list = field(default_factory=list)  # viewpoints scanned from
    failed: list = field(default_factory=list)  # [(xy, t)]: viewpoints unreachable or given up
    bumps: list = field(default_factory=list)  # [(xy, t)]: what the ring stopped a travel at
    checked_t: float = -math.inf  # when the path was last checked against the map
    best_m: float = math.inf  # m, nearest it came to the goal
    best_t: float = 0.0  # when it last came nearer by explore_progress_m
    travel_t: float = 0.0  # when the travel began
    head_dir: int = LEFT  # the way the head sweeps while travelling
    first_t: float | None = None  # the first tick a guard of this module saw
    marker_gaze: float | None = None  # rad, odom frame: the gaze when her marker last showed
    held_t: float | None = None  # since when the travel has wanted to drive and crawled
    suspects: list = field(default_factory=list)  # [(xy, t)]: bodies with a hidden chest lately
    target: tuple[float, float] | None = None  # odom: the suspect a travel holds the gaze on
    replans: int = 0  # times this travel was planned again after a stop held it
    replan_t: float = -math.inf  # when it last was
    replan_xy: tuple[float, float] | None = None  # odom: where it began, or was last replanned
    backup_t: float | None = None  # since when it backs off a front echo (None: not)
    backups: int = 0  # back-offs this travel

    def stop(self) -> None:
        """She is seen: the exploration ends; what was scanned from is forgotten."""
        self.phase, self.goal, self.path, self.visited = "", None, [], []
        self.failed, self.bumps, self.suspects, self.target = [], [], [], None

    def recent_failures(self, t: float, retry_s: float) -> list:
        """Viewpoints given up less than retry_s ago (the map has grown since an older one
        failed)."""
        return [xy for xy, t0 in self.failed if t - t0 < retry_s]

    def excluded(self, t: float, retry_s: float) -> list:
        """Viewpoints not to drive to now: those scanned from and the recent failures."""
        return self.visited + self.recent_failures(t, retry_s)

    def recent_suspects(self, t: float, keep_s: float) -> list:
        """Bodies with a hidden chest reported less than keep_s ago (odom points)."""
        return [xy for xy, t0 in self.suspects if t - t0 < keep_s]

    def obstacles(self, t: float, keep_s: float) -> list:
        """What the ring stopped a travel at, less than keep_s ago."""
        return [xy for xy, t0 in self.bumps if t - t0 < keep_s]


# ---------------------------------------------------------------- guards


def explore_due(ctx: Ctx) -> bool:
    """Exploring is on (`explore_v` > 0), the pose is known, and either she has never been
    seen for `explore_first_s` since the trial began, or the searches of her last place
    are spent (`search_max`) and a scan since has lasted `search_after_s`. Scanning in place
    never shows her behind a wardrobe or in the next room."""
    m, p = ctx.mem, ctx.p
    if m.explore.first_t is None:
        m.explore.first_t = ctx.t  # bookkeeping: when the trial began, for the first case
    if p["explore_v"] <= 0 or ctx.pose is None:
        return False
    if m.last_seen_t is None:
        return ctx.t - m.explore.first_t >= p["explore_first_s"]
    s = m.search
    spent = s.count >= p["search_max"] and s.scan_t0 is not None
    return spent and ctx.t - s.scan_t0 >= p["search_after_s"]


# ---------------------------------------------------------------- actions


def start_explore(ctx: Ctx) -> None:
    """Begin with a look round from where it stands (the head's sweep alone does not see
    behind the body)."""
    e = ctx.mem.explore
    begin_look(e, ctx.head)
    ctx.note = "explore: look round"
    explore_step(ctx)


def explore_found(ctx: Ctx) -> None:
    """She is seen: the exploration ends, the head tracks her."""
    ctx.mem.explore.stop()
    track(ctx)


def explore_glimpse(ctx: Ctx) -> None:
    """Her marker shows but no body is locked (a door's jamb or a block's edge hides part
    of her): drive on the map to a standpoint `explore_glimpse_m` along the gaze, the head
    held on that gaze, planned again at most every `explore_check_s`. The scan's creep went
    straight on and, with a wall ahead, swept the marker away; the look round that followed
    came back to it 8 s later, for the rest of the trial (dev rooms 7101-4 and 7101-6).
    Without a map or a reachable standpoint it creeps as the scan does."""
    e, p = ctx.mem.explore, ctx.p
    if ctx.pose is None:
        creep(ctx)
        return
    e.marker_gaze = ctx.pose[2] + ctx.head
    if e.phase == "travel" and e.kind == "marker" and ctx.t - e.checked_t < p["explore_check_s"]:
        travel(ctx)
        return
    if plan_to_marker(ctx):
        travel(ctx)
    elif ctx.grid is None:
        creep(ctx)
    else:
        explore_step(ctx)  # the creep went straight on into what held it


def plan_to_marker(ctx: Ctx) -> bool:
    """Travel to a standpoint toward her marker (kind `marker`); False when none is
    reachable on the map."""
    e, p, g = ctx.mem.explore, ctx.p, coarse(ctx)
    if g is None:
        return False
    cell = gridplan.ray_standpoint(
        g, ctx.pose[:2], e.marker_gaze, p["explore_glimpse_m"], p["explore_glimpse_snap_m"]
    )
    failed = e.recent_failures(ctx.t, p["explore_retry_s"])
    if cell is None or gridplan.near_any(g.centre(cell), failed, p["explore_glimpse_snap_m"]):
        return False  # none, or the one a stop held it short of a moment ago
    path = gridplan.path_to(
        g, ctx.pose[:2], cell, p["explore_unknown_cost"], p["explore_near_cost"]
    )
    if path is None:
        return False
    goal = g.centre(cell)
    chained = e.phase == "travel" and e.kind == "marker"
    e.phase, e.goal, e.path, e.kind = "travel", goal, path, "marker"
    if chained:
        continue_travel(e, ctx.t, gridplan.path_remaining(path, ctx.pose[:2]))
    else:
        begin_travel(e, ctx.t, ctx.pose[:2])
    ctx.note = f"explore: toward her marker at ({goal[0]:.2f}, {goal[1]:.2f})"
    return True


def continue_travel(e: ExploreMemory, t: float, remaining_m: float) -> None:
    """A marker travel planned again to a new standpoint (her marker seen along another
    gaze) goes on with the travel's clocks: progress is coming nearer the new standpoint
    than `remaining_m`, timed from the last progress toward any of them. Each new
    standpoint restarted the clocks: in fresh room hidden-start-9127-81 two standpoints
    took turns every second as the marker came and went with the body's turn, the robot
    turned in place for 220 s, and `explore_stuck_s` never came."""
    e.best_m, e.checked_t = remaining_m, t


def explore_step(ctx: Ctx) -> None:
    """One tick of the exploration: look round, or travel to the viewpoint."""
    e = ctx.mem.explore
    if ctx.pose is None:
        sweep(ctx)
        return
    if e.phase == "travel":
        travel(ctx)
    else:
        look(ctx)


# ---------------------------------------------------------------- look round


def begin_look(e: ExploreMemory, head: float) -> None:
    """A look turns the gaze the way the head has more travel left: from one limit the head
    alone sweeps 340 deg at 120 deg/s, with the body's turn added; turned toward the limit
    it nearly sat at, the body alone turned the gaze, at 46 deg/s (a look took 5.6 s, not 2;
    choice room 9106-7)."""
    e.phase, e.turned, e.last_gaze = "look", 0.0, None
    e.direction = RIGHT if head > 0 else LEFT


def gaze_turned(e: ExploreMemory, gaze: float) -> float:
    """Gaze turned (rad) the look's way since last tick; never negative."""
    if e.last_gaze is None:
        return 0.0
    return max(0.0, sensing.wrap(gaze - e.last_gaze) * e.direction)


def look(ctx: Ctx) -> None:
    """Turn head and body the same way until the gaze has turned `explore_look_rad`; then
    the place is scanned from and the next viewpoint is chosen."""
    e, p = ctx.mem.explore, ctx.p
    gaze = ctx.pose[2] + ctx.head
    e.turned += gaze_turned(e, gaze)
    e.last_gaze = gaze
    if e.turned >= p["explore_look_rad"]:
        e.visited.append(ctx.pose[:2])
        if choose_next(ctx):
            travel(ctx)
            return
        begin_look(e, ctx.head)
    ctx.head_target, ctx.head_rate = e.direction * p["head_limit_rad"], p["explore_look_rate"]
    ctx.scan_v, ctx.scan_w = 0.0, e.direction * p["explore_look_w"]


# ---------------------------------------------------------------- travel


def leads(ctx: Ctx) -> list:
    """Her last place and where she was heading (her last velocity carried on for the time
    since, at most `explore_lead_max_m`), when she was ever seen."""
    s, m, p = ctx.mem.search, ctx.mem, ctx.p
    if s.last_place is None:
        return []
    out = [s.last_place]
    if s.velocity is not None and m.last_seen_t is not None:
        dt = ctx.t - m.last_seen_t
        dx, dy = s.velocity[0] * dt, s.velocity[1] * dt
        reach = math.hypot(dx, dy)
        if reach > 1e-6:
            k = min(1.0, p["explore_lead_max_m"] / reach)
            out.append((s.last_place[0] + k * dx, s.last_place[1] + k * dy))
    return out


def coarse(ctx: Ctx):
    """The grid to plan on: coarsened, inflated, with what the ring met lately."""
    grid, p = ctx.grid, ctx.p
    if grid is None:
        return None
    g = gridplan.coarse_grid(
        grid, p["explore_coarsen"], p["explore_radius_m"], p["explore_clear_m"]
    )
    bumps = ctx.mem.explore.obstacles(ctx.t, p["explore_bump_s"])
    return gridplan.with_obstacles(g, bumps, p["explore_bump_radius_m"])


def choose_next(ctx: Ctx) -> bool:
    """Plan to the best viewpoint on the map; True when one is reachable (then travel)."""
    e, g = ctx.mem.explore, coarse(ctx)
    if g is None:
        return False
    avoid = e.excluded(ctx.t, ctx.p["explore_retry_s"])
    suspects = e.recent_suspects(ctx.t, ctx.p["explore_suspect_keep_s"])
    goal, path, kind, unreachable = gridplan.plan(
        g, ctx.pose[:2], leads(ctx), avoid, ctx.p, suspects
    )
    e.failed.extend((xy, ctx.t) for xy in unreachable)
    if goal is None:
        ctx.note = "explore: no viewpoint left, look again"
        e.failed.clear()  # the next look may reach what failed on a smaller map
        return False
    e.phase, e.goal, e.path, e.kind = "travel", goal, path, kind
    begin_travel(e, ctx.t, ctx.pose[:2])
    e.target = min(suspects, key=lambda xy: math.dist(xy, goal)) if kind == "suspect" else None
    ctx.note = f"explore: to a {kind} viewpoint at ({goal[0]:.2f}, {goal[1]:.2f})"
    return True


def begin_travel(e: ExploreMemory, t: float, xy) -> None:
    """A travel starts at xy: progress, its checks and its replans counted from now."""
    e.best_m, e.best_t, e.travel_t, e.checked_t = math.inf, t, t, t
    e.replans, e.replan_t, e.replan_xy = 0, -math.inf, (float(xy[0]), float(xy[1]))
    e.backup_t, e.backups = None, 0


def start_backup(ctx: Ctx) -> bool:
    """A stop held the travel with the front sensor or a front diagonal within
    `explore_backup_front_m` of an echo and
    nothing behind within `explore_backup_clear_m`: back off `explore_backup_s` at
    `explore_backup_v` (once a travel), then plan again from there (Nav2's backup recovery).
    Nose to a doorway's jamb, each path from there began through the jamb, and the robot gave
    up four viewpoints in a row where it stood (choice room hidden-start-9106-22)."""
    e, p = ctx.mem.explore, ctx.p
    if p["explore_backup_s"] <= 0 or e.backups >= 1:
        return False
    n = len(ctx.ranges)
    if not sensing.nearest_in(ctx.ranges, sensing.front_indices(n)) < p["explore_backup_front_m"]:
        return False
    if sensing.nearest_in(ctx.ranges, sensing.back_indices(n)) < p["explore_backup_clear_m"]:
        return False
    e.backup_t, e.backups, e.held_t = ctx.t, e.backups + 1, None
    ctx.note = "explore: held nose to an echo, backing off"
    back_off(ctx)
    return True


def back_off(ctx: Ctx) -> None:
    """Straight back at `explore_backup_v`, the head sweeping as in a travel."""
    ctx.scan_v, ctx.scan_w = -ctx.p["explore_backup_v"], 0.0
    sweep_head(ctx)


def backing_up(ctx: Ctx) -> bool:
    """A back-off is on this tick (its command set); at its end the travel is planned again
    from where it stands (True then too, the command that of the new path)."""
    e, p = ctx.mem.explore, ctx.p
    if e.backup_t is None:
        return False
    if ctx.t - e.backup_t < p["explore_backup_s"]:
        back_off(ctx)
        return True
    e.backup_t, e.replan_xy = None, None
    e.replan_t = ctx.t  # holds are counted from here
    if not replan_from_here(ctx):
        give_up_goal(ctx, "no way after backing off")
        return True
    drive_path(ctx)
    return True


def replan_held(ctx: Ctx) -> bool:
    """A stop held the travel after it came `explore_replan_moved_m` from where it began (or
    was last replanned): plan to the same viewpoint again from here, round what the ring met
    (`remember_bump`), at most `explore_replans` times a travel; True when a path was found.
    Giving the viewpoint up at once, the robot gave up 4 of 12 viewpoints at a wall's corner
    that pure pursuit cut, and looked for her 131 s (fresh room hidden-start-9116-107). A
    travel held where it began is not replanned: in a doorway the same path was held again,
    viewpoint after viewpoint (choice room hidden-start-9106-22)."""
    e, p = ctx.mem.explore, ctx.p
    if e.replans >= p["explore_replans"] or e.replan_xy is None:
        return False
    if math.dist(ctx.pose[:2], e.replan_xy) < p["explore_replan_moved_m"]:
        return False
    if not replan_from_here(ctx):
        return False
    e.replans += 1
    ctx.note = f"explore: held by a stop, planned again ({e.replans})"
    return True


def replan_from_here(ctx: Ctx) -> bool:
    """The path to the travel's goal planned again from the pose (round what the ring
    met); False, the path kept, when there is none."""
    e, p, g = ctx.mem.explore, ctx.p, coarse(ctx)
    if g is None:
        return False
    path = gridplan.path_to(
        g, ctx.pose[:2], g.cell_of(e.goal), p["explore_unknown_cost"], p["explore_near_cost"]
    )
    if path is None:
        return False
    e.path, e.replan_t, e.held_t = path, ctx.t, None
    e.replan_xy = (float(ctx.pose[0]), float(ctx.pose[1]))
    e.best_m, e.best_t = math.inf, ctx.t
    return True


def give_up_goal(ctx: Ctx, why: str) -> None:
    """The goal cannot be reached now: not tried again for `explore_retry_s`; look round
    here. A suspect's standpoint given up is followed at once by the next best viewpoint
    (most often another standpoint round that body, worth `explore_suspect_bonus_m`), with
    no look round: the body whose chest is hidden is still where it was, and a look finds
    nothing new there (choice room 9106-29 looked round three times on its way to one)."""
    e = ctx.mem.explore
    e.failed.append((e.goal, ctx.t))
    e.held_t = None
    ctx.note = f"explore: viewpoint given up ({why})"
    if e.kind == "suspect" and choose_next(ctx):
        ctx.note = f"explore: viewpoint given up ({why}), on to a {e.kind} viewpoint"
        drive_path(ctx)  # not travel(): a stop that still holds would give this one up too
        return
    begin_look(e, ctx.head)
    look(ctx)


def travel(ctx: Ctx) -> None:
    """Drive along the path to the goal; a goal reached starts a look, one the map now
    shows blocked is planned to again, one not come nearer to for `explore_stuck_s` (or
    after `explore_travel_s`) is given up."""
    e, p, xy = ctx.mem.explore, ctx.p, ctx.pose[:2]
    if math.dist(xy, e.goal) <= p["explore_goal_tol_m"]:
        begin_look(e, ctx.head)
        look(ctx)
        return
    if backing_up(ctx):
        return
    if stop_held(ctx):
        remember_bump(ctx)
        if start_backup(ctx):
            return
        if replan_held(ctx):
            drive_path(ctx)
            return
        give_up_goal(ctx, "held by a stop")
        return
    dist = gridplan.path_remaining(e.path, xy)
    if dist < e.best_m - p["explore_progress_m"]:
        e.best_m, e.best_t = dist, ctx.t
    if ctx.t - e.best_t > p["explore_stuck_s"] or ctx.t - e.travel_t > p["explore_travel_s"]:
        give_up_goal(ctx, "no progress")
        return
    if ctx.t - e.checked_t >= p["explore_check_s"] and not recheck_path(ctx):
        give_up_goal(ctx, "blocked on the map")
        return
    drive_path(ctx)


def stop_held(ctx: Ctx) -> bool:
    """For `explore_held_s` the travel has wanted to drive but crawled (slowed by a front
    echo) or the ring's or the map's stop held it: waiting there gains nothing (a decoy
    stood in the way for 8 s, a wall inside the map stop's margin for 30 s). Counted from
    the travel's last replan at the earliest."""
    e = ctx.mem.explore
    held = [s for s in (ctx.mem.stop_t, e.held_t) if s is not None]
    return bool(held) and ctx.t - max(min(held), e.replan_t) >= ctx.p["explore_held_s"]


def crawl_range(p: dict) -> float:
    """Front echo (m) below which the obstacle's speed cap is under `explore_crawl_v`."""
    return p["stop_m"] + p["explore_crawl_v"] / p["slow_gain"]


def remember_bump(ctx: Ctx) -> None:
    """A front echo where the travel crawls: something the map does not hold (a person)
    is there; plans keep off it for `explore_bump_s`."""
    front, p = front_range(ctx), ctx.p
    if not front < crawl_range(p):
        return
    reach = p["explore_radius_m"] + front
    x, y, yaw = ctx.pose
    ctx.mem.explore.bumps.append(((x + reach * math.cos(yaw), y + reach * math.sin(yaw)), ctx.t))


def recheck_path(ctx: Ctx) -> bool:
    """The path still clear on this tick's map, or planned again round what was seen on it;
    False when the goal is no longer reachable (or now blocked itself)."""
    e, g = ctx.mem.explore, coarse(ctx)
    e.checked_t = ctx.t
    if g is None or not gridplan.path_blocked(g, e.path):
        return True
    p = ctx.p
    path = gridplan.path_to(
        g, ctx.pose[:2], g.cell_of(e.goal), p["explore_unknown_cost"], p["explore_near_cost"]
    )
    if path is None:
        return False
    e.path = path
    return True


def drive_path(ctx: Ctx) -> None:
    """Steer at a point `explore_lookahead_m` along the path: turn first, then drive at most
    `explore_v`, slowed near a front echo; the head sweeps +-`explore_head_rad`."""
    e, p = ctx.mem.explore, ctx.p
    aim = gridplan.carrot(e.path, ctx.pose[:2], p["explore_lookahead_m"])
    dist, bearing = sensing.polar_from(ctx.pose, aim)
    want = min(p["explore_v"], dist) * control.alignment_factor(bearing, p)
    ctx.scan_v = min(want, control.obstacle_speed_cap(front_range(ctx), p, p["explore_v"]))
    ctx.scan_w = control.turn_rate(bearing, p)
    if arc_meets_echo(ctx) or arc_meets_map(ctx):
        pass_obstruction(ctx, aim)
    ctx.scan_w = control.spare_flank(ctx.scan_v, ctx.scan_w, ctx.ranges, p["stop_m"])
    crawling = want > p["explore_crawl_v"] and ctx.scan_v < p["explore_crawl_v"]
    e.held_t = held_since(e.held_t, crawling, ctx.t)
    if e.kind == "marker":
        hold_gaze(ctx, e.marker_gaze)
        return
    if e.kind == "suspect":
        hold_gaze(ctx, math.atan2(e.target[1] - ctx.pose[1], e.target[0] - ctx.pose[0]))
        return
    sweep_head(ctx)


def sweep_head(ctx: Ctx) -> None:
    """The head sweeps +-`explore_head_rad` while the body travels."""
    e, p = ctx.mem.explore, ctx.p
    limit = e.head_dir * p["explore_head_rad"]
    if abs(ctx.head - limit) <= p["scan_limit_tol"]:
        e.head_dir = -e.head_dir
        limit = -limit
    ctx.head_target, ctx.head_rate = limit, p["scan_rate"]


def pass_obstruction(ctx: Ctx, aim) -> None:
    """The travel's arc meets a recent echo or a lethal cell: the arc of the fan
    (pursuit.fan_turn) at half the speed that comes nearer the carrot and meets neither an
    echo nor a lethal cell; else a turn in place (a disc turning on the spot meets
    nothing). Beside a wardrobe the copies of its corner's echo, spread across the cone,
    lay in seen free space beside the way: turning in place toward the carrot gained
    nothing, a stop held for `explore_held_s` gave the viewpoint up, and so did the next
    eight (choice room hidden-start-9106-33, found at 81.9 s)."""
    v = 0.5 * ctx.scan_v
    w = pursuit.fan_turn(ctx.pose, aim, v, lambda v, w: arc_meets_any(ctx, v, w), ctx.p)
    ctx.scan_v, ctx.scan_w = (v, w) if w is not None else (0.0, ctx.scan_w)


def arc_meets_any(ctx: Ctx, v: float, w: float) -> bool:
    """The arc of (v, w) meets a kept echo (arc_meets) or, with the map stop's margin, a
    lethal cell (pursuit.sweep_hits): a stop would hold it."""
    return arc_meets(ctx, v, w) or pursuit.sweep_hits(ctx.grid, ctx.pose, v, w, ctx.p)


def arc_meets_map(ctx: Ctx) -> bool:
    """The arc the travel commands sweeps the body, with the map stop's margin, into a
    lethal cell over `map_horizon_s`: the map's stop would hold it. At a door 0.85 m wide
    the straight arc to the carrot met a jamb's cell, and every travel through the door was
    held there and given up (fresh room hidden-start-9118-147)."""
    return pursuit.sweep_hits(ctx.grid, ctx.pose, ctx.scan_v, ctx.scan_w, ctx.p)


def arc_meets_echo(ctx: Ctx) -> bool:
    """The arc the travel commands brings the body within its margin of a
    recent ring echo over `map_horizon_s`: the ring's stop reads the front cones only and
    the map leaves people out, so an arc at 0.3 m/s swung the body into a decoy 70 deg off
    its heading, seen by the diagonal cone 1 s before (choice room 9103-3, with
    explore_info_weight 0.1)."""
    return arc_meets(ctx, ctx.scan_v, ctx.scan_w)


def arc_meets(ctx: Ctx, v: float, w: float) -> bool:
    """The arc of (v, w) over `map_horizon_s` brings the body within its margin of a kept
    echo (arc_meets_echo)."""
    points, margins = ctx.mem.echo_points()
    reach = ctx.p["explore_radius_m"] + margins
    return footprint.arc_meets_points(ctx.pose, v, w, reach, ctx.p["map_horizon_s"], points)


def hold_gaze(ctx: Ctx, gaze: float) -> None:
    """Head toward an odom-frame direction (within its travel), at the scan's rate: the
    marker stays in view while the body turns along the path."""
    p, limit = ctx.p, ctx.p["head_limit_rad"]
    ctx.head_target = max(-limit, min(limit, sensing.wrap(gaze - ctx.pose[2])))
    ctx.head_rate = p["scan_rate"]


def remember_suspects(ctx: Ctx) -> None:
    """The locker's bodies with a hidden chest (`locker/subject` `suspects`) as odom points:
    a report within `explore_suspect_merge_m` of a remembered one moves it, others are
    added; those not reported for `explore_suspect_keep_s` are forgotten."""
    e, p = ctx.mem.explore, ctx.p
    reports = (ctx.subject or {}).get("suspects") or []
    if ctx.pose is None:
        return
    kept = [(xy, t0) for xy, t0 in e.suspects if ctx.t - t0 < p["explore_suspect_keep_s"]]
    for s in reports:
        xy = sensing.subject_world(ctx.pose, ctx.head, float(s["bearing"]), float(s["range_m"]))
        kept = [(q, t0) for q, t0 in kept if math.dist(q, xy) > p["explore_suspect_merge_m"]]
        kept.append((xy, ctx.t))
    e.suspects = kept
