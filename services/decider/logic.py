"""Path decider: depth, perimeter and target force arrays -> left or right (eq 18-22).

Cells: n across the depth camera's view, cell 0 at the left. Inputs are the repulsion
arrays D' (`kinect/depth_array`) and R' (`ultrasonic/ranges`) and the subject's target
cell p (`locker/subject`). A missing input (free-running mode, stale) counts as a zero
array; without a locked subject P' = 0 and the verdict is null (the arrays, T, L and R
are still published, as the paper's logs keep them).

Modes (per trial, `reset(overrides={"mode": ...})`): `paper` (eq 20-22), `always-left`,
`always-right` (the sums as in `paper`, the verdict forced), `target-only` (D' and R'
weighted 0: only P' decides), `map` (the side of the shorter plan on `mapper/grid`, round
the first obstruction on the line to her, services/decider/planner.py; the paper's verdict
breaks ties and stands in when there is no plan; docs/decider-map.md). Every verdict carries
`plan` (null unless `map`) and `path` (the chosen plan's waypoints, (0, 2) without one).

Recorded contradiction (docs/model.md, section 2): two of the paper's logs disagree with its own
eq 22 (non-uniform clear, L = -109.1 vs R = -109.4 reported as "right"; non-uniform right,
-155.8 vs -108.2 reported as "left"). Eq 22 is the rule here: those sums give "left" and
"right" (tests/test_model_decider.py::test_verdict_eq22_with_the_papers_logged_sums).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from services.common import plausible
from services.common.forces import ATTRACTIVE, inverse_square_force
from services.common.params import ParamLogic

from . import planner

MODES = ("paper", "always-left", "always-right", "target-only", "map")
NO_PATH = np.zeros((0, 2))
HIDDEN_NOTE = " (hidden: to her last place)"  # a plan's reason while she is not locked


def target_distance(cells: int, p: float) -> np.ndarray:
    """Eq 18: r_i = |i - p| + 1 (the +1 keeps the target cell off a division by zero).

    p is the target's continuous position in cells (cell i's centre at i), not rounded.
    """
    return np.abs(np.arange(cells) - p) + 1.0


def target_attraction(cells: int, p: float | None, c_p: float = 1.0) -> np.ndarray:
    """Eq 19: P'_i = c_P / r_i^2, so a cell at the target holds c_P; all 0 without a target."""
    if p is None:
        return np.zeros(cells)
    return inverse_square_force(target_distance(cells, p), c_p, ATTRACTIVE)


def force_sum(depth, perimeter, target, w_d: float, w_r: float, w_p: float, c_t: float):
    """Eq 20: T_i = c_T * (w_D * D'_i + w_R * R'_i + w_P * P'_i).

    This is eq 10's one-dimensional field, T_i = F_att,i + F_rep,i, with each force weighted.
    """
    return c_t * (w_d * np.asarray(depth) + w_r * np.asarray(perimeter) + w_p * np.asarray(target))


def half_split(cells: int) -> int:
    """First cell of the right half: cells i < n/2 are the left half."""
    return (cells + 1) // 2


def side_tendencies(total) -> tuple[float, float]:
    """Eq 21: L = sum(T_i, i < n/2), R = sum(T_i, i >= n/2)."""
    total = np.asarray(total, dtype=float)
    split = half_split(len(total))
    return float(total[:split].sum()), float(total[split:].sum())


def side_of_cell(p: float | None, cells: int) -> str | None:
    """The half holding position p (the halves meet at n/2 - 0.5); None without p or on
    that boundary."""
    boundary = half_split(cells) - 0.5
    if p is None or p == boundary:
        return None
    return "left" if p < boundary else "right"


def verdict(left: float, right: float, p: float | None, cells: int) -> str:
    """Eq 22: the more positive side; a tie goes to the side holding p, then left (choice)."""
    if left > right:
        return "left"
    if right > left:
        return "right"
    return side_of_cell(p, cells) or "left"


def force_array(body: dict | None, field: str, cells: int) -> np.ndarray:
    """Array `field` of an input body, zeros when the input is missing."""
    if body is None:
        return np.zeros(cells)
    array = np.asarray(body[field], dtype=float)
    if array.shape != (cells,):
        raise ValueError(f"decider: {field} has shape {array.shape}, expected ({cells},)")
    return array


def subject_cell(subject: dict | None, cells: int) -> float | None:
    """The locked subject's target position p, clipped to the array; None when not locked."""
    if subject is None or not subject.get("locked") or subject.get("cell") is None:
        return None
    return float(min(max(float(subject["cell"]), 0.0), cells - 1.0))


