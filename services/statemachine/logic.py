"""State machine service logic: both loops each tick, then the safety stops (no I/O)."""

import copy
import logging
import math

import numpy as np

from services.common import plausible
from services.common.bodies import bodies_xy, body_near
from services.common.params import load_params

from . import footprint, limits, sensing
from .behaviours import explore, view
from .behaviours.follow_path import body_moving
from .behaviours.head import encounter_on
from .behaviours.pathfinding import PathfindingMemory
from .context import SIDE_NAME, Ctx, held_since
from .loops import BASE_TABLE, HEAD_TABLE
from .memory import Memory
from .tables import Machine

# Without any of these the base must not move: the verdict stands for the depth camera's
# chain (a dead kinect or decider silences it) and the grid for what the ring cannot see
# (table tops); in lock-step every input is there each tick, so this only acts in real time.
ALWAYS_NEEDED = (
    "locker/subject",
    "ultrasonic/ranges",
    "state/turntable",
    "decider/verdict",
    "mapper/grid",
)
log = logging.getLogger("carmi")
LOG_EVERY = 100  # a non-finite command is logged the first time, then once per this many


def needed_inputs(base: str, seen: bool) -> tuple[str, ...]:
    """Inputs without which the base must not move in this state."""
    needed = ALWAYS_NEEDED
    if base in ("maneuver", "follow_path", "reset") or not seen:
        needed += ("state/odometry",)
    if base in ("pathfinding", "follow_path"):
        needed += ("decider/verdict",)
    return needed


def stale_reason(inputs: dict, needed: tuple[str, ...], refused: dict | None = None) -> str | None:
    """Why the base must not move for want of an input: stale ones, and refused ones with
    their field (plausible.py), or None."""
    refused = refused or {}
    missing = [k for k in needed if inputs.get(k) is None]
    stale = [k for k in missing if k not in refused]
    parts = [f"stale: {', '.join(stale)}"] if stale else []
    parts += [f"refused {k}: {refused[k]}" for k in missing if k in refused]
    return "; ".join(parts) or None


# base states that go round the paper's way, steered by the ring (the WSA maneuver)
RING_STEERED = frozenset({"pathfinding", "maneuver", "reset"})


def motion_stop_reason(v: float, ranges_m, stop_m: float) -> str | None:
    """A reason when anything is inside stop_m in the direction of motion, else None."""
    if v == 0.0:
        return None
    n = len(ranges_m)
    ahead = sensing.front_indices(n) if v > 0 else sensing.back_indices(n)
    nearest = sensing.nearest_in(ranges_m, ahead)
    if nearest < stop_m:
        where = "front" if v > 0 else "back"
        return f"{where} {nearest:.2f} m < stop_m {stop_m:.2f} m"
    return None


def map_hold_start(since: float | None, stop_reason: str | None, v: float, t: float):
    """When a stop (the map's, or with the ring's too) began holding a forward command:
    kept while it holds one (t on its first tick), None on a tick it does not (the guards
    map_held and the exploration's stop_held read it)."""
    return held_since(since, stop_reason is not None and v > 0.0, t)


def subject_seen(subject: dict | None) -> bool:
    return bool(subject and subject.get("locked") and subject.get("bearing") is not None)


def head_event(seen: bool, subject: dict | None) -> str:
    """`seen` (locked), `glimpsed` (her marker in view, no body locked) or `unseen`."""
    if seen:
        return "seen"
    return "glimpsed" if subject and subject.get("marker_visible") else "unseen"


def implausible_hold(subject: dict, pose, head: float, known_xy, jump_m: float) -> bool:
    """A lock held without the marker (`hold`) on a body far from where she was: the depth
    camera re-used a tracking id for someone else; only a marker lock may move her that far."""
    if subject.get("how") != "hold" or known_xy is None or pose is None:
        return False
    if subject.get("range_m") is None:
        return False
    xy = sensing.subject_world(pose, head, float(subject["bearing"]), float(subject["range_m"]))
    return math.dist(xy, known_xy) > jump_m


