"""The last stage (services/statemachine/limits.py): numbers checked by hand."""

import math

import numpy as np
import pytest

from services.statemachine import limits
from services.statemachine.limits import Sent
from services.statemachine.logic import Logic
from tests.grids import FREE, uniform_grid

P = {
    "limit_v_mps": 0.5,
    "limit_w_radps": 1.5,
    "limit_accel_mps2": 0.5,
    "limit_turn_accel_radps2": 3.0,
    "limit_dt_max_s": 0.1,
    "head_limit_rad": 2.9670597,
    "head_rate_max": 2.0943951,
}


def test_rate_limit_moves_at_most_one_step():
    assert limits.rate_limit(0.0, 0.3, 0.05) == 0.05
    assert limits.rate_limit(0.3, 0.0, 0.05) == pytest.approx(0.25)
    assert limits.rate_limit(0.2, 0.22, 0.05) == pytest.approx(0.22)


@pytest.mark.parametrize(
    ("t", "last", "expected"),
    [
        (10.1, None, 0.1),  # the first command: the base at rest, one tick
        (10.1, 10.0, 0.1),  # 0.09999999999999964 taken to the millisecond
        (10.03, 10.0, 0.03),
        (11.0, 10.0, 0.1),  # a late tick buys no larger jump
        (9.0, 10.0, 0.0),  # time going back: no change at all
    ],
)
def test_step_dt(t, last, expected):
    assert limits.step_dt(t, last, 0.1) == expected


def test_drive_clamps_speed_then_acceleration():
    # 2 m/s asked, 0.5 allowed, from 0.4: one step of 0.5 m/s^2 * 0.1 s = 0.05 -> 0.45
    v, w = limits.limit_drive(2.0, -9.0, Sent(0.4, -1.4, 0.0), 0.1, P)
    assert v == pytest.approx(0.45) and w == pytest.approx(-1.5)  # -1.4 - 0.3 clamped first
    v, w = limits.limit_drive(-2.0, 9.0, Sent(-0.5, 1.5, 0.0), 0.1, P)
    assert (v, w) == (-0.5, 1.5)


def test_a_non_finite_drive_value_stops_at_once():
    for v, w in [(math.nan, 0.1), (0.1, math.inf), (-math.inf, math.nan)]:
        out = limits.drive_command(v, w, Sent(0.4, 1.0, 0.0), 0.1, False, P)
        assert out[:2] == (0.0, 0.0) and out[2]
    assert limits.drive_command(math.nan, 0.0, Sent(), 0.1, False, P)[2] == ["v"]


def test_a_stale_stop_is_not_ramped():
    assert limits.drive_command(0.0, 0.0, Sent(0.4, 1.0, 0.0), 0.1, True, P) == (0.0, 0.0, [])


def test_head_clamped_and_a_non_finite_target_holds_where_it_is():
    assert limits.head_command(4.0, 9.0, 0.0, P) == (2.9670597, 2.0943951, [])
    assert limits.head_command(-4.0, -1.0, 0.0, P) == (-2.9670597, 0.0, [])
    assert limits.head_command(math.nan, 1.0, 0.7, P) == (0.7, 0.0, ["angle"])
    assert limits.head_command(math.inf, 1.0, math.nan, P) == (0.0, 0.0, ["angle"])
    assert limits.head_command(0.5, math.nan, 0.7, P) == (0.5, 0.0, ["rate"])


FREE_GRID = uniform_grid(FREE)  # nothing mapped in the way, 10 x 10 m round the start


def inputs(bearing=0.0, range_m=5.0):
    return {
        "locker/subject": {
            "locked": True,
            "marker_visible": True,
            "bearing": bearing,
            "range_m": range_m,
        },
        "decider/verdict": {"left": -100.0, "right": -120.0, "verdict": "left"},
        "ultrasonic/ranges": {
            "ranges_m": np.full(8, np.nan),
            "bearings": np.arange(8) * (np.pi / 4),
        },
        "state/turntable": {"angle": 0.0, "rate": 0.0},
        "state/odometry": {"x": 0.0, "y": 0.0, "yaw": 0.0, "v": 0.0, "w": 0.0},
        "mapper/grid": FREE_GRID,
    }


def test_the_logic_ramps_its_approach_from_rest():
    # 5 m away: the approach asks v_max 0.3 m/s; from rest it gets 0.05, 0.10, ... 0.30
    logic = Logic()
    got = [logic.step(inputs(), 10.0 + 0.1 * k)["cmd/drive"]["v"] for k in range(8)]
    assert got == pytest.approx([0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.3, 0.3])


def test_a_non_finite_internal_value_is_a_stop_logged_and_counted(monkeypatch):
    logic = Logic()
    for k in range(3):
        logic.step(inputs(), 10.0 + 0.1 * k)
    monkeypatch.setattr(logic, "apply_safety", lambda ctx, inputs: setattr(ctx, "v", math.nan))
    out = logic.step(inputs(), 10.3)
    assert out["cmd/drive"] == {"v": 0.0, "w": 0.0}
    assert out["statemachine/state"]["safety"] == "non-finite cmd/drive.v: stop"
    assert logic.counters["nonfinite_command"] == 1


# ---------------------------------------------------------------- implausible inputs