def her_position(subject: dict | None, turntable: dict | None, pose) -> tuple | None:
    """Her position in the odometry frame: the robot pose (x, y, yaw) turned by the head
    angle and her head-frame bearing, out to her range (as the state machine places her);
    None when any of them is missing or not finite."""
    if subject is None or not subject.get("locked") or pose is None or turntable is None:
        return None
    bearing, rng = subject.get("bearing"), subject.get("range_m")
    if bearing is None or rng is None:
        return None
    a = pose[2] + float(turntable["angle"]) + float(bearing)
    xy = (pose[0] + float(rng) * math.cos(a), pose[1] + float(rng) * math.sin(a))
    return xy if all(math.isfinite(v) for v in xy) else None


def robot_pose(odometry: dict | None, grid: dict | None) -> tuple | None:
    """(x, y, yaw) from the odometry, else the pose the grid was built at."""
    if odometry is not None:
        return float(odometry["x"]), float(odometry["y"]), float(odometry["yaw"])
    if grid is not None:
        return tuple(float(v) for v in grid["robot"])
    return None


def plan_record(left_m, right_m, chosen, reason: str, goal) -> dict:
    """The verdict's `plan` object (lengths rounded to the millimetre)."""
    return {
        "left_m": None if left_m is None else round(float(left_m), 3),
        "right_m": None if right_m is None else round(float(right_m), 3),
        "chosen": chosen,
        "reason": reason,
        "goal": None if goal is None else [float(goal[0]), float(goal[1])],
    }


def choose_side(
    left_m, right_m, paper_side: str, tie_m: float, forced: str | None, held: str | None = None
):
    """(side, reason) from the two plans' lengths (None: no path on that side). A tie goes
    to the side `held` (chosen on the ticks before, round the same obstruction), else to
    the paper's verdict: the side changes only when the other plan is shorter by more than
    `tie_m`."""
    if forced:
        return forced, "forced"
    if left_m is None and right_m is None:
        return paper_side, "no path: paper's verdict"
    if left_m is None:
        return "right", "no path on the left"
    if right_m is None:
        return "left", "no path on the right"
    if abs(left_m - right_m) <= tie_m:
        if held in ("left", "right"):
            return held, "tie: the side held"
        return paper_side, "tie: paper's verdict"
    return ("left" if left_m < right_m else "right"), "shorter"


HELD_BY = ("shorter", "tie", "no path on the", "forced")  # reasons whose side a plan chose


def held_after(held: str | None, plan: dict, hold: bool) -> str | None:
    """The side held after this tick: the side a plan chose (or the force), none once the
    line to her is clear or she is gone, else the side held before (a tick that could not
    plan keeps it). Without a hold, a tie went to the paper's verdict, which turned with
    each tick's sums: in fresh rooms table-9538-17 and -77 the verdict went left, right,
    left for 5-15 s beside a table top, the body turned in place all that while (the
    odometry's yaw drifted 0.43 rad in one), and the body arced into the top's corner."""
    reason = plan["reason"]
    if not hold or reason.startswith(("no obstruction", "no subject")):
        return None
    if reason.startswith(HELD_BY) and plan["chosen"] in ("left", "right"):
        return plan["chosen"]
    return held


@dataclass(frozen=True)
class Force:
    """The alternate run's side in map mode (`force_side`). The state machine forces only the
    trial's first decision (`force_first_verdict`); the plans must go round the same way
    for that decision's detour, and no longer: forcing every later plan too held the robot
    to the forced side of each obstruction it met afterwards, even one with no path there
    (nonuniform-scatter-left forced left: a timeout behind the scatter boxes). So
    the force is engaged by the first forced plan round an obstruction (`at`: where the
    line to her first met it, followed as it slides along that obstruction) and ends on the
    first tick after it whose line to her is clear, or is blocked by another obstruction
    (another lethal region): the obstruction that detour went round is passed. Before an
    obstruction is seen no detour has begun, so a clear line does not end the force."""

    side: str | None = None
    at: tuple[float, float] | None = None  # None: not engaged yet


def force_after(force: Force, plans: dict) -> Force:
    """The force for this tick, given its plans (planned with `track=force.at`): engaged by
    an obstruction, ended once engaged by a clear line or another obstruction; unchanged on
    a tick that could not plan (`reason` set)."""
    if force.side is None or plans["reason"]:
        return force
    if force.at is None:
        return Force(force.side, plans["blocked_at"]) if plans["obstructed"] else force
    if not plans["obstructed"] or plans["same"] is False:
        return Force()
    return Force(force.side, plans["blocked_at"])


@dataclass(frozen=True)
class Sighting:
    """Where she was when last locked (odometry frame), the side then chosen, and when."""

    xy: tuple[float, float]
    side: str
    t: float