class Logic:
    name = "statemachine"

    def __init__(self, params: dict | None = None):
        self.base_params = load_params("statemachine", params)
        # the service's life, not one trial's
        self.counters = {"nonfinite_command": 0, "refused_input": 0}
        self.reset()

    def reset(self, seed: int = 0, overrides: dict | None = None) -> None:
        """A new trial: fresh loops and memory; overrides may force the first verdict."""
        overrides = dict(overrides or {})
        force = overrides.pop("force_first_verdict", None) or None
        if force not in (None, "left", "right"):
            raise ValueError(f"force_first_verdict must be left, right or null, not {force!r}")
        unknown = sorted(set(overrides) - set(self.base_params))
        if unknown:  # a typo must not pass silently
            raise KeyError(f"overrides: unknown parameter(s) for statemachine: {unknown}")
        self.p = {**self.base_params, **overrides}
        first = force or (self.p["force_first_verdict"] or None)
        self.mem = Memory(pathfinding=PathfindingMemory(force_first=first))
        self.head = Machine("head", HEAD_TABLE, "scan")
        self.base = Machine("base", BASE_TABLE, "halted")
        self.fired = None
        self.sent = limits.Sent()  # the base is at rest when a trial begins
        self.stale = False
        self.refused: dict[str, str] = {}  # this tick's implausible inputs: topic -> reason

    def step(self, inputs: dict, t: float) -> dict:
        inputs = self.refuse_implausible(inputs)
        ctx = self.context(inputs, t)
        ctx.base = self.base.state
        transitions = []
        head = self.head.fire(head_event(ctx.seen, ctx.subject), ctx)
        if head.changed:
            transitions.append(self.record("head", head, ctx))
        ctx.note = ""
        base = self.base.fire("sense" if self.head.state == "locked" else "lost", ctx)
        if base.changed:
            transitions.append(self.record("base", base, ctx))
        self.fired = (head, base)  # the rows of this tick, for tests and logs
        safety = self.apply_safety(ctx, inputs)
        self.remember(ctx)
        return self.outputs(ctx, transitions, safety)

    # ------------------------------------------------------------ the tick's context

    def refuse_implausible(self, inputs: dict) -> dict:
        """The inputs with those no sensor can have measured handed on as missing (counted,
        logged the first time and then once per LOG_EVERY)."""
        inputs, self.refused = plausible.refuse_implausible(inputs, self.p)
        for topic, reason in self.refused.items():
            self.counters["refused_input"] += 1
            n = self.counters["refused_input"]
            if n == 1 or n % LOG_EVERY == 0:
                log.warning("statemachine: refused %s: %s (%d so far)", topic, reason, n)
        return inputs

    def context(self, inputs: dict, t: float) -> Ctx:
        m = self.mem
        ctx = Ctx(t=t, p=self.p, mem=m, subject=inputs.get("locker/subject"))
        ctx.verdict = inputs.get("decider/verdict")
        ctx.grid = inputs.get("mapper/grid")
        self.read_ranges(ctx, inputs.get("ultrasonic/ranges"))
        turntable = inputs.get("state/turntable")
        ctx.head = float(turntable["angle"]) if turntable else m.head_target
        self.read_odometry(ctx, inputs.get("state/odometry"))
        self.read_echoes(ctx)
        self.read_people(ctx, inputs.get("kinect/bodies"))
        ctx.seen = subject_seen(ctx.subject) and not implausible_hold(
            ctx.subject, ctx.pose, ctx.head, m.subject_xy, self.p["hold_jump_m"]
        )
        self.locate_subject(ctx)
        return ctx

    @staticmethod
    def read_ranges(ctx: Ctx, ranges: dict | None) -> None:
        if ranges is None:
            return
        ctx.ranges = np.asarray(ranges["ranges_m"], dtype=float)
        ctx.bearings = np.asarray(ranges["bearings"], dtype=float)

    def read_echoes(self, ctx: Ctx) -> None:
        """The ring's echoes within `echo_near_m` that the map does not explain (no lethal
        cell within `echo_mapped_m`: people, whom the mapper leaves out), kept for
        `echo_keep_s` of motion (odom points, each spread across its cone): what lies beside
        the body between the cones now was in one of them a moment ago. Walls are left to
        the map's swept stop: counted too, they held every travel along a wall."""
        if ctx.pose is None:
            return
        p = self.p
        now = footprint.echo_points(
            ctx.pose, ctx.ranges, ctx.bearings, p["ring_radius_m"],
            p["echo_spread_rad"], p["echo_near_m"],
        )  # fmt: skip
        keep = footprint.unmapped_mask(now, ctx.grid, p["echo_mapped_m"])
        person = self.person_echoes(now, ctx.grid)
        margins = np.where(person, p["echo_clear_m"], p["echo_clear_unseen_m"])
        self.mem.keep_echoes(
            ctx.t, body_moving(ctx), now[keep], margins[keep], p["echo_keep_s"], person[keep]
        )

    def read_people(self, ctx: Ctx, bodies: dict | None) -> None:
        """The camera's bodies but hers (odom points) kept as people the sweep must not meet,
        each at its last place for `people_keep_s` of the body moving or turning: the mapper
        leaves people out, and the ring's cones have gaps. Exploring with the head swept
        left, the body drove at 0.4 m/s into a child it had seen on its right 1.5 s before,
        standing in the gap beside the front cone (fresh room hidden-start-9122-145)."""
        if ctx.pose is None:
            return
        p = self.p
        mine = (ctx.subject or {}).get("id") if (ctx.subject or {}).get("locked") else None
        seen = (bodies or {}).get("bodies") or []
        others = [b for b in seen if b["id"] != mine and body_near(b, p["people_max_m"])]
        xy = bodies_xy(others, ctx.pose, ctx.head, p["camera_forward_m"], p["people_max_m"])
        ids = [b["id"] for b in others]
        self.mem.keep_people(ids, xy, p["echo_clear_m"], p["people_keep_s"])

    def person_echoes(self, points: np.ndarray, grid: dict | None) -> np.ndarray:
        """(K,) bool: which echo points (`footprint.echo_points` order: the axis points
        first, then their spread copies) lie on their sensor's axis in a cell the map has
        seen, so most likely on a person: they keep `echo_clear_m`, a child's radius, and age
        only while the body moves; the rest keep `echo_clear_unseen_m` and age by the clock.
        A spread copy already stands for her width across the cone, and beside a wardrobe's
        corner the copies of its echo fell in seen free space 0.18 m off it: a radius there
        held every travel past it (choice room 9106-33). Where the map has seen nothing a
        wall may stand, and a radius held a U's arm (the ring alone); all of them kept while
        standing held the body beside a passage's jambs (choice room passage-9602-9)."""
        axis = footprint.on_axis(len(points), self.p["echo_spread_rad"])
        return axis & footprint.known_cells(points, grid)

    def read_odometry(self, ctx: Ctx, odom: dict | None) -> None:
        if odom is None:
            return
        ctx.pose = (float(odom["x"]), float(odom["y"]), float(odom["yaw"]))
        last = self.mem.last_pose
        if last is not None:
            ctx.moved = math.dist(ctx.pose[:2], last[:2])
            ctx.turned = sensing.wrap(ctx.pose[2] - last[2])
        still = not body_moving(ctx)
        self.mem.still_t = held_since(self.mem.still_t, still, ctx.t)

    def locate_subject(self, ctx: Ctx) -> None:
        """Subject direction and range: from the locker when seen, else by dead reckoning."""
        m = self.mem
        if ctx.seen:
            ctx.theta = sensing.subject_body_bearing(ctx.head, float(ctx.subject["bearing"]))
            r = ctx.subject.get("range_m")
            ctx.range_m = float(r) if r is not None else None
            m.last_seen_t = ctx.t
            if ctx.range_m is not None and ctx.pose is not None:
                m.subject_xy = sensing.subject_world(
                    ctx.pose, ctx.head, float(ctx.subject["bearing"]), ctx.range_m
                )
        elif m.subject_xy is not None and ctx.pose is not None:
            ctx.range_m, ctx.theta = sensing.polar_from(ctx.pose, m.subject_xy)
        else:
            ctx.theta = m.theta
        if ctx.theta is not None:
            m.theta = ctx.theta

    # ------------------------------------------------------------ after the loops

    def apply_safety(self, ctx: Ctx, inputs: dict) -> str | None:
        """Zero velocity on stale inputs; zero linear speed when something is in the way.

        Turning in place stays allowed on the second: the body is a disc, a turn cannot hit.
        """
        reason = stale_reason(inputs, needed_inputs(self.base.state, ctx.seen), self.refused)
        self.stale = reason is not None
        if reason:
            ctx.v, ctx.w = 0.0, 0.0
            return reason
        reason = motion_stop_reason(ctx.v, ctx.ranges, self.p["stop_m"])
        map_reason = None if reason else self.map_stop(ctx, inputs.get("mapper/grid"))
        self.mem.map_stop_t = map_hold_start(self.mem.map_stop_t, map_reason, ctx.v, ctx.t)
        reason = reason or map_reason or self.echo_stop(ctx)
        self.mem.stop_t = map_hold_start(self.mem.stop_t, reason, ctx.v, ctx.t)
        self.mem.back_stop_t = held_since(self.mem.back_stop_t, bool(reason) and ctx.v < 0, ctx.t)
        if reason:
            ctx.v = 0.0
        return reason

    def map_stop(self, ctx: Ctx, grid: dict | None) -> str | None:
        """The body's disc swept by the command meets an occupied cell of the map."""
        pose = ctx.pose or (tuple(grid["robot"]) if grid is not None else None)
        p = self.p
        return footprint.map_stop_reason(
            grid, pose, ctx.v, ctx.w, p["map_radius_m"], p["map_horizon_s"], self.map_margin()
        )

    def echo_stop(self, ctx: Ctx) -> str | None:
        """The body's disc swept by the command over `map_horizon_s` comes within the map's
        margin (`echo_clear_m`, or `echo_clear_unseen_m` where the map has seen nothing) of a
        recent ring echo the map does not hold. The ring's stop
        reads the front cones only and the map leaves people out: following a plan, the
        body swung into a decoy that had slipped from the front cone into the gap beside it
        (choice room 9106-9). While the head holds her (seen or dead-reckoned), her own
        place is kept `her_clear_m` off too (her_stop)."""
        if ctx.pose is None or ctx.v <= 0.0:
            return None
        p = self.p
        points, margins = self.mem.echo_points()
        clear = 0.0 if self.base.state in RING_STEERED else margins
        if footprint.arc_meets_points(
            ctx.pose, ctx.v, ctx.w, p["map_radius_m"] + clear, p["map_horizon_s"], points
        ):
            return "echo stop: the sweep meets a ring echo off the map (a person)"
        return self.her_stop(ctx)

    def her_stop(self, ctx: Ctx) -> str | None:
        """The sweep comes within `her_clear_m` beyond the body of her place (seen this tick,
        or her last sighting while the head still holds her). No behaviour means to drive
        nearer her than the zone, but a plan's path led the body into her at 0.4 m, in the
        gap beside the front cone, and she is neither an echo the map leaves out nor one of
        the others kept (fresh room hidden-start-9125-30). None while the paper's maneuver
        steers by the ring, as for the echoes."""
        xy = self.mem.subject_xy
        if xy is None or self.head.state != "locked" or self.base.state in RING_STEERED:
            return None
        reach = self.p["map_radius_m"] + self.p["her_clear_m"]
        if footprint.arc_meets_points(
            ctx.pose, ctx.v, ctx.w, reach, self.p["map_horizon_s"], np.asarray([xy])
        ):
            return "echo stop: the sweep comes too near her"
        return None

    def map_margin(self) -> float:
        """The sweep's margin beyond the body: none while the paper's maneuver goes round.

        That maneuver keeps to the obstruction's wall by the ring (`stop_m` and the diagonal
        limits) at 0.07-0.2 m; a 4 cm margin held it at the wall it follows and 5 of the
        paper suite's 35 alternates timed out (5 trials each, all mains as before)."""
        return 0.0 if self.base.state in RING_STEERED else self.p["map_margin_m"]

    def remember(self, ctx: Ctx) -> None:
        m = self.mem
        m.last_w, m.head_target = ctx.w, ctx.head_target
        if encounter_on(self.base.state, m):
            m.round_t = ctx.t
        if ctx.pose is not None:
            m.last_pose = ctx.pose
        if ctx.seen and m.subject_xy is not None:
            m.search.sighted(m.subject_xy, ctx.t, self.p["velocity_gap_s"])
        m.chest_hidden_t = view.chest_hidden_since(m.chest_hidden_t, ctx)
        explore.remember_suspects(ctx)

    @staticmethod
    def record(loop: str, fired, ctx: Ctx) -> dict:
        reason = fired.reason + (f": {ctx.note}" if ctx.note else "")
        if ctx.range_m is not None and ctx.theta is not None:
            reason += f" (range {ctx.range_m:.2f} m, subject at {math.degrees(ctx.theta):.0f} deg)"
        return {"loop": loop, "from": fired.before, "to": fired.after, "reason": reason}

    # ------------------------------------------------------------ the last stage

    def limited_commands(self, ctx: Ctx, safety: str | None):
        """Drive and head commands through limits.py; a non-finite value stops (counted)."""
        p = self.p
        v, w, bad_drive = limits.drive_command(ctx.v, ctx.w, self.sent, ctx.t, self.stale, p)
        angle, rate, bad_head = limits.head_command(ctx.head_target, ctx.head_rate, ctx.head, p)
        bad = [f"cmd/drive.{n}" for n in bad_drive] + [f"cmd/turntable.{n}" for n in bad_head]
        if bad:
            safety = self.non_finite_stop(bad, ctx)
        self.sent = limits.Sent(v, w, ctx.t)
        return {"v": v, "w": w}, {"angle": angle, "rate": rate}, safety

    def non_finite_stop(self, fields: list[str], ctx: Ctx) -> str:
        self.counters["nonfinite_command"] += 1
        n = self.counters["nonfinite_command"]
        reason = f"non-finite {', '.join(fields)}: stop"
        if n == 1 or n % LOG_EVERY == 0:
            log.warning("statemachine: %s (base %s, %d so far)", reason, self.base.state, n)
        return reason

    def snapshot(self):
        """What a step may change, to put back when it raised (see ServiceShell)."""
        return copy.deepcopy((self.mem, self.head.state, self.base.state, self.sent))

    def restore(self, saved) -> None:
        self.mem, self.head.state, self.base.state, self.sent = saved

    def outputs(self, ctx: Ctx, transitions: list, safety: str | None) -> dict:
        drive, turntable, safety = self.limited_commands(ctx, safety)
        side = SIDE_NAME.get(self.mem.side) if self.mem.side is not None else None
        state = {
            "head": self.head.state,
            "base": self.base.state,
            "side": side,
            "transitions": transitions,
            "decision": ctx.decision,
            "safety": safety,
        }
        return {
            "statemachine/state": state,
            "cmd/drive": drive,
            "cmd/turntable": turntable,
        }