def test_a_head_angle_and_bearing_of_1e308_are_refused_not_raised():
    """The fuzz's (seed 2212) ValueError: angle 1e308 + bearing 1e308 = inf, math.cos(inf)
    raised in subject_world, so no command left that tick. Both are refused instead: the
    base stops as for a stale input, the reason names the fields, and it is counted."""
    logic = Logic()
    for k in range(3):
        logic.step(inputs(), 10.0 + 0.1 * k)
    hostile = inputs(bearing=1e308)
    hostile["state/turntable"] = {"angle": 1e308, "rate": 0.0}
    out = logic.step(hostile, 10.3)
    assert out["cmd/drive"] == {"v": 0.0, "w": 0.0}
    safety = out["statemachine/state"]["safety"]
    assert safety == (
        "refused locker/subject: bearing 1e+308 outside [-3.14159, 3.14159]; "
        "refused state/turntable: angle 1e+308 outside [-6.28319, 6.28319]"
    )
    assert logic.counters["refused_input"] == 2
    assert math.isfinite(out["cmd/turntable"]["angle"])
    # the next plausible inputs drive again, ramping from the stop
    assert logic.step(inputs(), 10.4)["cmd/drive"]["v"] == pytest.approx(0.05)


@pytest.mark.parametrize(
    ("topic", "field", "value", "reason"),
    [
        ("state/odometry", "yaw", 1e308, "yaw 1e+308 outside [-1e+06, 1e+06]"),
        ("state/odometry", "x", -2e6, "x -2e+06 outside [-1e+06, 1e+06]"),
        ("locker/subject", "range_m", -1.0, "range_m -1 outside [0, 100]"),
        ("locker/subject", "range_m", 1e300, "range_m 1e+300 outside [0, 100]"),
    ],
)
def test_each_bound_refuses_its_field(topic, field, value, reason):
    """Refused is missing: the odometry is needed while she is unseen (dead reckoning)."""
    logic = Logic()
    hostile = inputs()
    if topic == "state/odometry":
        hostile["locker/subject"] = {"locked": False, "marker_visible": False, "bearing": None}
    hostile[topic] = {**hostile[topic], field: value}
    out = logic.step(hostile, 10.0)
    assert out["statemachine/state"]["safety"] == f"refused {topic}: {reason}"
    assert out["cmd/drive"] == {"v": 0.0, "w": 0.0}
    assert logic.counters["refused_input"] == 1


def test_a_suspect_body_no_camera_can_see_refuses_the_subject_message():
    """The search places a suspect by the same sums as her (pose + head + bearing)."""
    logic = Logic()
    hostile = inputs()
    hostile["locker/subject"] = {
        **hostile["locker/subject"],
        "suspects": [
            {"id": 1, "bearing": 0.1, "range_m": 2.0},
            {"id": 2, "bearing": 1e308, "range_m": 2.0},
        ],
    }
    out = logic.step(hostile, 10.0)
    assert out["statemachine/state"]["safety"] == (
        "refused locker/subject: suspects[1].bearing 1e+308 outside [-3.14159, 3.14159]"
    )
    assert out["cmd/drive"] == {"v": 0.0, "w": 0.0}
    assert logic.counters["refused_input"] == 1
    assert logic.mem.explore.suspects == []


def test_an_implausible_grid_is_dropped_like_a_missing_one():
    """A grid is not needed to move (the ring's stop holds): a refused one is no map stop,
    never a raise; a grid at a plausible place still stops the base."""
    from services.common import plausible

    p = Logic().p
    grid = {
        "origin": [-1e308, 0.0],
        "resolution": 0.05,
        "width": 2,
        "height": 1,
        "robot": [0.0, 0.0, 0.0],
        "cells": np.full((1, 2), 254, np.uint8),
    }
    assert plausible.grid_problem(grid, p) == "origin[0] -1e+308 outside [-1e+06, 1e+06]"
    near = {**grid, "origin": [0.2, -0.025]}  # two lethal cells 0.2-0.3 m ahead
    assert plausible.grid_problem({**near, "resolution": 50.0}, p).startswith("resolution 50")
    assert plausible.grid_problem(near, p) is None
    # refused, the grid is missing, and without a grid the base does not move; a plausible
    # one with two lethal cells ahead stops it by the map
    for g, reason in ((grid, "refused mapper/grid"), (near, "map: occupied")):
        logic = Logic()
        got = [logic.step({**inputs(), "mapper/grid": g}, 10.0 + 0.1 * k) for k in range(3)]
        safety = got[-1]["statemachine/state"]["safety"] or ""
        assert reason in safety, safety
        assert got[-1]["cmd/drive"]["v"] == 0.0
        assert logic.counters["refused_input"] == (3 if g is grid else 0)


def test_a_planned_path_beyond_any_pose_is_refused_not_followed():
    from services.common import plausible

    p = Logic().p
    far = {"path": np.array([[0.0, 0.0], [1e300, 0.5]])}
    assert plausible.path_problem(far, p).startswith("path 1e+300 outside")
    assert plausible.path_problem({"path": np.zeros((0, 2))}, p) is None
    assert plausible.path_problem({"path": np.array([[0.0, 0.0], [2.0, 0.5]])}, p) is None
