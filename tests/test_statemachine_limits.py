"""The last stage (services/statemachine/limits.py): numbers checked by hand."""

import math

import numpy as np
import pytest

from services.statemachine import limits
from services.statemachine.limits import Sent
from services.statemachine.logic import Logic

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