def sighting_after(
    last: Sighting | None, her, side: str | None, t: float, hold_s: float
) -> Sighting | None:
    """The sighting kept after this tick: this tick's where she is placed and a side is
    chosen; else the last one while it is at most `hold_s` old (0: none kept)."""
    if her is not None and side in ("left", "right"):
        return Sighting((float(her[0]), float(her[1])), side, t)
    if last is None or t - last.t > hold_s:
        return None
    return last


def blocked_views_after(views: np.ndarray, pose, chest_state, t: float, p: dict) -> np.ndarray:
    """(k, 3) x, y, t: the standpoints (odometry frame) from which the camera reported her
    chest inferred within the last `blocked_view_s`. This tick's pose joins them when her
    chest is inferred, unless one lies within a third of `blocked_view_m` (that one's time
    is renewed instead): the plan's goal keeps `blocked_view_m` off them (planner.away_from).
    In the zone behind a child standing before her, the grid (which leaves people out) saw
    her from where the robot stood; the plan to there was done at once, and the robot turned
    to it and back to her for 200 s (fresh room hidden-start-9116-119)."""
    views = views[t - views[:, 2] <= p["blocked_view_s"]] if len(views) else views
    if pose is None or chest_state != "inferred" or p["blocked_view_m"] <= 0.0:
        return views
    d = np.hypot(views[:, 0] - pose[0], views[:, 1] - pose[1])
    near = d <= p["blocked_view_m"] / 3.0
    if near.any():
        views = views.copy()
        views[near, 2] = t
        return views
    return np.vstack([views, [[float(pose[0]), float(pose[1]), t]]])


def map_verdict(
    inputs: dict,
    paper_side: str | None,
    p: dict,
    force: Force = Force(),
    last: Sighting | None = None,
    blocked_views: np.ndarray | None = None,
    held: str | None = None,
) -> tuple[str | None, dict, np.ndarray, Force]:
    """(verdict, plan, path, force after this tick) of map mode for one tick. Without a
    lock, a recent `last` sighting stands in for her (the plan goes to the zone round her
    last place, on the side then chosen): the state machine goes on along the plan while
    she is hidden behind what it goes round. No goal lies near `blocked_views` (k, 2+). A
    tie goes to the side `held` (`choose_side`)."""
    hidden = paper_side is None and last is not None
    if paper_side is None and not hidden:
        return None, plan_record(None, None, None, "no subject", None), NO_PATH, force
    paper_side = last.side if hidden else paper_side
    grid = inputs.get("mapper/grid")
    side = force.side or paper_side
    if grid is None:
        plan = plan_record(None, None, side, "no grid: paper's verdict", None)
        return side, plan, NO_PATH, force
    pose = robot_pose(inputs.get("state/odometry"), grid)
    if hidden:
        her = last.xy
    else:
        her = her_position(inputs.get("locker/subject"), inputs.get("state/turntable"), pose)
    if her is None:
        why = "no head angle" if inputs.get("state/turntable") is None else "no range"
        plan = plan_record(None, None, side, f"{why}: paper's verdict", None)
        return side, plan, NO_PATH, force
    pp = planner.PlanParams.from_params(p)
    track = force.at if force.side else None
    spots = None if blocked_views is None else blocked_views[:, :2]
    plans = planner.plan_sides(grid, pose[:2], her, pp, track, spots)
    force = force_after(force, plans)
    forced = force.side
    if plans["reason"]:
        reason = f"{plans['reason']}: paper's verdict" if not forced else "forced"
        return side, plan_record(None, None, side, reason, None), NO_PATH, force
    left, right = plans["left"], plans["right"]
    left_m = left.length_m if left else None
    right_m = right.length_m if right else None
    side, reason = choose_side(left_m, right_m, paper_side, p["tie_m"], forced, held)
    if not plans["obstructed"] and not forced:
        reason = "no obstruction: paper's verdict"
    chosen = plans[side]
    path = planner.resample(chosen.path, p["path_spacing_m"]) if chosen else NO_PATH
    goal = chosen.goal if chosen else None
    reason += HIDDEN_NOTE if hidden else ""
    return side, plan_record(left_m, right_m, side, reason, goal), path, force


