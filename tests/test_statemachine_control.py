"""The plain control laws and ring geometry of the state machine, with hand-checked numbers."""

import math

import numpy as np
import pytest

from services.common.params import load_params
from services.statemachine import control, sensing

P = load_params("statemachine")
NAN = math.nan
RING = np.arange(8) * (np.pi / 4)
CLEAR_RING = [NAN] * 8


def test_wrap_folds_into_minus_pi_to_pi():
    assert sensing.wrap(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert sensing.wrap(-3 * math.pi / 2) == pytest.approx(math.pi / 2)
    assert sensing.wrap(0.3) == pytest.approx(0.3)


def test_sensor_indices_on_the_ring():
    assert sensing.front_indices() == (7, 0, 1)
    assert sensing.back_indices() == (3, 4, 5)
    assert (sensing.side_index(1), sensing.side_index(-1)) == (2, 6)
    assert (sensing.diagonal_index(1), sensing.diagonal_index(-1)) == (1, 7)


def test_sensors_near_a_direction():
    # 30 deg left: sensor 0 (30 deg off) and 1 (15 deg off) within 35 deg; 1 alone within 20
    assert sensing.sensors_near(RING, math.radians(30), math.radians(35)) == [0, 1]
    assert sensing.sensors_near(RING, math.radians(30), math.radians(20)) == [1]
    # none within 5 deg of 22.5 deg: the nearest (0, 22.5 deg off; ties go to the first)
    assert sensing.sensors_near(RING, math.radians(22.5), math.radians(5)) == [0]
    # behind: -180 deg is sensor 4
    assert sensing.sensors_near(RING, -math.pi, 0.1) == [4]


def test_an_echo_beside_the_line_to_her_is_in_the_corridor():
    # she is at -54 deg; the right sensor (-90 deg) echoes 0.24 m off a 0.25 m ring: the
    # echo sits 0.49 m from the centre, 36 deg off her line: 0.396 m along it, 0.288 m beside
    side = [NAN, NAN, NAN, NAN, NAN, NAN, 0.24, NAN]
    her = math.radians(-54)
    assert sensing.echo_in_corridor(side, RING, her, 1.2, 0.35, 0.25)
    assert not sensing.echo_in_corridor(side, RING, her, 1.2, 0.28, 0.25)  # narrower strip
    assert not sensing.echo_in_corridor(side, RING, her, 0.39, 0.35, 0.25)  # shorter strip
    # the same echo with her at +54 deg is 144 deg off her line: behind, never in the way
    assert not sensing.echo_in_corridor(side, RING, -her, 1.2, 0.35, 0.25)
    # straight ahead, 1.0 m off the ring is 1.25 m along: beyond a 1.2 m strip, inside 1.3
    ahead = [1.0, NAN, NAN, NAN, NAN, NAN, NAN, NAN]
    assert not sensing.echo_in_corridor(ahead, RING, 0.0, 1.2, 0.35, 0.25)
    assert sensing.echo_in_corridor(ahead, RING, 0.0, 1.3, 0.35, 0.25)
    assert not sensing.echo_in_corridor(CLEAR_RING, RING, 0.0, 5.0, 1.0, 0.25)


def test_echo_and_nearest_treat_no_echo_as_infinite():
    ranges = [NAN, 1.0, 2.0, NAN, NAN, NAN, NAN, 0.5]
    assert sensing.echo(ranges, 0) == math.inf and sensing.echo(ranges, -1) == 0.5
    assert sensing.nearest_in(ranges, (7, 0, 1)) == 0.5
    assert sensing.nearest_in(ranges, (3, 4)) == math.inf


def test_subject_position_and_polar_round_trip():
    # robot at (1, 2) facing +y; head 90 deg left, bearing 0: she is along -x, 3 m away
    xy = sensing.subject_world((1.0, 2.0, math.pi / 2), math.pi / 2, 0.0, 3.0)
    assert xy == pytest.approx((-2.0, 2.0))
    dist, bearing = sensing.polar_from((1.0, 2.0, math.pi / 2), xy)
    assert dist == pytest.approx(3.0) and bearing == pytest.approx(math.pi / 2)


def test_way_clear_threshold_shrinks_to_her_range():
    assert sensing.way_clear_threshold(1.2, 5.0, 0.6) == 1.2
    assert sensing.way_clear_threshold(1.2, 1.5, 0.6) == pytest.approx(0.9)
    assert sensing.way_clear_threshold(1.2, 0.4, 0.6) == 0.0


def test_head_command():
    target, rate = control.head_command(0.5, 0.1, 0.0, P)
    assert target == pytest.approx(0.6) and rate == pytest.approx(0.4)  # 4 /s * 0.1 rad
    # a turning body adds its rate: 0.4 + 0.5
    assert control.head_command(0.5, 0.1, -0.5, P)[1] == pytest.approx(0.9)
    # no error: the floor rate; beyond the limit: clipped
    assert control.head_command(0.0, 0.0, 0.0, P)[1] == P["head_rate_min"]
    assert control.head_command(2.9, 0.3, 0.0, P)[0] == P["head_limit_rad"]


def test_scan_command_turns_the_body_only_at_the_limit():
    assert control.scan_command(0.0, 1, P) == (P["head_limit_rad"], P["scan_rate"], 0.0)
    at = P["head_limit_rad"] - 0.01
    assert control.scan_command(at, 1, P)[2] == P["scan_body_w"]
    assert control.scan_command(-at, -1, P)[2] == -P["scan_body_w"]


def test_approach_speed_profile():
    # 0.5 /s * (range - 2.5 m), at least 0.05 m/s outside 2.2-2.8 m, at most 0.3 m/s
    assert control.approach_speed(2.5, P) == 0.0
    assert control.approach_speed(2.8, P) == 0.0
    assert control.approach_speed(2.9, P) == pytest.approx(0.2)
    assert control.approach_speed(2.82, P) == pytest.approx(0.16)
    assert control.approach_speed(6.0, P) == pytest.approx(0.3)
    assert control.approach_speed(2.1, P) == pytest.approx(-0.2)
    assert control.approach_speed(0.5, P) == pytest.approx(-0.3)
    low = dict(P, approach_gain=0.1)  # 0.1 * 0.3 = 0.03 < v_min
    assert control.approach_speed(2.8 + 0.01, low) == pytest.approx(0.05)


def test_obstacle_cap_and_alignment():
    assert control.obstacle_speed_cap(0.15, P) == 0.0
    assert control.obstacle_speed_cap(0.4, P) == pytest.approx(0.2)  # 0.8 * 0.25
    assert control.obstacle_speed_cap(5.0, P) == P["v_max"]
    assert control.obstacle_speed_cap(5.0, P, 0.4) == 0.4  # another top speed
    assert control.obstacle_speed_cap(0.4, P, 0.4) == pytest.approx(0.2)  # the same ramp
    assert control.alignment_factor(0.0, P) == 1.0
    assert control.alignment_factor(math.radians(29), P) == pytest.approx(
        math.cos(math.radians(29))
    )
    assert control.alignment_factor(math.radians(31), P) == 0.0


def test_turn_rate_is_proportional_and_limited():
    assert control.turn_rate(0.2, P) == pytest.approx(0.3)
    assert control.turn_rate(-2.0, P) == -P["w_max"]


def test_wall_follow():
    # wall on the right (side -1) at the set distance (0.35 m): straight on
    ranges = [NAN] * 8
    ranges[6] = 0.35
    assert control.wall_follow(ranges, -1, P) == (P["wall_v"], pytest.approx(0.0))
    # 0.15 m too far: turn toward it (right, w < 0): 2 rad/s/m * 0.15 m = 0.3 rad/s
    ranges[6] = 0.5
    assert control.wall_follow(ranges, -1, P)[1] == pytest.approx(-0.3)
    # the diagonal sees it nearer than the side: 0.4 m * 0.7071 = 0.283 m, 0.067 m too near
    ranges[7] = 0.4
    assert control.wall_follow(ranges, -1, P)[1] == pytest.approx(2.0 * (0.35 - 0.4 * 0.7071))
    # wall lost: curve toward it on a 0.5 m radius (0.15 / 0.5 = 0.3 rad/s)
    lost = [NAN] * 8
    assert control.wall_follow(lost, -1, P) == (P["wall_v"], pytest.approx(-0.3))
    # front blocked: turn away in place
    lost[0] = 0.3
    assert control.wall_follow(lost, -1, P) == (0.0, P["maneuver_w"])


def test_goto_command_turns_first_then_drives():
    assert control.goto_command(2.0, 0.0, P) == (P["maneuver_v"], 0.0)
    v, w = control.goto_command(2.0, 1.0, P)
    assert v == 0.0 and w == P["w_max"]
    assert control.goto_command(0.1, 0.0, P)[0] == pytest.approx(0.1)


def test_a_forward_turn_is_dropped_toward_a_side_that_reads_near():
    """The right sensor (index 6 of 8, -90 deg) reads 0.12 m, under stop_m 0.15: driving on,
    a turn right is dropped, a turn left kept; turning in place (v 0) and backing off are
    kept either way, and at 0.2 m the turn right is kept; no echo (nan) is far."""
    ranges = [3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 0.12, 3.0]
    assert control.spare_flank(0.3, -0.5, ranges, 0.15) == 0.0
    assert control.spare_flank(0.3, 0.5, ranges, 0.15) == 0.5
    assert control.spare_flank(0.0, -0.5, ranges, 0.15) == -0.5
    assert control.spare_flank(-0.1, -0.5, ranges, 0.15) == -0.5
    ranges[6] = 0.2
    assert control.spare_flank(0.3, -0.5, ranges, 0.15) == -0.5
    ranges[6] = math.nan
    assert control.spare_flank(0.3, -0.5, ranges, 0.15) == -0.5
