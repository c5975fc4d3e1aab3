"""Pure pursuit along the planned path (services/statemachine/pursuit.py), numbers by hand."""

import math

import numpy as np
import pytest

from services.common.params import load_params
from services.statemachine import footprint, pursuit

P = load_params("statemachine")
STRAIGHT = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])


def grid_with(*lethal_xy, origin=(-5.0, -5.0), res=0.05, size=200):
    cells = np.zeros((size, size), dtype=np.uint8)
    for x, y in lethal_xy:
        i, j = int((x - origin[0]) // res), int((y - origin[1]) // res)
        cells[j, i] = footprint.LETHAL
    return {"origin": list(origin), "resolution": res, "cells": cells, "robot": [0.0, 0.0, 0.0]}


def test_as_path_refuses_what_is_not_k_by_2_and_finite():
    assert pursuit.as_path(None).shape == (0, 2)
    assert pursuit.as_path(np.zeros((0, 2))).shape == (0, 2)
    assert pursuit.as_path([[0.0, math.nan]]).shape == (0, 2)
    assert pursuit.as_path([1.0, 2.0]).shape == (0, 2)
    assert pursuit.as_path([[1, 2], [3, 4]]).dtype == float


def test_closest_point_projects_on_the_nearest_segment():
    # (1.5, 0.3) lies over the middle of the second segment
    assert pursuit.closest_point(STRAIGHT, (1.5, 0.3)) == (1, 0.5)
    # before the start: the start itself
    assert pursuit.closest_point(STRAIGHT, (-1.0, 0.2)) == (0, 0.0)
    # one waypoint: that waypoint
    assert pursuit.closest_point(np.array([[3.0, 1.0]]), (0.0, 0.0)) == (0, 0.0)


def test_a_path_begun_behind_the_robot_is_joined_where_the_robot_is():
    # planned a tick ago from (-0.5, 0): the robot is now at (0.2, 0.1)
    path = np.array([[-0.5, 0.0], [0.0, 0.0], [1.0, 0.0]])
    k, s = pursuit.closest_point(path, (0.2, 0.1))
    assert (k, s) == (1, pytest.approx(0.2))
    # the lookahead point is ahead, never back on the first waypoints:
    # (x - 0.2)^2 + 0.1^2 = 0.5^2 -> x = 0.2 + sqrt(0.24) = 0.6899
    point = pursuit.lookahead_point(path, (0.2, 0.1), 0.5)
    assert point == pytest.approx([0.2 + math.sqrt(0.24), 0.0])


def test_lookahead_point_on_a_straight_path():
    assert pursuit.lookahead_point(STRAIGHT, (0.0, 0.0), 0.5) == pytest.approx([0.5, 0.0])
    # 0.4 m off the path: the circle of 0.5 m meets it 0.3 m on from the foot (3-4-5)
    assert pursuit.lookahead_point(STRAIGHT, (0.3, 0.4), 0.5) == pytest.approx([0.6, 0.0])
    # farther off than the lookahead: back to the nearest point
    assert pursuit.lookahead_point(STRAIGHT, (1.0, 1.0), 0.5) == pytest.approx([1.0, 0.0])
    # the rest nearer than the lookahead: the end
    assert pursuit.lookahead_point(STRAIGHT, (1.8, 0.0), 0.5) == pytest.approx([2.0, 0.0])


def test_lookahead_point_round_a_corner():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    # from (0.8, 0): 0.2^2 + y^2 = 0.5^2 -> y = sqrt(0.21)
    got = pursuit.lookahead_point(path, (0.8, 0.0), 0.5)
    assert got == pytest.approx([1.0, math.sqrt(0.21)])


def test_curvature_of_the_arc_through_a_point():
    # (1, 1) from the origin facing +x: 2 * 1 / 2 = 1 (left)
    assert pursuit.curvature_to((0.0, 0.0, 0.0), (1.0, 1.0)) == pytest.approx(1.0)
    # facing +y the same point is on the right
    assert pursuit.curvature_to((0.0, 0.0, math.pi / 2), (1.0, 1.0)) == pytest.approx(-1.0)
    assert pursuit.curvature_to((0.0, 0.0, 0.0), (2.0, 0.0)) == 0.0


def test_speed_falls_with_the_radius_and_near_a_front_echo():
    assert pursuit.regulated_speed(0.0, math.inf, P) == P["path_v"]
    # radius 0.4 m < 0.6 m: 0.3 * 0.4 / 0.6 = 0.2 m/s
    assert pursuit.regulated_speed(2.5, math.inf, P) == pytest.approx(0.2)
    # front echo 0.4 m: 0.8 * (0.4 - 0.15) = 0.2 m/s
    assert pursuit.regulated_speed(0.0, 0.4, P) == pytest.approx(0.2)


def test_arc_command_turns_in_place_toward_a_point_far_off_the_axis():
    v, w = pursuit.arc_command((0.0, 0.0, 0.0), (0.0, 1.0), math.inf, P)  # 90 deg left
    assert (v, w) == (0.0, P["w_max"])  # 1.5 * pi/2 clipped to 0.8
    v, w = pursuit.arc_command((0.0, 0.0, 0.0), (1.0, 1.0), math.inf, P)  # 45 deg: on the arc
    # k = 1, radius 1 m >= 0.6 m: full speed, w = v * k
    assert (v, w) == pytest.approx((0.3, 0.3))


def test_arc_command_keeps_the_arc_at_the_turn_rate_limit():
    fast = {**P, "path_v": 2.0, "v_max": 2.0, "path_min_radius_m": 0.0}
    v, w = pursuit.arc_command((0.0, 0.0, 0.0), (1.0, 1.0), math.inf, fast)
    assert (v, w) == pytest.approx((0.8, 0.8))  # k = 1: v = w_max / k


def test_follow_drives_the_arc_when_nothing_lethal_is_in_its_sweep():
    cmd = pursuit.follow((0.0, 0.0, 0.0), STRAIGHT, math.inf, grid_with((0.0, 2.0)), P)
    assert (cmd.v, cmd.w, cmd.point, cmd.note) == (0.3, 0.0, (0.5, 0.0), "")


def test_follow_never_drives_into_a_lethal_cell_on_the_path():
    # a lethal cell 0.275 m ahead on the path: 0.3 m/s (or 0.15 m/s) for 0.5 s sweeps the
    # 0.25 m disc to 0.40 (0.325) m; the nearer points are on the same straight line: turn in
    # place onto the path's direction (0: none)
    cmd = pursuit.follow((0.0, 0.0, 0.0), STRAIGHT, math.inf, grid_with((0.275, 0.0)), P)
    assert (cmd.v, cmd.w) == (0.0, 0.0)
    assert cmd.note == "turn in place: every arc met a lethal cell"


def test_follow_falls_back_to_a_slower_arc():
    # 0.3 m right of the path: lookahead 0.5 -> (0.4, 0), k = 2 * 0.3 / 0.25 = 2.4, radius
    # 0.417 m: v = 0.3 * 0.417 / 0.6 = 0.208, w = 0.5; its sweep ends near (0.10, -0.29),
    # 0.22 m from the cell centred at (0.325, -0.275), which is 0.33 m from the body now
    # (the body's disc alone, no margin: the margin's own tests are in test_statemachine_footprint)
    p = {**P, "map_margin_m": 0.0}
    pose, grid = (0.0, -0.3, 0.0), grid_with((0.33, -0.28))
    v, w = pursuit.arc_command(pose, (0.4, 0.0), math.inf, p)
    assert (v, w) == pytest.approx((0.3 * (1 / 2.4) / 0.6, 0.5))
    assert pursuit.sweep_hits(grid, pose, v, w, p)
    # the same arc at half the speed sweeps 0.052 m: it ends near (0.052, -0.3), 0.274 m
    # from that cell centre, beyond the 0.25 m disc
    cmd = pursuit.follow(pose, STRAIGHT, math.inf, grid, p)
    assert (cmd.v, cmd.w, *cmd.point) == pytest.approx((v / 2, w / 2, 0.4, 0.0))
    assert cmd.note == "a nearer or slower arc"


def test_follow_commands_never_sweep_into_a_known_lethal_cell():
    rng = np.random.default_rng(7)
    for _ in range(60):
        lethal = [tuple(rng.uniform(-1.0, 1.5, 2)) for _ in range(30)]
        grid = grid_with(*lethal)
        pose = (*rng.uniform(-0.5, 0.5, 2), rng.uniform(-math.pi, math.pi))
        path = np.cumsum(rng.uniform(-0.2, 0.3, (12, 2)), axis=0) + pose[:2]
        cmd = pursuit.follow(pose, path, math.inf, grid, P)
        assert not pursuit.sweep_hits(grid, pose, cmd.v, cmd.w, P)
        assert math.isfinite(cmd.v) and abs(cmd.w) <= P["w_max"] and 0.0 <= cmd.v <= P["path_v"]


def test_a_refused_arc_turns_onto_the_path_not_toward_the_block():
    # heading 0.3 rad toward a block on the right of a path that runs along +x; every arc
    # would sweep into it: turn in place to the path's direction (0.3 rad right)
    pose, grid = (0.0, 0.0, 0.3), grid_with((0.225, 0.125))
    cmd = pursuit.follow(pose, STRAIGHT + [0.0, 0.0], math.inf, grid, P)
    assert pursuit.tangent_bearing(pose, STRAIGHT) == pytest.approx(-0.3)
    assert (cmd.v, cmd.w) == (0.0, pytest.approx(-0.45))  # 1.5 * 0.3
    assert cmd.note == "turn in place: every arc met a lethal cell"


def test_beside_a_jamb_an_arc_of_the_fan_turns_away_from_it():
    # a door's jamb 0.30 m off, 66 deg to the left (the cell centred at (0.125, 0.275)): the
    # straight arcs along the path pass 0.275 m from it, inside the 0.25 m disc and its
    # 0.04 m margin; aligned with the path already, the turn in place turns nothing
    pose, grid = (0.0, 0.0, 0.0), grid_with((0.125, 0.3))
    held = pursuit.follow(pose, STRAIGHT, math.inf, grid, {**P, "path_fan": 0})
    assert (held.v, held.w) == (0.0, 0.0) and held.note.startswith("turn in place")
    cmd = pursuit.follow(pose, STRAIGHT, math.inf, grid, P)
    assert cmd.note == "an arc of the fan" and cmd.point == (0.5, 0.0)
    assert cmd.v == 0.15 and cmd.w < 0.0  # half speed, turning away from the jamb
    assert not pursuit.sweep_hits(grid, pose, cmd.v, cmd.w, P)
    end = footprint.arc_poses(pose, cmd.v, cmd.w, P["map_horizon_s"], 0.05)[-1]
    assert math.dist(end, (0.5, 0.0)) < 0.5 - P["path_fan_gain_m"]  # nearer the point


def test_the_fan_drives_only_toward_the_lookahead_point():
    # every arc that comes nearer the point (0.5 m ahead) meets the cell 0.275 m ahead; the
    # arcs that miss it turn off the way: none is taken, the body turns in place
    cmd = pursuit.follow((0.0, 0.0, 0.0), STRAIGHT, math.inf, grid_with((0.275, 0.0)), P)
    assert (cmd.v, cmd.w) == (0.0, 0.0) and cmd.note.startswith("turn in place")


def test_path_end_distance():
    assert pursuit.path_end_distance((1.0, 1.0, 0.0), STRAIGHT) == pytest.approx(math.sqrt(2))
    assert pursuit.path_end_distance((0.0, 0.0, 0.0), np.zeros((0, 2))) == math.inf


def test_a_turn_in_place_keeps_its_direction_while_the_point_is_behind():
    behind_left = math.pi - 0.1  # 174 deg: within 45 deg of straight behind
    assert pursuit.rotate_rate(behind_left, 0, P) == P["w_max"]  # the short way: left
    assert pursuit.rotate_rate(behind_left, -1, P) == -P["w_max"]  # on to the right
    # 115 deg left is not behind: the short way whatever the last turn
    assert pursuit.rotate_rate(2.0, -1, P) == P["w_max"]
    v, w = pursuit.arc_command((0.0, 0.0, 0.0), (-1.0, 0.05), math.inf, P, turn_dir=-1)
    assert (v, w) == (0.0, -P["w_max"])