class Logic(ParamLogic):
    """`kinect/depth_array` + `ultrasonic/ranges` + `locker/subject` -> `decider/verdict`."""

    name = "decider"

    def __init__(self, params: dict | None = None):
        # the service's life, not one trial's: map-mode inputs refused (nothing of them used)
        self.counters = {"refused_input": 0}
        super().__init__(params)

    def reset(self, seed: int = 0, overrides: dict | None = None) -> None:
        self.trial_params(overrides)
        if self.p["mode"] not in MODES:
            raise ValueError(f"decider: mode must be one of {MODES}, not {self.p['mode']!r}")
        if self.p["force_side"] not in ("", "left", "right"):
            raise ValueError(
                f"decider: force_side must be left, right or empty, not {self.p['force_side']!r}"
            )
        self.force = Force(self.p["force_side"] or None)
        self.last: Sighting | None = None  # her last place while locked (map mode)
        self.blocked_views = np.zeros((0, 3))  # where her chest was hidden from (map mode)
        self.held: str | None = None  # the side the plans chose lately (map mode)

    def weights(self) -> tuple[float, float, float, float]:
        """(w_D, w_R, w_P, c_T) for the current mode."""
        p = self.p
        if p["mode"] == "target-only":
            return 0.0, 0.0, p["w_p"], p["c_t"]
        return p["w_d"], p["w_r"], p["w_p"], p["c_t"]

    def decide(self, depth, perimeter, p_cell: float | None) -> dict:
        cells, mode = self.p["cells"], self.p["mode"]
        target = target_attraction(cells, p_cell, self.p["c_p"])
        total = force_sum(depth, perimeter, target, *self.weights())
        left, right = side_tendencies(total)
        chosen = None
        if p_cell is not None:
            forced = {"always-left": "left", "always-right": "right"}
            chosen = forced.get(mode) or verdict(left, right, p_cell, cells)
        return {
            "depth": np.asarray(depth, dtype=float),
            "perimeter": np.asarray(perimeter, dtype=float),
            "target": target,
            "total": total,
            "left": left,
            "right": right,
            "verdict": chosen,
            "target_cell": p_cell,
            "mode": mode,
            "plan": None,
            "path": NO_PATH,
        }

    def step(self, inputs: dict, t: float) -> dict:
        cells = self.p["cells"]
        depth = force_array(inputs.get("kinect/depth_array"), "repulsion", cells)
        perimeter = force_array(inputs.get("ultrasonic/ranges"), "repulsion", cells)
        p_cell = subject_cell(inputs.get("locker/subject"), cells)
        out = self.decide(depth, perimeter, p_cell)
        if self.p["mode"] == "map":
            paper_side = self.paper_side(out, inputs.get("locker/subject"), cells)
            inputs = self.plausible_inputs(inputs)
            self.last = sighting_after(self.last, None, None, t, self.p["hidden_plan_s"])
            self.blocked_views = self.views_after(inputs, t)
            side, plan, path, self.force = map_verdict(
                inputs, paper_side, self.p, self.force, self.last, self.blocked_views, self.held
            )
            self.held = held_after(self.held, plan, self.p["side_hold"])
            self.last = self.sighting(inputs, side if paper_side else None, t)
            out["verdict"], out["plan"], out["path"] = side, plan, path
        return {"decider/verdict": out}

    def sighting(self, inputs: dict, side: str | None, t: float) -> Sighting | None:
        """The sighting to plan by while she is hidden (`hidden_plan_s`; kept only while
        she is locked and placed, so a plan while hidden never renews it)."""
        grid = inputs.get("mapper/grid")
        pose = robot_pose(inputs.get("state/odometry"), grid) if side else None
        her = her_position(inputs.get("locker/subject"), inputs.get("state/turntable"), pose)
        return sighting_after(self.last, her, side, t, self.p["hidden_plan_s"])

    def views_after(self, inputs: dict, t: float) -> np.ndarray:
        """The blocked views kept after this tick (`blocked_views_after`), while she is locked."""
        subject = inputs.get("locker/subject") or {}
        grid = inputs.get("mapper/grid")
        pose = robot_pose(inputs.get("state/odometry"), grid) if subject.get("locked") else None
        chest = subject.get("chest_state")
        return blocked_views_after(self.blocked_views, pose, chest, t, self.p)

    def plausible_inputs(self, inputs: dict) -> dict:
        """The inputs with each message no sensor can have measured replaced by None (the
        plan then says what is missing and takes the paper's verdict), counted."""
        inputs, refused = plausible.refuse_implausible(inputs, self.p)
        self.counters["refused_input"] += len(refused)
        return inputs

    @staticmethod
    def paper_side(out: dict, subject: dict | None, cells: int) -> str | None:
        """The paper's verdict on this tick's sums; with a locked subject that has no cell
        (she is off the depth view) eq 22 on the sums alone; None without a lock."""
        if out["verdict"] is not None:
            return out["verdict"]
        if subject is not None and subject.get("locked"):
            return verdict(out["left"], out["right"], None, cells)
        return None
