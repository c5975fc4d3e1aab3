"""Every row of both loops' tables, the 120 deg reset, the safety stops, the forced verdict.

Each case primes the machine in a state, feeds one tick of hand-made inputs and checks
the row that fired (by its guard and target) and the commands it gave.
"""

import dataclasses
import math

import numpy as np
import pytest

from services.statemachine import context, loops
from services.statemachine.behaviours import approach, peek, retreat
from services.statemachine.context import LEFT, RIGHT
from services.statemachine.logic import (
    Logic,
    map_hold_start,
    motion_stop_reason,
    needed_inputs,
)
from services.statemachine.loops import BASE_TABLE, HEAD_TABLE
from services.statemachine.tables import InvalidEvent
from tests.grids import FREE, UNKNOWN, uniform_grid

NAN = math.nan
CLEAR = [NAN] * 8  # no echo anywhere
T = 10.0  # s, the tick time of every case
# The cases check the loops' own commands in one tick; the acceleration stage after them
# (limits.py, tested in test_statemachine_limits.py) would ramp each from rest.
UNRAMPED = {"limit_accel_mps2": 1e6, "limit_turn_accel_radps2": 1e6}
# the map knows nothing in the way: 10 x 10 m of free cells round the start
FREE_GRID = uniform_grid(FREE)  # nothing mapped in the way, 10 x 10 m round the start
NO_FAN = {"path_fan": 0}  # no arc of the fan steers past what a stop holds the drive for


def inputs(
    bearing=0.0,
    range_m=5.0,
    ranges=CLEAR,
    head=0.0,
    pose=(0.0, 0.0, 0.0),
    locked=True,
    verdict="left",
    marker=False,
    mode="paper",
    path=None,
    chest="tracked",
    reason=None,
):
    return {
        "locker/subject": {
            "locked": locked,
            "marker_visible": marker or locked,
            "bearing": bearing if locked else None,
            "range_m": range_m if locked else None,
            "chest_state": chest if locked else None,
        },
        "decider/verdict": {
            "left": -100.0,
            "right": -120.0,
            "verdict": verdict,
            "mode": mode,
            "path": np.zeros((0, 2)) if path is None else np.asarray(path, dtype=float),
            "plan": None
            if mode != "map"
            else {"chosen": verdict, "left_m": 3.1, "right_m": None, "reason": reason},
        },
        "ultrasonic/ranges": {
            "ranges_m": np.array(ranges, dtype=float),
            "bearings": np.arange(8) * (np.pi / 4),
        },
        "state/turntable": {"angle": head, "rate": 0.0},
        "state/odometry": {"x": pose[0], "y": pose[1], "yaw": pose[2], "v": 0.0, "w": 0.0},
        "mapper/grid": FREE_GRID,
    }


def prime(base="halted", head="locked", params=None, **memory):
    """A machine in (head, base) with memory set: a shared field by its name, a behaviour's
    own fields by a dict under the behaviour's name (search={"count": 2}); `params` over
    UNRAMPED."""
    logic = Logic({**UNRAMPED, **(params or {})})
    logic.head.state, logic.base.state = head, base
    logic.mem.last_seen_t = T - 0.1
    logic.mem.last_pose = (0.0, 0.0, 0.0)
    logic.mem.echo_clock = logic.mem.echo_t = T  # the motion clock reads T, as the wall clock
    for key, value in memory.items():
        owner = getattr(logic.mem, key)
        if dataclasses.is_dataclass(owner):
            for field, v in value.items():
                assert hasattr(owner, field), (key, field)  # a typo must not pass silently
                setattr(owner, field, v)
        else:
            setattr(logic.mem, key, value)
    return logic


