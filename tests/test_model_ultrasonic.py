"""ultrasonic: perimeter array aligned to the head (eq 15), trim (eq 16), repulsion (eq 17)."""

import math

import numpy as np
import pytest

from services.ultrasonic.logic import (
    Logic,
    cell_bearings,
    nearest_sensor,
    perimeter_array,
    perimeter_repulsion,
    ranges_to_m,
    sensor_bearings,
    trim_mask,
    trim_perimeter,
)

HFOV = math.radians(70.6)
F = 256 / math.tan(HFOV / 2)  # depth focal length, px: 361.35
RAW = [500, 1000, 1500, 2000, 2500, 3000, 3500, 0]  # sensor 7 (right front) has no echo


def step(ranges_mm, head_deg, **params):
    inputs = {
        "ultrasonic/raw": {"ranges_mm": ranges_mm, "board_ms": 0},
        "state/turntable": {"angle": math.radians(head_deg), "rate": 0.0},
    }
    return Logic(params).step(inputs, 0.0)["ultrasonic/ranges"]


def test_sensor_bearings_every_45_degrees_plus_left():
    assert np.degrees(sensor_bearings(8)).tolist() == pytest.approx(
        [0, 45, 90, 135, -180, -135, -90, -45]
    )


def test_ranges_to_m_with_nan_for_no_echo():
    out = ranges_to_m([0, 1500])
    assert math.isnan(out[0]) and out[1] == 1.5


def test_cell_bearings_follow_the_pinhole_left_positive():
    phi = cell_bearings(2, 512, HFOV)
    # centres u = 128 and 384: bearing atan(+-128 / f)
    assert phi.tolist() == pytest.approx([math.atan(128 / F), -math.atan(128 / F)])
    assert cell_bearings(512, 512, HFOV)[0] == pytest.approx(math.atan(255.5 / F))


def test_nearest_sensor_sectors_are_45_degrees_wide():
    degrees = np.radians([17, 23, -23, 180, 200, 203, 360])
    assert nearest_sensor(degrees, 8).tolist() == [0, 1, 7, 4, 4, 5, 0]


def test_perimeter_array_turns_with_the_head_and_the_offset():
    ranges = ranges_to_m(RAW)
    phi = np.array([0.0])
    assert perimeter_array(ranges, phi, 0.0, 0.0, 4.0).tolist() == [0.5]
    assert perimeter_array(ranges, phi, math.radians(90), 0.0, 4.0).tolist() == [1.5]
    assert perimeter_array(ranges, phi, 0.0, math.radians(45), 4.0).tolist() == [1.0]
    # sensor 7 has no echo: the cell reads the max range
    assert perimeter_array(ranges, phi, math.radians(-45), 0.0, 4.0).tolist() == [4.0]


def test_head_straight_ahead_uses_front_and_both_diagonals():
    out = step(RAW, 0.0)
    cells = out["perimeter_m"]
    # |phi| < 22.5 deg -> sensor 0; the edges take sensor 1 (left) and sensor 7 (right)
    assert cells[256] == 0.5 and cells[0] == 1.0 and cells[511] == 4.0
    edge = 256 + F * math.tan(math.radians(22.5))  # column where sensor 7 starts: 405.7
    assert np.count_nonzero(cells == 4.0) == 512 - math.ceil(edge - 0.5)
    assert not np.isnan(cells).any()


def test_head_turned_past_the_ring_sensors_drops_the_right_edge():
    out = step(RAW, 100.0)
    cells = out["perimeter_m"]
    # body bearing phi + 100 deg < 67.5 -> sensor 1 (45 deg body = -55 deg head frame, beyond
    # the right edge -35.3): cells with phi < -32.5 deg, i.e. centre u > 256 + f tan 32.5
    first = math.ceil(256 + F * math.tan(math.radians(32.5)) - 0.5)
    assert first == 486
    assert np.isnan(cells[first:]).all() and not np.isnan(cells[:first]).any()
    assert (out["repulsion"][first:] == 0).all()
    # sensor 3 (135 deg body = +35 deg head frame) is inside the view: kept
    assert cells[0] == 2.0


def test_head_turned_right_mirrors_the_trim():
    cells = step(RAW, -100.0)["perimeter_m"]
    assert np.isnan(cells[:26]).all() and not np.isnan(cells[26:]).any()


def test_small_head_turn_keeps_every_cell_and_40_degrees_drops_the_front_sensor():
    assert not np.isnan(step(RAW, 30.0)["perimeter_m"]).any()
    assert not np.isnan(step(RAW, 1.0)["perimeter_m"]).any()  # inside the deadband
    cells = step(RAW, 40.0)["perimeter_m"]
    # sensor 0 sits at -40 deg in the head frame (beyond -35.3) and covers phi < -17.5 deg
    first = math.ceil(256 + F * math.tan(math.radians(17.5)) - 0.5)
    assert first == 370
    assert np.isnan(cells[first:]).all() and not np.isnan(cells[:first]).any()


def test_trim_mask_and_trim_perimeter():
    phi = np.radians([30.0, -30.0])
    drop = trim_mask(phi, math.radians(40), 0.0, HFOV, 8, math.radians(2))
    assert drop.tolist() == [False, True]
    out = trim_perimeter(np.array([1.0, 2.0]), drop)
    assert out[0] == 1.0 and math.isnan(out[1])


def test_perimeter_repulsion_is_minus_r_min_squared_over_r_squared():
    force = perimeter_repulsion(np.array([0.2, 0.4, np.nan, 0.1, 4.0]), 0.2)
    assert force.tolist() == pytest.approx([-1.0, -0.25, 0.0, -1.0, -0.0025])


def test_body_fields_and_missing_turntable_keeps_the_last_angle():
    logic = Logic()
    raw = {"ranges_mm": RAW, "board_ms": 5}
    first = logic.step({"ultrasonic/raw": raw, "state/turntable": {"angle": 0.5, "rate": 0}}, 0)
    second = logic.step({"ultrasonic/raw": raw, "state/turntable": None}, 0.1)
    assert second["ultrasonic/ranges"]["head_angle"] == 0.5
    body = first["ultrasonic/ranges"]
    assert body["ranges_m"].shape == (8,) and math.isnan(body["ranges_m"][7])
    assert body["bearings"].shape == (8,) and body["perimeter_m"].shape == (512,)
    assert logic.step({"ultrasonic/raw": None, "state/turntable": None}, 0.2) == {}