def echo_entry(t, points, margins, by_motion=False):
    """A memory echo entry seen at t (and at the motion clock's t), aged by the clock."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    return (t, t, pts, np.asarray(margins, dtype=float), np.full(len(pts), by_motion))


def front(r):
    ranges = list(CLEAR)
    ranges[0] = r
    return ranges


# a plan round to the left toward her 5 m ahead, from the robot at the origin facing +x
PLAN = [[0.0, 0.0], [0.5, 0.3], [1.0, 0.6], [1.5, 0.6], [2.0, 0.3]]
MAP = {"mode": "map", "path": PLAN}


def following(age=0.1):
    """Memory of a path following begun 1 s ago, its newest path `age` s old."""
    path = {"path": np.array(PLAN), "t": T - age, "t0": T - 1.0, "moving_t": T - 0.1}
    path["moved_t"] = T - 0.1
    return {"side": 1, "follow_path": path}


FOLLOWING = following()
HIDDEN_CHEST = {**MAP, "range_m": 2.5, "chest": "inferred"}

# (case id, primed base state, memory, input overrides, expected guard name, expected next)
BASE_CASES = [
    ("halted-in-zone", "halted", {}, {"range_m": 2.5}, "in_zone", "idle"),
    ("halted-far", "halted", {}, {}, "", "approach"),
    ("idle-too-far", "idle", {}, {"range_m": 3.3}, "out_of_zone", "approach"),
    # on the zone's near edge (within zone_edge_tol_m 0.01): a range read 2 mm long is out
    ("idle-on-the-edge", "idle", {}, {"range_m": 2.005}, "out_of_zone", "approach"),
    ("idle-just-inside", "idle", {}, {"range_m": 2.02}, "", "idle"),
    ("idle-on-the-far-edge", "idle", {}, {"range_m": 2.995}, "out_of_zone", "approach"),
    ("idle-stays", "idle", {}, {"range_m": 2.9}, "", "idle"),
    ("approach-120", "approach", {}, {"head": math.radians(125)}, "diverged", "reset"),
    ("approach-arrives", "approach", {}, {"range_m": 2.7}, "in_zone", "idle"),
    ("approach-blocked", "approach", {}, {"ranges": front(0.5)}, "blocked_ahead", "pathfinding"),
    ("approach-drives", "approach", {}, {"ranges": front(0.7)}, "", "approach"),
    # the map's stop has held the forward command 1 s (map_blocked_s): go round; 0.5 s: not yet
    ("approach-map-held", "approach", {"map_stop_t": T - 1.0}, {}, "blocked_ahead", "pathfinding"),
    ("approach-map-held-briefly", "approach", {"map_stop_t": T - 0.5}, {}, "", "approach"),
    (
        "approach-too-near-wall-behind",
        "approach",
        {},
        {"range_m": 1.7, "ranges": [NAN, NAN, NAN, NAN, 0.25, NAN, NAN, NAN]},
        "retreat_due",
        "approach",
    ),
    ("approach-too-near-backs-off", "approach", {}, {"range_m": 1.7}, "", "approach"),
    # too near, backing off and the retreat held (the body still 2 s): map mode's plan out
    (
        "approach-crowded-takes-the-plan",
        "approach",
        {"still_t": T - 2.0},
        {**MAP, "range_m": 1.9, "ranges": [NAN, NAN, NAN, NAN, 0.25, NAN, NAN, NAN]},
        "crowded",
        "pathfinding",
    ),
    (
        "approach-crowded-briefly-retreats",  # still 1 s only: the retreat goes on
        "approach",
        {"still_t": T - 1.0},
        {**MAP, "range_m": 1.9, "ranges": [NAN, NAN, NAN, NAN, 0.25, NAN, NAN, NAN]}
        | {"reason": "no obstruction: paper's verdict"},
        "retreat_due",
        "approach",
    ),
    # too near, and map mode's plan goes round something on the line to her: take it at
    # once (backing off hid her behind the block's edge, fresh room hidden-start-9116-14)
    (
        "approach-too-near-plan-round",
        "approach",
        {},
        {**MAP, "range_m": 1.5},
        "near_round",
        "pathfinding",
    ),  # fmt: skip
    (
        "approach-too-near-plan-done-backs-off",  # the plan ends where the robot stands
        "approach",
        {},
        {**MAP, "range_m": 1.5, "path": [[0.0, 0.0], [0.1, 0.0]]},
        "",
        "approach",
    ),
    (
        "approach-too-near-plan-behind-backs-off",  # its goal lies on the way back from her
        "approach",
        {},
        {**MAP, "range_m": 1.5, "path": [[0.0, 0.0], [-0.5, 0.0], [-1.0, 0.3]]},
        "",
        "approach",
    ),
    (
        "approach-too-near-plan-clear-backs-off",
        "approach",
        {},
        {**MAP, "range_m": 1.5, "reason": "no obstruction: paper's verdict"},
        "",
        "approach",
    ),
    # a peek's sidestep turned the body 127 deg off her dead-reckoned place: no realign
    (
        "approach-peek-is-not-diverged",
        "approach",
        {"subject_xy": (-1.2, 1.6), "peek": {"active": True, "points": [(0.0, 1.0)]}},
        {"locked": False},
        "peek_due",
        "approach",
    ),
    (
        "approach-hidden-diverged",
        "approach",
        {"subject_xy": (-1.2, 1.6)},
        {"locked": False},
        "diverged",
        "reset",
    ),
    (
        "approach-crowded-without-a-plan-retreats",  # the paper's robot has no plan
        "approach",
        {"still_t": T - 2.0},
        {"range_m": 1.9, "ranges": [NAN, NAN, NAN, NAN, 0.25, NAN, NAN, NAN]},
        "retreat_due",
        "approach",
    ),
    # 3.1 m away, the echo 0.5 m ahead: creeping to 0.3 m short of it gains 0.2 m -> 2.9 m
    (
        "approach-creeps-not-round",
        "approach",
        {},
        {"range_m": 3.1, "ranges": front(0.5)},
        "",
        "approach",
    ),
    (
        "approach-creep-too-short",
        "approach",
        {},
        {"range_m": 3.2, "ranges": front(0.5)},
        "blocked_ahead",
        "pathfinding",
    ),
    (
        "approach-settles-backed-against-a-jamb",  # 2.01 m: the zone, not its inner part;
        "approach",  # a stop has held the drive back for 1 s
        {"back_stop_t": T - 1.0},
        {"range_m": 2.01, "ranges": [NAN, NAN, NAN, NAN, 0.1, NAN, NAN, NAN]},
        "in_zone_held",
        "idle",
    ),
    (
        "approach-backs-off-while-the-stop-is-new",  # held 0.5 s only: it backs off again
        "approach",
        {"back_stop_t": T - 0.5},
        {"range_m": 2.01},
        "",
        "approach",
    ),
    (
        "approach-stops-short-in-zone",
        "approach",
        {},
        {"range_m": 2.9, "ranges": front(0.4)},
        "in_zone_blocked",
        "idle",
    ),
    (
        "approach-peeks-past-someone-between",  # hidden 2 s, dead reckoning: 2.5 m ahead
        "approach",
        {"last_seen_t": T - 2.0, "subject_xy": (2.5, 0.0)},
        {"locked": False},
        "peek_due",
        "approach",
    ),
    ("pathfinding-go", "pathfinding", {"side": 1}, {}, "side_chosen", "maneuver"),
    ("pathfinding-wait", "pathfinding", {}, {"verdict": None}, "", "pathfinding"),
    ("pathfinding-plan", "pathfinding", {"side": 1}, MAP, "path_ready", "follow_path"),
    # map mode without a plan (the paper's verdict): the paper's maneuver
    ("pathfinding-no-plan", "pathfinding", {"side": 1}, {"mode": "map"}, "side_chosen", "maneuver"),
    # a path outside map mode is not followed
    ("pathfinding-paper", "pathfinding", {"side": 1}, {"path": PLAN}, "side_chosen", "maneuver"),
    (
        "maneuver-plan-again",
        "maneuver",
        {"side": 1, "maneuver": {"phase": "evaluate", "t0": T}},
        MAP,
        "plan_at_standpoint",
        "follow_path",
    ),
    ("follow-arrives", "follow_path", FOLLOWING, {**MAP, "range_m": 2.5}, "in_zone", "idle"),
    (
        "follow-plan-gone",  # no path for 1.5 s > path_hold_s: the paper's maneuver
        "follow_path",
        following(1.5),
        {"mode": "map"},
        "path_gone",
        "maneuver",
    ),
    (
        "follow-plan-held",  # no path for 0.5 s: the last one is followed on
        "follow_path",
        following(0.5),
        {"mode": "map"},
        "",
        "follow_path",
    ),
    (
        "follow-path-end",  # the newest path ends 0.15 m ahead
        "follow_path",
        FOLLOWING,
        {"mode": "map", "path": [[0.0, 0.0], [0.15, 0.0]]},
        "path_done",
        "approach",
    ),
    ("follow-drives", "follow_path", FOLLOWING, MAP, "", "follow_path"),
    # her chest reported inferred (a sofa hides it), map mode plans round: on along the plan
    ("follow-chest-hidden-goes-on", "follow_path", FOLLOWING, HIDDEN_CHEST, "", "follow_path"),
    (
        "idle-chest-hidden",
        "idle",
        {"chest_hidden_t": T - 1.0},
        HIDDEN_CHEST,
        "view_blocked",
        "pathfinding",
    ),  # fmt: skip
    ("idle-chest-hidden-briefly", "idle", {"chest_hidden_t": T - 0.5}, HIDDEN_CHEST, "", "idle"),
    (
        "approach-chest-hidden",
        "approach",
        {"chest_hidden_t": T - 1.0},
        HIDDEN_CHEST,
        "view_blocked",
        "pathfinding",
    ),  # fmt: skip
    # the paper's mode has no plan: it arrives as before
    (
        "approach-chest-hidden-paper",
        "approach",
        {"chest_hidden_t": T - 1.0},
        {"range_m": 2.5, "chest": "inferred"},
        "in_zone",
        "idle",
    ),  # fmt: skip
    (
        "follow-stuck",  # neither moved nor turned for 3.5 s > path_stuck_s
        "follow_path",
        {"side": 1, "follow_path": {**following()["follow_path"], "moving_t": T - 3.5}},
        MAP,
        "path_stuck",
        "maneuver",
    ),
    (
        "follow-only-turning",  # turned, never moved, for 10.5 s > path_turning_s
        "follow_path",
        {"side": 1, "follow_path": {**following()["follow_path"], "moved_t": T - 10.5}},
        MAP,
        "path_stuck",
        "maneuver",
    ),
    (
        "follow-turning-a-while",  # turned, never moved, for 9 s: a long turn goes on
        "follow_path",
        {"side": 1, "follow_path": {**following()["follow_path"], "moved_t": T - 9.0}},
        MAP,
        "",
        "follow_path",
    ),
    (
        "maneuver-mid-step-keeps-on",  # a plan, but not at a standpoint: the step goes on
        "maneuver",
        {"side": 1, "maneuver": {"phase": "step", "t0": T, "step_start": (0.0, 0.0)}},
        MAP,
        "",
        "maneuver",
    ),
    (
        "follow-hidden-holds",  # she is hidden (no plan without her) 5 s: the last path on
        "follow_path",
        following(5.0),
        {"mode": "map", "locked": False},
        "",
        "follow_path",
    ),
    (
        "follow-hidden-too-long",  # ... 11 s > path_hidden_hold_s
        "follow_path",
        following(11.0),
        {"mode": "map", "locked": False},
        "path_gone",
        "maneuver",
    ),
    (
        "follow-no-reset-at-150-deg",  # she is 150 deg off the body: no reset on a path
        "follow_path",
        FOLLOWING,
        {**MAP, "head": math.radians(150)},
        "",
        "follow_path",
    ),
    (
        "maneuver-second-abort",
        "maneuver",
        {"side": 1, "maneuver": {"phase": "step", "t0": T}, "escape": {"waypoint": (1.0, 0.0)}},
        {"head": math.radians(-130)},
        "escape_due",
        "reset",
    ),
    (
        "maneuver-first-abort",
        "maneuver",
        {
            "side": 1,
            "maneuver": {"phase": "step", "t0": T},
            "pathfinding": {"start_xy": (-1.0, 0.5)},
        },
        {"head": math.radians(-130)},
        "abort_needed",
        "reset",
    ),
    (
        "maneuver-budget",
        "maneuver",
        {"side": 1, "maneuver": {"phase": "step", "t0": T - 61.0}},
        {},
        "abort_needed",
        "reset",
    ),
    (
        "maneuver-extended-spent",
        "maneuver",
        {"side": 1, "maneuver": {"phase": "wall", "t0": T - 181.0, "extended": True}},
        {"head": math.radians(-130)},
        "extended_spent",
        "reset",
    ),
    (
        "maneuver-wall-gone",
        "maneuver",
        {
            "side": 1,
            "maneuver": {"phase": "wall", "t0": T, "extended": True, "wall_lost_turn": 6.3},
        },
        {"head": math.radians(-130)},
        "wall_gone",
        "reset",
    ),
    (
        "maneuver-wall-stalled",
        "maneuver",
        {
            "side": 1,
            "maneuver": {
                "phase": "wall",
                "t0": T - 20.0,
                "extended": True,
                "travel": 0.65,
                "stall_t": T - 10.5,
                "stall_travel": 0.6,
            },
        },
        {"head": math.radians(-130)},
        "wall_stalled",
        "reset",
    ),
    (
        "maneuver-clear",
        "maneuver",
        {"side": 1, "maneuver": {"phase": "evaluate", "t0": T}},
        {"head": math.radians(-40)},
        "way_clear",
        "approach",
    ),
    (
        "maneuver-goes-on",
        "maneuver",
        {"side": 1, "maneuver": {"phase": "evaluate", "t0": T}},
        {"head": math.radians(-40), "ranges": [NAN, NAN, NAN, NAN, NAN, NAN, NAN, 0.8]},
        "",
        "maneuver",
    ),
    (
        "maneuver-corner-beside",  # the window toward her (-54 deg) reads clear, but the
        # block's side 0.24 m off the right sensor lies 0.29 m beside the line to her
        "maneuver",
        {"side": 1, "maneuver": {"phase": "evaluate", "t0": T}},
        {"head": math.radians(-54), "ranges": [NAN, NAN, NAN, NAN, NAN, NAN, 0.24, NAN]},
        "",
        "maneuver",
    ),
    (
        "maneuver-clear-from-the-zone",  # the same echo, but she is in the zone: the
        # approach only turns toward her, so nothing beside the line is in its way
        "maneuver",
        {"side": 1, "maneuver": {"phase": "evaluate", "t0": T}},
        {
            "head": math.radians(-54),
            "range_m": 2.6,
            "ranges": [NAN, NAN, NAN, NAN, NAN, NAN, 0.24, NAN],
        },
        "way_clear",
        "approach",
    ),
    (
        "reset-at-waypoint",
        "reset",
        {
            "escape": {
                "returning": True,
                "return_t0": T,
                "waypoint": (0.1, 0.1),
                "last_aborted_side": 1,
            }
        },
        {},
        "back_at_waypoint",
        "pathfinding",
    ),
    (
        "reset-returning",
        "reset",
        {"escape": {"returning": True, "return_t0": T, "waypoint": (2.0, 0.0)}},
        {},
        "returning",
        "reset",
    ),
    (
        "reset-return-shut-ahead",
        "reset",
        {
            "escape": {
                "returning": True,
                "return_t0": T,
                "waypoint": (2.0, 0.0),
                "last_aborted_side": 1,
            }
        },
        {"ranges": [0.2, NAN, NAN, NAN, NAN, NAN, NAN, NAN]},
        "back_at_waypoint",
        "pathfinding",
    ),
    (
        "reset-return-shut-diagonal",
        "reset",
        {
            "escape": {
                "returning": True,
                "return_t0": T,
                "waypoint": (2.0, 0.0),
                "last_aborted_side": 1,
            }
        },
        {"ranges": [NAN, NAN, NAN, NAN, NAN, NAN, NAN, 0.12]},
        "back_at_waypoint",
        "pathfinding",
    ),
    (
        "reset-return-turning-from-an-echo",
        "reset",
        {"escape": {"returning": True, "return_t0": T, "waypoint": (-2.0, 0.0)}},
        {"ranges": [0.2, NAN, NAN, NAN, NAN, NAN, NAN, NAN]},
        "returning",
        "reset",
    ),
    ("reset-aligned", "reset", {}, {"head": math.radians(5)}, "aligned", "approach"),
    ("reset-turning", "reset", {}, {"head": math.radians(60)}, "", "reset"),
]


@pytest.mark.parametrize(
    "base,memory,overrides,guard,expected",
    [c[1:] for c in BASE_CASES],
    ids=[c[0] for c in BASE_CASES],
)
def test_base_row(base, memory, overrides, guard, expected):
    logic = prime(base, **memory)
    out = logic.step(inputs(**overrides), T)
    fired = logic.fired[1]
    assert (fired.row.guard_name, fired.after) == (guard, expected)
    assert out["statemachine/state"]["base"] == expected


@pytest.mark.parametrize("base", loops.BASE_STATES)
def test_every_base_state_halts_when_the_head_scans(base):
    logic = prime(base, head="scan")
    out = logic.step(inputs(locked=False), T)
    assert out["statemachine/state"]["base"] == "halted"
    assert out["cmd/drive"]["v"] == 0.0


def test_off_the_way_back_is_the_goals_angle_off_backing_straight_from_her():
    from services.statemachine.behaviours.retreat import off_the_way_back

    her = (1.0, 0.0)  # ahead of the robot at the origin: backing off goes to -x
    assert off_the_way_back((0.0, 0.0), her, (-1.0, 0.0)) == pytest.approx(0.0)
    assert off_the_way_back((0.0, 0.0), her, (-1.0, 1.0)) == pytest.approx(math.pi / 4)
    assert off_the_way_back((0.0, 0.0), her, (0.0, -2.0)) == pytest.approx(math.pi / 2)
    assert off_the_way_back((0.0, 0.0), her, (2.0, 0.5)) == pytest.approx(
        math.pi - math.atan2(0.5, 2.0)
    )


def test_every_row_has_a_case():
    covered = {(c[1], c[4] or None, c[5]) for c in BASE_CASES}
    for row in BASE_TABLE:
        if row.event == "lost":
            continue  # test_every_base_state_halts_when_the_head_scans
        assert (row.state, row.guard_name or None, row.next) in covered, row


HEAD_CASES = [
    ("scan-finds", "scan", {}, {}, "locked"),
    ("scan-sweeps", "scan", {}, {"locked": False}, "scan"),
    ("locked-tracks", "locked", {}, {"bearing": 0.2}, "locked"),
    ("locked-lost", "locked", {"last_seen_t": T - 6.5}, {"locked": False}, "scan"),
    ("locked-holds", "locked", {"last_seen_t": T - 5.5}, {"locked": False}, "locked"),
    ("scan-glimpses", "scan", {}, {"locked": False, "marker": True}, "scan"),
    (
        "scan-searches-her-last-place",  # a 12 s scan found no one; she was last held at 4 m
        "scan",
        {"search": {"last_place": (4.0, 0.0), "scan_t0": T - 12.0}},
        {"locked": False},
        "locked",
    ),
    (
        "scan-searched-enough-explores",  # both searches spent, 12 s more of scanning
        "scan",
        {"search": {"last_place": (4.0, 0.0), "scan_t0": T - 12.0, "count": 2}},
        {"locked": False},
        "explore",
    ),
    (
        "scan-searched-enough-scans-on",  # both searches spent, 11 s of scanning
        "scan",
        {"search": {"last_place": (4.0, 0.0), "scan_t0": T - 11.0, "count": 2}},
        {"locked": False},
        "scan",
    ),
    (
        "scan-never-seen-explores",  # unseen 0.5 s since the trial began
        "scan",
        {"last_seen_t": None, "explore": {"first_t": T - 0.5}},
        {"locked": False},
        "explore",
    ),
    (
        "scan-never-seen-sweeps-first",
        "scan",
        {"last_seen_t": None, "explore": {"first_t": T - 0.3}},
        {"locked": False},
        "scan",
    ),
    ("explore-finds", "explore", {"explore": {"phase": "look"}}, {}, "locked"),
    (
        "explore-glimpses-drives-to-the-marker",  # no longer back to the scan's creep
        "explore",
        {"explore": {"phase": "look"}},
        {"locked": False, "marker": True},
        "explore",
    ),
    ("explore-goes-on", "explore", {"explore": {"phase": "look"}}, {"locked": False}, "explore"),
    ("glimpse-lost", "locked", {"last_seen_t": T - 6.5}, {"locked": False, "marker": True}, "scan"),
    (
        "glimpse-holds",
        "locked",
        {"last_seen_t": T - 5.5},
        {"locked": False, "marker": True},
        "locked",
    ),
]


@pytest.mark.parametrize(
    "head,memory,overrides,expected", [c[1:] for c in HEAD_CASES], ids=[c[0] for c in HEAD_CASES]
)
def test_head_row(head, memory, overrides, expected):
    logic = prime("halted", head=head, **memory)
    out = logic.step(inputs(**overrides), T)
    assert out["statemachine/state"]["head"] == expected
    assert len({(r.state, r.event, r.next) for r in HEAD_TABLE}) == len(HEAD_TABLE)


def test_every_head_row_has_a_case():
    covered = {(c[1], c[4]) for c in HEAD_CASES}
    for row in HEAD_TABLE:
        assert (row.state, row.next) in covered, row


@pytest.mark.parametrize(
    "base,side,expected",
    [("approach", None, "scan"), ("maneuver", 1, "locked"), ("approach", 1, "locked")],
)
def test_going_round_an_obstruction_waits_longer_for_her(base, side, expected):
    # unseen 30 s: beyond lost_s (6 s), within occluded_lost_s (40 s); a committed side
    # means the encounter is not over even in approach
    turning = {"phase": "turn", "t0": T}
    logic = prime(base, last_seen_t=T - 30.0, side=side, maneuver=turning)
    out = logic.step(inputs(locked=False), T)
    assert out["statemachine/state"]["head"] == expected


@pytest.mark.parametrize("points,expected", [([(0.0, 1.0)], "locked"), ([], "scan")])
def test_a_peek_waits_longer_for_her_only_while_it_sidesteps(points, expected):
    # unseen 30 s in approach, no side committed: a peek with a sidestep left holds her
    # estimate (occluded_lost_s 40 s); one whose sidesteps are all made does not (lost_s 6 s)
    logic = prime(
        "approach", last_seen_t=T - 30.0, subject_xy=(2.5, 0.0),
        peek={"active": True, "points": points},
    )  # fmt: skip
    out = logic.step(inputs(locked=False), T)
    assert out["statemachine/state"]["head"] == expected


def test_head_tracks_proportionally_with_the_rate_limit():
    logic = prime("idle")
    # bearing 0.2 rad left: target = head + bearing; rate = 4 /s * 0.2 rad = 0.8 rad/s
    out = logic.step(inputs(bearing=0.2, head=0.5, range_m=2.5), T)
    assert out["cmd/turntable"]["angle"] == pytest.approx(0.7)
    assert out["cmd/turntable"]["rate"] == pytest.approx(0.8)
    # a 1 rad error asks 4 rad/s: clipped to 120 deg/s
    out = logic.step(inputs(bearing=1.0, head=0.0, range_m=2.5), T + 0.1)
    assert out["cmd/turntable"]["rate"] == pytest.approx(math.radians(120), abs=1e-6)
    # the head limit is 170 deg whatever the subject's bearing
    out = logic.step(inputs(bearing=0.5, head=2.8, range_m=2.5), T + 0.2)
    assert out["cmd/turntable"]["angle"] == pytest.approx(math.radians(170), abs=1e-4)


def test_glimpsed_marker_creeps_ahead_with_the_view_held():
    # marker seen, no body: the body turns toward the head (0.2 rad -> 1.5 * 0.2 = 0.3 rad/s),
    # the head comes back at that same rate; creep 0.15 m/s * cos(0.2)
    logic = Logic(UNRAMPED)
    out = logic.step(inputs(locked=False, marker=True, head=0.2), 0.0)
    assert out["cmd/drive"]["w"] == pytest.approx(0.3)
    assert out["cmd/drive"]["v"] == pytest.approx(0.15 * math.cos(0.2))
    assert out["cmd/turntable"] == {"angle": 0.0, "rate": pytest.approx(0.3)}
    assert out["statemachine/state"]["base"] == "halted"
    # an obstruction ahead: no creep, the sweep goes on
    out = logic.step(inputs(locked=False, marker=True, head=0.2, ranges=front(0.5)), 0.1)
    assert out["cmd/drive"]["v"] == 0.0
    assert out["cmd/turntable"]["angle"] == pytest.approx(math.radians(170), abs=1e-6)


def test_scan_sweeps_the_head_then_turns_the_body_at_the_limit():
    logic = Logic(UNRAMPED)
    out = logic.step(inputs(locked=False, head=0.0), 0.0)
    assert out["cmd/turntable"]["angle"] == pytest.approx(math.radians(170), abs=1e-4)
    assert out["cmd/drive"] == {"v": 0.0, "w": 0.0}
    out = logic.step(inputs(locked=False, head=math.radians(169)), 0.1)
    assert out["cmd/drive"] == {"v": 0.0, "w": 0.5}


def test_reset_beyond_120_degrees_realigns_then_approaches():
    logic = prime("approach")
    out = logic.step(inputs(head=math.radians(121)), T)
    assert out["statemachine/state"]["base"] == "reset"
    assert out["cmd/drive"]["v"] == 0.0 and out["cmd/drive"]["w"] == pytest.approx(0.8)
    # 119 deg is not beyond: approach turns in place (subject wider than 30 deg), no reset
    logic = prime("approach")
    out = logic.step(inputs(head=math.radians(119)), T)
    assert out["statemachine/state"]["base"] == "approach" and out["cmd/drive"]["v"] == 0.0


def test_pathfinding_records_the_decision_and_commits():
    logic = prime("approach")
    out = logic.step(inputs(ranges=front(0.5), verdict="right"), T)
    state = out["statemachine/state"]
    assert state["decision"] == {
        "left": -100.0,
        "right": -120.0,
        "verdict": "right",
        "decider": "right",
        "why": "decider",
    }
    assert state["side"] == "right" and out["cmd/drive"] == {"v": 0.0, "w": 0.0}
    out = logic.step(inputs(ranges=front(0.5), verdict="left"), T + 0.1)
    assert out["statemachine/state"]["base"] == "maneuver"
    assert (
        out["statemachine/state"]["side"] == "right"
        and out["statemachine/state"]["decision"] is None
    )
    assert out["cmd/drive"]["w"] == pytest.approx(-0.8)  # turning right on the spot


@pytest.mark.parametrize("forced,said", [("left", "right"), ("right", "left")])
def test_forced_first_verdict_takes_the_other_side_once(forced, said):
    logic = Logic(UNRAMPED)
    logic.reset(seed=3, overrides={"force_first_verdict": forced})
    logic.head.state, logic.base.state, logic.mem.last_seen_t = "locked", "approach", T
    out = logic.step(inputs(ranges=front(0.5), verdict=said), T)
    decision = out["statemachine/state"]["decision"]
    assert decision["verdict"] == forced and decision["decider"] == said
    assert decision["why"] == "forced"
    # the second decision of the trial is the decider's again
    logic.mem.side, logic.base.state = None, "approach"
    out = logic.step(inputs(ranges=front(0.5), verdict=said), T + 0.1)
    assert out["statemachine/state"]["decision"]["verdict"] == said


def test_reset_refuses_a_bad_forced_verdict_and_unknown_parameters():
    logic = Logic(UNRAMPED)
    with pytest.raises(ValueError, match="force_first_verdict"):
        logic.reset(overrides={"force_first_verdict": "up"})
    with pytest.raises(KeyError, match="no_such"):
        logic.reset(overrides={"no_such": 1})
    logic.reset(overrides={"force_first_verdict": None, "v_max": 0.2})
    assert logic.p["v_max"] == 0.2 and logic.mem.pathfinding.force_first is None


def test_escape_takes_the_other_side_of_the_last_abort():
    trap = {"returning": True, "return_t0": T, "waypoint": (0.0, 0.0), "last_aborted_side": LEFT}
    logic = prime("reset", escape=trap)
    out = logic.step(inputs(), T)
    state = out["statemachine/state"]
    assert state["base"] == "pathfinding" and state["side"] == "right"
    assert state["decision"]["why"] == "escape" and logic.mem.maneuver.extended
    assert logic.mem.escape.waypoint is None and logic.mem.escape.aborts == 0


@pytest.mark.parametrize(
    "ranges,side",
    [
        ([NAN] * 7 + [0.12], "left"),  # right-front diagonal inside stop_m: round it, leftward
        ([NAN, 0.12] + [NAN] * 6, "right"),
        ([0.2] + [NAN] * 7, "right"),  # front only: the other side of the last abort (left)
    ],
)
def test_a_shut_return_escapes_round_what_shut_it(ranges, side):
    trap = {"returning": True, "return_t0": T, "waypoint": (2.0, 0.0), "last_aborted_side": LEFT}
    logic = prime("reset", escape=trap)
    out = logic.step(inputs(ranges=ranges), T)
    state = out["statemachine/state"]
    assert state["base"] == "pathfinding" and state["side"] == side
    assert state["decision"]["why"] == "escape"


def test_first_abort_remembers_where_pathfinding_began():
    logic = prime("approach")
    logic.step(inputs(ranges=front(0.5), pose=(1.0, 2.0, 0.0)), T)  # -> pathfinding
    logic.mem.last_pose = (1.0, 2.0, 0.0)
    logic.step(inputs(pose=(1.0, 2.0, 0.0)), T + 0.1)  # -> maneuver
    out = logic.step(inputs(head=math.radians(-125), pose=(1.2, 2.3, 1.0)), T + 0.2)
    assert out["statemachine/state"]["base"] == "reset"
    assert logic.mem.escape.waypoint == (1.0, 2.0) and logic.mem.escape.aborts == 1


# ---------------------------------------------------------------- safety


@pytest.mark.parametrize("missing", ["locker/subject", "ultrasonic/ranges", "state/turntable"])
def test_stale_input_stops_the_base(missing):
    logic = prime("approach")
    feed = inputs()
    feed[missing] = None
    out = logic.step(feed, T)
    assert out["cmd/drive"] == {"v": 0.0, "w": 0.0}
    assert missing in out["statemachine/state"]["safety"]


def test_stale_odometry_matters_only_where_it_is_used():
    assert "state/odometry" not in needed_inputs("approach", seen=True)
    assert "state/odometry" in needed_inputs("maneuver", seen=True)
    assert "state/odometry" in needed_inputs("approach", seen=False)
    assert "decider/verdict" in needed_inputs("pathfinding", seen=True)


def test_the_base_does_not_move_without_the_verdict_or_the_grid():
    # a dead depth chain (kinect, decider) or mapper: what the ring cannot see is unknown
    for missing in ("decider/verdict", "mapper/grid"):
        assert missing in needed_inputs("approach", seen=True)
        logic = prime("approach")
        feed = inputs()
        feed[missing] = None
        assert logic.step(feed, T)["cmd/drive"] == {"v": 0.0, "w": 0.0}


def test_front_stop_whatever_the_state():
    # approach wants 0.3 m/s; the right-front diagonal reads 0.12 m < stop_m 0.15 m
    logic = prime("approach")
    ranges = [NAN, NAN, NAN, NAN, NAN, NAN, NAN, 0.12]
    # the diagonal alone (0.12 m < obstacle_diag_m 0.25 m) would be pathfinding: aim past it
    logic.mem.side = None
    out = logic.step(inputs(ranges=ranges, bearing=0.0, head=0.0), T)
    assert out["cmd/drive"]["v"] == 0.0
    # in a maneuver step: v > 0 asked, front within stop_m
    logic = prime("maneuver", side=1, maneuver={"phase": "wall", "t0": T, "extended": True})
    out = logic.step(inputs(ranges=[0.1, NAN, 0.35, NAN, NAN, NAN, 0.35, NAN]), T)
    assert out["cmd/drive"]["v"] == 0.0


def test_the_escape_wall_follow_counts_its_turn_only_while_the_wall_is_lost():
    # wall kept on the right (side left); the robot turned 0.1 rad since the last tick
    wall = {"phase": "wall", "t0": T, "extended": True, "stall_t": T}
    logic = prime("maneuver", side=1, maneuver=wall)
    logic.mem.last_pose = (0.0, 0.0, -0.1)
    logic.mem.maneuver.wall_lost_turn = 1.0
    logic.step(inputs(head=math.radians(-40)), T)  # no echo anywhere: lost
    assert logic.mem.maneuver.wall_lost_turn == pytest.approx(1.1)
    logic.mem.last_pose = (0.0, 0.0, -0.1)
    wall = [NAN, NAN, NAN, NAN, NAN, NAN, 0.4, NAN]  # right side 0.4 m: the wall is there
    logic.step(inputs(head=math.radians(-40), ranges=wall), T + 0.1)
    assert logic.mem.maneuver.wall_lost_turn == 0.0


def test_back_stop_when_reversing():
    # subject at 1.5 m: too near, approach backs off at 0.5 * (1.5 - 2.5) = -0.5 -> -0.3 m/s
    logic = prime("approach")
    out = logic.step(inputs(range_m=1.5), T)
    assert out["cmd/drive"]["v"] == pytest.approx(-0.3)
    logic = prime("approach")
    logic.p["retreat_v"] = 0.0  # no sideways retreat: the stop itself is under test
    out = logic.step(inputs(range_m=1.5, ranges=[NAN, NAN, NAN, NAN, 0.1, NAN, NAN, NAN]), T)
    assert out["cmd/drive"]["v"] == 0.0
    assert out["statemachine/state"]["safety"] == "back 0.10 m < stop_m 0.15 m"


WALL_BEHIND = [
    NAN,
    NAN,
    NAN,
    0.8,
    0.2,
    0.25,
    0.5,
    NAN,
]  # a wall 0.2 m behind, something on the right


def test_too_near_with_a_wall_behind_turns_away_from_the_nearer_side_and_drives():
    logic = prime("approach")
    out = logic.step(inputs(range_m=1.5, ranges=WALL_BEHIND), T)
    assert (logic.fired[1].row.guard_name, logic.mem.retreat.side) == ("retreat_due", LEFT)
    # she is dead ahead and must end 110 deg to the right: turn left at the rate limit,
    # no forward speed until within drive_align_rad of that heading
    assert out["cmd/drive"] == {"v": 0.0, "w": pytest.approx(logic.p["w_max"])}
    logic.step(inputs(range_m=1.5, ranges=CLEAR, head=math.radians(-105)), T + 0.1)
    out = logic.step(inputs(range_m=1.6, ranges=CLEAR, head=math.radians(-110)), T + 0.2)
    assert logic.fired[1].row.guard_name == "retreat_due"  # the back is clear now: still on
    assert out["cmd/drive"]["v"] == pytest.approx(logic.p["retreat_v"])
    assert out["cmd/drive"]["w"] == pytest.approx(0.0, abs=1e-6)
    out = logic.step(inputs(range_m=2.3, ranges=CLEAR, head=math.radians(-110)), T + 0.3)
    assert (out["statemachine/state"]["base"], logic.mem.retreat.side) == ("idle", None)


def test_in_the_zone_with_the_map_stop_holding_the_drive_it_settles_there():
    """2.83 m from her, beyond the inner zone, with nothing in the ring's cones: the map's
    stop held the last forward command (a low box below the beams) and the approach settles
    in the zone (choice room 9106-3 went round by a plan 0.00 m long and back for 180 s).
    Without that hold it drives on."""
    logic = prime("approach", map_stop_t=T - 0.1)
    out = logic.step(inputs(range_m=2.83), T)
    assert logic.fired[1].row.guard_name == "in_zone_blocked"
    assert out["statemachine/state"]["base"] == "idle"
    logic = prime("approach")
    out = logic.step(inputs(range_m=2.83), T)
    assert out["statemachine/state"]["base"] == "approach" and out["cmd/drive"]["v"] > 0.0


def test_in_the_zone_with_an_echo_stop_holding_the_drive_it_settles_there():
    """2.87 m from her with a decoy just off the body's front, beside the front cone: the echo
    stop held the last forward command and the approach settles in the zone (fresh room
    hidden-start-9118-89 stood there, held, for 220 s). Outside the zone the hold alone is
    not enough."""
    logic = prime("approach", stop_t=T - 0.1)
    out = logic.step(inputs(range_m=2.87), T)
    assert logic.fired[1].row.guard_name == "in_zone_blocked"
    assert out["statemachine/state"]["base"] == "idle"
    logic = prime("approach", stop_t=T - 0.1)
    out = logic.step(inputs(range_m=3.2), T)
    assert out["statemachine/state"]["base"] != "idle"


def test_in_the_zone_with_a_front_diagonal_echo_it_settles_there():
    """2.82 m from her, beyond the inner zone, a wall 0.2 m off the front-right diagonal
    (below obstacle_diag_m): the approach settles in the zone instead of planning round
    (fresh room hidden-start-9127-117 turned between approach and a 0.16 m plan for 235 s).
    Beyond the zone the diagonal still sends it to pathfinding."""
    diagonal = [NAN, NAN, NAN, NAN, NAN, NAN, NAN, 0.2]
    logic = prime("approach")
    out = logic.step(inputs(range_m=2.82, ranges=diagonal), T)
    assert logic.fired[1].row.guard_name == "in_zone_blocked"
    assert out["statemachine/state"]["base"] == "idle"
    logic = prime("approach")
    out = logic.step(inputs(range_m=3.3, ranges=diagonal), T)
    assert out["statemachine/state"]["base"] == "pathfinding"


def test_a_retreat_blocked_ahead_just_inside_the_zone_settles_there():
    # the retreat drives away from her and meets a wall 2.014 m from her: short of the inner
    # zone, but in the zone by more than zone_edge_tol_m; nothing lets the range open further
    logic = prime("approach")
    logic.step(inputs(range_m=1.5, ranges=WALL_BEHIND), T)
    assert logic.mem.retreat.side == LEFT
    ahead = [0.1, NAN, NAN, NAN, NAN, NAN, NAN, NAN]  # the wall 0.1 m ahead
    out = logic.step(inputs(range_m=2.014, ranges=ahead, head=math.radians(-110)), T + 0.1)
    assert logic.fired[1].row.guard_name == "in_zone_blocked"
    assert out["statemachine/state"]["base"] == "idle"
    # 2.005 m is on the zone's edge: the retreat goes on, held by the wall
    logic = prime("approach")
    logic.step(inputs(range_m=1.5, ranges=WALL_BEHIND), T)
    logic.step(inputs(range_m=2.005, ranges=ahead, head=math.radians(-110)), T + 0.1)
    assert logic.fired[1].row.guard_name == "retreat_due"


def test_roomier_side_reads_the_side_sensors():
    assert retreat.roomier_side(np.array(WALL_BEHIND)) == LEFT
    assert retreat.roomier_side(np.array([NAN, NAN, 0.3, 0.1, NAN, 0.1, 1.0, NAN])) == RIGHT
    assert retreat.roomier_side(np.array(CLEAR)) == LEFT  # a tie goes left


def test_a_wall_behind_on_the_retreat_side_makes_it_drive_along_the_wall():
    p = Logic(UNRAMPED).p
    assert retreat.retreat_heading(np.array(WALL_BEHIND), LEFT, p) == p["retreat_angle_rad"]
    along = [NAN, NAN, NAN, 0.4, 0.2, 0.25, 0.5, NAN]  # back-left diagonal 0.4 < obstacle_m
    assert retreat.retreat_heading(np.array(along), LEFT, p) == pytest.approx(math.pi / 2)


def test_motion_stop_reason_reads_only_the_direction_of_motion():
    ranges = np.array([0.1, NAN, NAN, NAN, 2.0, NAN, NAN, NAN])
    assert motion_stop_reason(0.2, ranges, 0.15) == "front 0.10 m < stop_m 0.15 m"
    assert motion_stop_reason(-0.2, ranges, 0.15) is None
    assert motion_stop_reason(0.0, ranges, 0.15) is None


def test_invalid_event_raises():
    logic = Logic(UNRAMPED)
    with pytest.raises(InvalidEvent, match="'sense' is not valid in state 'scan'"):
        logic.head.fire("sense", None)


def test_a_hold_lock_far_from_her_last_place_is_not_her():
    logic = prime("idle", subject_xy=(2.5, 0.0))
    hold = inputs(range_m=2.5, bearing=0.0)
    hold["locker/subject"]["how"] = "hold"
    logic.step(hold, T)
    assert logic.mem.last_seen_t == T  # 0 m from where she was: accepted
    far = inputs(range_m=2.5, bearing=0.5)  # 2 * 2.5 * sin(0.25) = 1.24 m away: refused
    far["locker/subject"]["how"] = "hold"
    logic.step(far, T + 0.1)
    assert logic.mem.last_seen_t == T
    marker = inputs(range_m=2.5, bearing=0.5)
    marker["locker/subject"]["how"] = "marker"  # the marker itself may move her anywhere
    logic.step(marker, T + 0.2)
    assert logic.mem.last_seen_t == T + 0.2


def test_idle_needs_her_marker_not_a_held_body():
    held = inputs(range_m=2.5)
    held["locker/subject"]["how"] = "hold"
    logic = prime("approach")
    assert logic.step(held, T)["statemachine/state"]["base"] == "approach"
    marker = inputs(range_m=2.5)
    marker["locker/subject"]["how"] = "marker"
    assert logic.step(marker, T + 0.1)["statemachine/state"]["base"] == "idle"


def test_hidden_in_the_zone_still_closes_in_slowly():
    # seen at 2.6 m: in the inner zone, stand; hidden at the same place: v_min = 0.05 m/s on
    logic = prime("approach")
    out = logic.step(inputs(range_m=2.6, pose=(0.0, 0.0, 0.0)), T)
    assert out["statemachine/state"]["base"] == "idle"
    logic = prime("approach", subject_xy=(2.6, 0.0), theta=0.0)
    out = logic.step(inputs(locked=False, pose=(0.0, 0.0, 0.0)), T)
    assert out["statemachine/state"]["base"] == "approach"
    assert out["cmd/drive"]["v"] == pytest.approx(0.05)


@pytest.mark.parametrize(
    "seen,range_m,expected",
    [
        (False, 2.5, "ahead"),  # hidden, mid zone: creep ahead to find her
        (False, 2.1, "still"),  # hidden, near edge of the zone: neither way
        (False, 1.9, "back"),  # hidden and too near
        (True, 2.1, "back"),  # seen near the edge: the plain profile backs off
        (True, 2.5, "still"),
    ],
)
def test_hidden_subject_on_the_zone_edge_gives_no_rocking(seen, range_m, expected):
    logic = Logic(UNRAMPED)
    ctx = context.Ctx(t=T, p=logic.p, mem=logic.mem, seen=seen, range_m=range_m, theta=0.0)
    v = approach.approach_target_speed(ctx)
    assert {"ahead": v > 0, "still": v == 0, "back": v < 0}[expected], v


def test_peek_points_step_across_her_line_one_side_the_other_then_farther():
    # robot at the origin, she is 2 m along +x: her line's left is +y
    points = peek.peek_points((0.0, 0.0, 0.0), (2.0, 0.0), LEFT, 0.5)
    assert np.allclose(points, [(0.0, 0.5), (0.0, -0.5), (0.0, 1.0)])
    right_first = peek.peek_points((1.0, 1.0, 0.0), (1.0, 3.0), RIGHT, 0.5)
    assert np.allclose(right_first, [(1.5, 1.0), (0.5, 1.0), (2.0, 1.0)])  # left of +y is -x


def test_a_peek_turns_toward_its_first_point():
    logic = prime("approach", last_seen_t=T - 2.0, subject_xy=(2.5, 0.0))
    out = logic.step(inputs(locked=False), T)
    assert logic.fired[1].row.guard_name == "peek_due"
    assert logic.mem.peek.active and len(logic.mem.peek.points) == 3
    assert out["cmd/drive"]["w"] > 0.0  # the first point lies 90 deg to the left


def test_hidden_time_counts_from_the_end_of_the_last_encounter():
    # hidden 10 s, but the base went round an obstruction until 2 s ago: dead reckoning
    # keeps her (lost_s = 6 s) instead of giving up the moment the encounter ends
    after_round = prime("approach", last_seen_t=T - 10.0, subject_xy=(4.0, 0.0), round_t=T - 2.0)
    after_round.step(inputs(locked=False), T)
    assert after_round.head.state == "locked"
    no_round = prime("approach", last_seen_t=T - 10.0, subject_xy=(4.0, 0.0))
    no_round.step(inputs(locked=False), T)
    assert no_round.head.state == "scan"


def test_a_lost_subject_is_searched_for_where_she_was_last_held():
    logic = prime("approach", last_seen_t=T - 6.5, subject_xy=(4.0, 1.0))
    logic.step(inputs(locked=False), T)  # lost: the scan begins and keeps her last place
    assert (logic.head.state, logic.mem.search.last_place, logic.mem.subject_xy) == (
        "scan",
        (4.0, 1.0),
        None,
    )
    logic.step(inputs(locked=False), T + 11.9)
    assert logic.head.state == "scan"  # not yet a whole search_after_s of scanning
    out = logic.step(inputs(locked=False), T + 12.0)
    assert (logic.head.state, out["statemachine/state"]["base"]) == ("locked", "approach")
    assert (logic.mem.subject_xy, logic.mem.search.count) == ((4.0, 1.0), 1)
    assert out["cmd/drive"]["w"] > 0.0  # she was last held ahead-left: the body turns there
    # the search holds her place for lost_s from its start, not from her last sighting
    logic.step(inputs(locked=False), T + 17.9)
    assert logic.head.state == "locked"
    logic.step(inputs(locked=False), T + 18.1)
    assert logic.head.state == "scan"


def test_seeing_her_again_resets_the_search_count():
    searched = {"last_place": (4.0, 0.0), "scan_t0": T - 20.0, "count": 2}
    logic = prime("halted", head="scan", search=searched)
    logic.step(inputs(), T)
    assert (logic.head.state, logic.mem.search.count, logic.mem.search.started_t) == (
        "locked",
        0,
        None,
    )


@pytest.mark.parametrize("side", [LEFT, RIGHT])
def test_a_step_heads_back_inside_the_swept_corridor(side):
    # the front has read clear over 40 deg of turn but for the last 0.01 rad
    logic = prime("maneuver", side=side, maneuver={"phase": "turn", "sweep": 0.69, "t0": T})
    logic.mem.last_pose = (0.0, 0.0, -side * 0.02)  # turned 0.02 rad toward `side` this tick
    logic.step(inputs(head=math.radians(-side * 60)), T)
    assert logic.mem.maneuver.phase == "step"
    assert logic.mem.maneuver.heading_ref == pytest.approx(-side * logic.p["step_back_rad"])


def test_every_behaviour_memory_is_held_by_memory_once():
    import importlib
    import pkgutil

    from services.statemachine import behaviours
    from services.statemachine.memory import Memory

    held = [f.type for f in dataclasses.fields(Memory)]
    for info in pkgutil.iter_modules(behaviours.__path__):
        module = importlib.import_module(f"services.statemachine.behaviours.{info.name}")
        for name, value in vars(module).items():
            if name.endswith("Memory") and value.__module__ == module.__name__:
                assert held.count(value) == 1, (info.name, name)


def test_the_end_of_an_encounter_clears_what_went_round_but_not_the_trap():
    logic = prime(
        "maneuver",
        side=LEFT,
        maneuver={"phase": "wall", "extended": True},
        peek={"active": True, "points": [(1.0, 0.0)]},
        retreat={"side": RIGHT},
        escape={"aborts": 1, "waypoint": (1.0, 2.0)},
    )
    logic.mem.end_encounter()
    m = logic.mem
    assert (m.side, m.maneuver.phase, m.maneuver.extended) == (None, "", False)
    assert (m.peek.active, m.peek.points, m.retreat.side) == (False, [], None)
    assert (m.escape.aborts, m.escape.waypoint) == (1, (1.0, 2.0))


def test_following_the_plan_steers_on_the_pursuit_arc_with_the_head_on_her():
    logic = prime("follow_path", **FOLLOWING)
    out = logic.step(inputs(bearing=0.1, head=math.radians(-30), **MAP), T)
    # lookahead 0.5 m from the origin on PLAN's first segment (0.5, 0.3) (0.583 m long):
    # the point is (0.4287, 0.2572); k = 2 * 0.2572 / 0.25 = 2.058 (radius 0.486 < 0.6 m):
    # v = 0.3 * 0.486 / 0.6 = 0.243, w = v * k = 0.5
    u = 0.5 / math.hypot(0.5, 0.3)
    k = 2 * 0.3 * u / 0.25
    assert out["cmd/drive"]["v"] == pytest.approx(0.3 / k / 0.6)
    assert out["cmd/drive"]["w"] == pytest.approx(0.5)
    # loop 1 is unchanged: the head turns on toward her
    assert out["cmd/turntable"]["angle"] == pytest.approx(math.radians(-30) + 0.1)
    assert out["statemachine/state"]["base"] == "follow_path"


def test_following_the_plan_does_not_turn_the_flank_onto_a_near_side_echo():
    """The same arc (w 0.5, a left turn) with the left sensor (index 2, +90 deg) reading
    0.1 m, under stop_m: the turn is dropped (the echo stop holds the drive as well: no grid
    explains the echo); with the right sensor reading it instead, the left turn is kept."""
    for near, w in ((2, 0.0), (6, 0.5)):
        ranges = list(CLEAR)
        ranges[near] = 0.1
        logic = prime("follow_path", **FOLLOWING)
        out = logic.step(inputs(bearing=0.1, head=math.radians(-30), ranges=ranges, **MAP), T)
        assert out["cmd/drive"]["w"] == pytest.approx(w)


def test_a_followed_path_needs_the_verdict_and_odometry():
    assert needed_inputs("follow_path", True)[-2:] == ("state/odometry", "decider/verdict")
    logic = prime("follow_path", **FOLLOWING)
    feed = inputs(**MAP)
    del feed["decider/verdict"]
    out = logic.step(feed, T)
    assert out["cmd/drive"] == {"v": 0.0, "w": 0.0}
    assert out["statemachine/state"]["safety"].startswith("stale: decider/verdict")


def test_arriving_forgets_the_path():
    logic = prime("follow_path", **FOLLOWING)
    logic.step(inputs(range_m=2.5, **MAP), T)
    assert (logic.mem.follow_path.path, logic.mem.follow_path.t, logic.mem.side) == (
        None,
        None,
        None,
    )


def test_a_plan_on_the_other_side_is_taken_only_when_it_persists():
    # committed left; this tick's plan goes right (a tie flipping with the paper's verdict)
    logic = prime("follow_path", **following(0.5))
    out = logic.step(inputs(verdict="right", mode="map", path=[[0.0, 0.0], [0.5, -0.3]]), T)
    assert logic.mem.side == LEFT and out["cmd/drive"]["w"] > 0.0  # on along PLAN, to the left
    assert logic.mem.follow_path.t == T - 0.5  # the left path held, not replaced
    # right for longer than path_hold_s (1 s): the side switches
    logic = prime("follow_path", **following(1.5))
    out = logic.step(inputs(verdict="right", mode="map", path=[[0.0, 0.0], [0.5, -0.3]]), T)
    assert (logic.mem.side, logic.mem.follow_path.t) == (RIGHT, T)
    assert out["cmd/drive"]["w"] < 0.0


# (since, a map stop this tick, commanded v, expected since) at t = T
MAP_HOLD_CASES = [
    (None, True, 0.3, T),  # the first tick it holds a forward command
    (T - 2.0, True, 0.3, T - 2.0),  # still holding: the start is kept
    (T - 2.0, False, 0.3, None),  # let go
    (T - 2.0, True, -0.3, None),  # backing: not the way ahead
    (T - 2.0, True, 0.0, None),
]


@pytest.mark.parametrize("since,stopped,v,expected", MAP_HOLD_CASES)
def test_map_hold_start(since, stopped, v, expected):
    reason = "map: occupied cell 0.10 m ahead" if stopped else None
    assert map_hold_start(since, reason, v, T) == expected


def wall_grid(x_m: float):
    """FREE_GRID with a lethal column of cells at x = x_m (the robot at the origin facing +x)."""
    grid = {**FREE_GRID, "cells": FREE_GRID["cells"].copy()}
    i = int((x_m - grid["origin"][0]) / grid["resolution"])
    grid["cells"][:, i] = 254
    return grid


def test_a_map_stop_held_for_map_blocked_s_sends_approach_round():
    """A wall 0.35 m ahead that only the map knows (no echo): the map stops the approach; a
    second later approach takes it as blocked ahead and goes to pathfinding."""
    logic = prime("approach")
    held = {**inputs(), "mapper/grid": wall_grid(0.35)}
    out = logic.step(held, T)
    assert out["statemachine/state"]["safety"].startswith("map: occupied cell")
    assert out["cmd/drive"]["v"] == 0.0 and logic.mem.map_stop_t == T
    logic.step(held, T + 0.5)
    assert logic.base.state == "approach" and logic.mem.map_stop_t == T
    logic.step(held, T + 1.0)
    assert (logic.fired[1].row.guard_name, logic.base.state) == ("blocked_ahead", "pathfinding")
    assert logic.mem.map_stop_t is None  # pathfinding stops: nothing forward is held


def test_a_ring_echo_off_the_map_beside_the_sweep_stops_the_drive():
    """A person the diagonal cone saw a moment ago at (0.4, 0.2) m, between the cones now and
    left out of the map: the approach's sweep over 0.5 s (0.15 m at 0.3 m/s) brings the
    body's disc within 0.32 m of it (radius 0.25 + margin 0.1 = 0.35); the drive stops and
    turning stays allowed (the fan that steers past is off: NO_FAN). Now no echo: it
    drives."""
    logic = prime("approach", params=NO_FAN, echoes=[echo_entry(T - 0.5, [[0.4, 0.2]], [0.1])])
    out = logic.step({**inputs(), "mapper/grid": FREE_GRID}, T)
    assert out["statemachine/state"]["safety"].startswith("echo stop")
    assert out["cmd/drive"]["v"] == 0.0
    assert logic.mem.stop_t == T
    logic = prime("approach", params=NO_FAN, echoes=[echo_entry(T - 2.5, [[0.4, 0.2]], [0.1])])
    out = logic.step({**inputs(), "mapper/grid": FREE_GRID}, T)  # kept 2 s of motion only
    assert out["statemachine/state"]["safety"] is None and out["cmd/drive"]["v"] > 0.1


def test_a_persons_echoes_age_only_while_the_body_moves():
    """Seen 0.5 s ago, a person's echo (kept by motion) stays through 3 s of standing still
    (the cones sweep nothing new: she stays unseen between two of them) and is forgotten
    after 1.6 s more of driving (2 s of motion in all); a wall's echo (by the clock) seen
    with it is forgotten during the wait."""
    logic = prime("approach")
    mem, pts, margins = logic.mem, np.array([[0.4, 0.2], [0.5, -0.3]]), np.array([0.15, 0.1])
    mem.echo_clock, mem.echo_t = 0.0, None
    mem.keep_echoes(T - 0.5, True, pts, margins, 2.0, np.array([True, False]))
    none = (np.zeros((0, 2)), np.zeros(0), 2.0, np.zeros(0, bool))
    mem.keep_echoes(T, True, *none)
    assert len(mem.echo_points()[0]) == 2
    mem.keep_echoes(T + 3.0, False, *none)
    assert mem.echo_points()[0].tolist() == [[0.4, 0.2]] and mem.echo_clock == 0.5
    mem.keep_echoes(T + 4.0, True, *none)  # 1.5 s of motion since she was seen
    assert len(mem.echo_points()[0]) == 1
    mem.keep_echoes(T + 4.6, True, *none)  # 2.1 s
    assert len(mem.echo_points()[0]) == 0


def test_an_echo_in_seen_space_keeps_a_childs_radius_off_and_one_in_unseen_space_less():
    """The sweep ends at (0.15, 0); an echo at (0.4, 0.29) is 0.383 m from there: within
    0.25 + 0.15 (a child's radius, where the map has seen the place and left it free), not
    within 0.25 + 0.1 (a place the map has not seen, where a wall may stand)."""
    point = np.array([[0.4, 0.29]])
    for margin, stops in ((0.15, True), (0.1, False)):
        logic = prime("approach", params=NO_FAN, echoes=[echo_entry(T - 0.5, point, [margin])])
        out = logic.step({**inputs(), "mapper/grid": FREE_GRID}, T)
        assert (out["statemachine/state"]["safety"] or "").startswith("echo stop") == stops


def test_the_approach_steers_past_a_child_beside_the_way_and_stops_when_boxed_in():
    """A child's echo at (0.35, 0.2) m, her 5 m ahead: the approach's sweep (0.15 m at 0.3
    m/s) ends 0.28 m from it, within the body's 0.25 + 0.1; so would the straight arc at half
    the speed (0.34 m). Of the fan's 9 arcs at half the speed, the one nearest her that keeps
    0.35 m off turns right, and no stop holds it. With echoes left, right and ahead, no arc
    of the fan comes nearer her clear of them: the echo stop holds the drive."""
    logic = prime("approach", echoes=[echo_entry(T - 0.5, [[0.35, 0.2]], [0.1])])
    out = logic.step({**inputs(), "mapper/grid": FREE_GRID}, T)
    drive = out["cmd/drive"]
    assert out["statemachine/state"]["safety"] is None
    assert drive["v"] == pytest.approx(0.15, abs=0.01) and drive["w"] < 0.0
    boxed = [[0.35, 0.2], [0.35, -0.2], [0.45, 0.0]]
    logic = prime("approach", echoes=[echo_entry(T - 0.5, boxed, [0.1, 0.1, 0.1])])
    out = logic.step({**inputs(), "mapper/grid": FREE_GRID}, T)
    assert out["statemachine/state"]["safety"].startswith("echo stop")
    assert out["cmd/drive"]["v"] == 0.0


def test_an_echo_is_kept_with_the_margin_of_the_cell_it_lies_in():
    """The left diagonal cone reads 0.3 m: its echo on the axis is kept with 0.15 m on a grid
    that saw the place free, with 0.1 m on an unknown grid; its spread copies (her width
    across the cone already) with 0.1 m on both."""
    ranges = list(CLEAR)
    ranges[1] = 0.3
    for grid, margin in ((FREE_GRID, 0.15), (uniform_grid(UNKNOWN), 0.1)):
        logic = prime("approach")
        logic.step({**inputs(ranges=ranges), "mapper/grid": grid}, T)
        points, margins = logic.mem.echo_points()
        assert len(points) == 3 and margins.tolist() == [margin, 0.1, 0.1]
        assert np.hypot(*points[0]) == pytest.approx(0.25 + 0.3)  # the axis point first


def body_at(body_id: int, fwd: float, left: float) -> dict:
    """kinect/bodies with one body `fwd` ahead of and `left` of the camera (head at 0)."""
    return {"bodies": [{"id": body_id, "pixel": [256.0, 212.0],
                        "position": [-left, 0.0, fwd], "chest_state": "tracked"}]}  # fmt: skip


def test_a_child_seen_beside_the_way_stops_the_drive_after_the_camera_turned_away():
    """A child (not her) 0.4 m ahead, 0.2 m left: the approach's sweep over 0.5 s ends at
    (0.15, 0), 0.32 m from her, within the body's 0.25 m and a child's 0.15 m: the drive
    stops. A tick later the camera sees no one (it looked away; the ring's cones have gaps
    there): she is still kept, and the drive still stops. Her own body is never kept."""
    logic = prime("approach")
    out = logic.step({**inputs(), "kinect/bodies": body_at(3, 0.4, 0.2)}, T)
    assert out["statemachine/state"]["safety"].startswith("echo stop")
    out = logic.step({**inputs(), "kinect/bodies": {"bodies": []}}, T + 0.1)
    assert out["statemachine/state"]["safety"].startswith("echo stop")
    assert out["cmd/drive"]["v"] == 0.0
    mine = prime("approach")
    hers = inputs()
    hers["locker/subject"]["id"] = 3
    out = mine.step({**hers, "kinect/bodies": body_at(3, 0.4, 0.2)}, T)
    assert out["statemachine/state"]["safety"] is None and not mine.mem.people


def test_a_person_is_kept_for_people_keep_s_of_motion_at_her_last_place():
    mem = prime("approach").mem
    mem.echo_clock = 0.0
    mem.keep_people([3], np.array([[1.0, 2.0]]), 0.15, 5.0)
    mem.echo_clock = 2.0
    mem.keep_people([3], np.array([[1.5, 2.0]]), 0.15, 5.0)  # seen again: moved
    mem.echo_clock = 6.9
    mem.keep_people([], np.zeros((0, 2)), 0.15, 5.0)
    pts, margins = mem.echo_points()
    assert pts.tolist() == [[1.5, 2.0]] and margins.tolist() == [0.15]
    mem.echo_clock = 7.0  # 5 s of motion since she was last seen
    mem.keep_people([], np.zeros((0, 2)), 0.15, 5.0)
    assert len(mem.echo_points()[0]) == 0


def test_past_the_heads_limit_the_body_turns_the_way_the_head_looks():
    """The head at its left limit (2.97 rad), her 0.44 rad further left in its view: she is
    3.41 rad left of the body's axis, not 2.87 rad right of it, so the body turns left and
    the head keeps her (turning right took her out of the head's reach)."""
    logic = prime("approach")
    logic.step(inputs(bearing=0.44, head=2.97, range_m=2.9), T)
    assert logic.mem.theta == pytest.approx(3.41)
    out = logic.step(inputs(bearing=0.44, head=2.97, range_m=2.9), T + 0.1)
    assert out["cmd/drive"]["w"] > 0.0


def test_a_path_that_sweeps_the_body_into_her_is_stopped():
    """Following the plan round to the left (PLAN) with her 0.6 m away, 0.3 rad left (0.57,
    0.18): the sweep of the next 0.5 s comes within the body's 0.25 m and her_clear_m 0.3 of
    her place, so the drive stops (a plan's path led the body into her, fresh room
    hidden-start-9125-30). With her 5 m away the same path drives on."""
    for range_m, stops in ((0.6, True), (5.0, False)):
        logic = prime("follow_path", **following())
        out = logic.step(inputs(bearing=0.3, range_m=range_m, **MAP), T)
        safety = out["statemachine/state"]["safety"] or ""
        assert safety.startswith("echo stop: the sweep comes too near her") == stops
        assert (out["cmd/drive"]["v"] == 0.0) == stops
