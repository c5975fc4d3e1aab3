"""Map mode's planner (services/decider/planner.py) and the decider's map verdict, on small
grids whose answers can be checked by hand."""

import math
from dataclasses import replace

import numpy as np
import pytest

from services.decider import planner as P
from services.decider.logic import (
    HIDDEN_NOTE,
    Force,
    Logic,
    Sighting,
    blocked_views_after,
    choose_side,
    force_after,
    held_after,
    her_position,
    sighting_after,
)

pytestmark = pytest.mark.unit

RES = 0.1
ORIGIN = (0.0, 0.0)


def test_coarsen_blocks_lethal_wins_unknown_only_when_all():
    cells = np.array(
        [
            [0, 254, 255, 255],
            [0, 0, 255, 255],
            [100, 0, 255, 0],
            [0, 0, 255, 255],
        ],
        np.uint8,
    )
    occupied, unknown, cost = P.coarsen(cells, 2)
    assert occupied.tolist() == [[True, False], [False, False]]
    assert unknown.tolist() == [[False, True], [False, False]]
    assert cost[1, 0] == pytest.approx(100 / 253) and cost[1, 1] == 0.0


def test_inflate_one_obstacle_cell_by_hand():
    occupied = np.zeros((9, 9), bool)
    occupied[4, 4] = True
    infl = P.inflate(occupied, RES, radius_m=0.25, margin_m=0.2, scaling=10.0)
    # lethal: centre distance < 0.25 + 0.05 = 0.30 m
    for di, dj in [(0, 0), (1, 0), (2, 0), (1, 1), (2, 1), (2, 2)]:  # 0 .. 0.283 m
        assert math.isinf(infl[4 + dj, 4 + di])
    # (3, 0): 0.30 m, the lethal edge: cost exp(0) = 1; (4, 0): 0.40 m: exp(-10 * 0.1)
    assert infl[4, 7] == pytest.approx(1.0)
    assert infl[4, 8] == pytest.approx(math.exp(-1.0))
    assert infl[0, 0] == 0.0  # 0.566 m: beyond 0.30 + 0.2


def test_obstacle_distance_is_exact_and_the_same_from_either_float32_rounding():
    occupied = np.zeros((8, 8), bool)
    occupied[0, 0] = True
    d = P.obstacle_distance(occupied, 0.1)
    assert d[5, 5] == math.sqrt(50) * 0.1 and d[0, 3] == 3 * 0.1 and d[0, 0] == 0.0
    # OpenCV gave both of these for one cell of one grid: the exact distance is one number
    two = P.exact_cell_distance(np.array([7.071068, 7.0710683], np.float32))
    assert two[0] == two[1] == math.sqrt(50)


def test_inflate_without_obstacles_is_all_free():
    assert not P.inflate(np.zeros((3, 3), bool), RES, 0.25, 0.2, 3.0).any()


def test_line_of_sight_on_grid_by_hand():
    blocked = np.zeros((10, 10), bool)
    blocked[5, 5] = True  # the cell covering x, y in [0.5, 0.6)
    pts = [[0.05, 0.55], [0.55, 0.05], [0.05, 0.95]]
    seen = P.line_of_sight_on_grid(blocked, ORIGIN, RES, pts, (0.95, 0.55))
    assert seen.tolist() == [False, True, True]
    # the blocked cell within the skipped end: seen
    assert P.line_of_sight_on_grid(blocked, ORIGIN, RES, [[0.05, 0.55]], (0.6, 0.55), 0.2)[0]


def test_goal_cells_ring_and_shadow():
    # her at (2.05, 2.05); a wall cell column at x in [1.5, 1.6), y 1.5 .. 2.6 hides the west
    occupied = np.zeros((41, 41), bool)
    occupied[15:26, 15] = True
    lethal = np.zeros_like(occupied)
    her = (2.05, 2.05)
    goals = P.goal_cells(occupied, lethal, ORIGIN, RES, her, (1.0, 1.5), 0.2)
    d = lambda i, j: math.hypot((i + 0.5) * RES - her[0], (j + 0.5) * RES - her[1])  # noqa: E731
    assert goals[20, 32] and d(32, 20) == pytest.approx(1.2)  # east, in the ring, seen
    assert not goals[20, 8]  # west, 1.2 m away but behind the wall
    assert not goals[20, 25]  # 0.5 m: nearer than the ring
    assert all(1.0 <= d(i, j) <= 1.5 for j, i in zip(*np.nonzero(goals), strict=True))


def test_the_sight_line_by_hand():
    line = P.sight_line(0.79, 0.9, 2.8, 0.03)
    # 1.4 m from her (half way to 2.8 m): 0.79 + 0.11 / 2 - 0.03 = 0.815; beyond 2.8 m: 0.87
    assert line(np.array([0.0, 1.4, 5.0])) == pytest.approx([0.76, 0.815, 0.87])


def test_coarse_top_is_the_highest_lethal_cell_and_unknown_height_hides_all():
    cells = np.array([[254, 254, 0, 0], [0, 0, 0, 254], [254, 0, 0, 0], [0, 0, 0, 0]], np.uint8)
    top = np.array([[60, 75, 90, 0], [0, 0, 0, 255], [61, 0, 0, 0], [0, 0, 0, 0]], np.uint8)
    got = P.coarse_top(cells, top, 2)  # the 90 of a cell not lethal is not an obstacle
    assert got.tolist() == [[0.75, math.inf], [0.61, 0.0]]
    assert P.coarse_top(cells, None, 2).tolist() == [[math.inf, math.inf], [math.inf, 0.0]]


def test_her_sight_passes_over_a_low_row_and_not_over_a_high_one():
    # her at (1.05, 2.05); a row 1.0 m east of her (x in [2.0, 2.1)) from y 0.5 to 3.6
    occupied = np.zeros((41, 41), bool)
    occupied[5:36, 20] = True
    lethal = np.zeros_like(occupied)
    her = (1.05, 2.05)
    east = (slice(None), slice(21, None))

    def goals(height):
        over = (np.where(occupied, height, 0.0), P.sight_line(0.79, 0.9, 1.5, 0.03))
        return P.goal_cells(occupied, lethal, ORIGIN, RES, her, (1.0, 1.5), 0.2, over=over)

    assert not P.goal_cells(occupied, lethal, ORIGIN, RES, her, (1.0, 1.5), 0.2)[east].any()
    assert goals(0.6)[east].any()  # a 0.6 m cabinet: she is seen over it
    assert not goals(0.9)[east].any()  # a sofa's back at 0.9 m hides her chest
    assert (
        goals(0.6).sum()
        == P.goal_cells(np.zeros_like(occupied), lethal, ORIGIN, RES, her, (1.0, 1.5), 0.2).sum()
    )


def test_plan_side_straight_and_diagonal_costs():
    cost = np.ones((5, 5))
    goals = np.zeros((5, 5), bool)
    goals[4, 4] = True
    path = P.plan_side(cost, goals, np.zeros((5, 5)), (0, 0), RES)
    assert path == [(0, 0), (1, 1), (2, 2), (3, 3), (4, 4)]  # 4 diagonals: 0.566 m
    goals[:] = False
    goals[0, 4] = True
    assert P.plan_side(cost, goals, np.zeros((5, 5)), (0, 0), RES) == [(i, 0) for i in range(5)]


def test_plan_side_goes_round_a_wall_and_costs_steer_it():
    cost = np.ones((5, 7))
    cost[0:4, 3] = np.inf  # a wall at column 3, open at the top row (j = 4)
    goals = np.zeros((5, 7), bool)
    goals[0, 6] = True
    path = P.plan_side(cost, goals, np.zeros((5, 7)), (0, 0), RES)
    assert (3, 4) in path and path[-1] == (6, 0)
    cost[4, 3] = np.inf  # shut: no path
    assert P.plan_side(cost, goals, np.zeros((5, 7)), (0, 0), RES) is None


def test_plan_side_does_not_cut_corners():
    cost = np.ones((2, 2))
    cost[0, 1] = cost[1, 0] = np.inf
    goals = np.zeros((2, 2), bool)
    goals[1, 1] = True
    assert P.plan_side(cost, goals, np.zeros((2, 2)), (0, 0), RES) is None


def test_first_blocked_skips_the_start_run():
    lethal = np.zeros((10, 10), bool)
    lethal[5, 0:2] = True  # the robot starts inside inflation
    lethal[5, 6] = True
    free = np.zeros((10, 10), bool)
    hit = P.first_blocked(lethal, free, ORIGIN, RES, (0.05, 0.55), (0.95, 0.55), 0.25)
    assert hit is not None and 0.6 <= hit[0] < 0.65
    assert P.first_blocked(free, free, ORIGIN, RES, (0.05, 0.55), (0.95, 0.55), 0.25) is None


def test_first_blocked_counts_an_occupied_cell_in_the_start_run():
    """The robot stands in a box's inflation (cells 0-4 lethal), the box itself in cells 3-4:
    the line to her over it is obstructed at the box's first cell, 0.3 m on; a mark within
    the body's radius (cell 1, 0.1 m on) is the robot's own place and counts not."""
    lethal = np.zeros((10, 10), bool)
    lethal[5, 0:5] = True
    occupied = np.zeros((10, 10), bool)
    occupied[5, 3:5] = True
    hit = P.first_blocked(lethal, occupied, ORIGIN, RES, (0.05, 0.55), (0.95, 0.55), 0.25)
    assert hit is not None and 0.3 <= hit[0] <= 0.35 + 1e-9
    occupied[5, 3:5] = False
    occupied[5, 1] = True
    assert P.first_blocked(lethal, occupied, ORIGIN, RES, (0.05, 0.55), (0.95, 0.55), 0.25) is None


def test_wall_direction_left_plan_shuts_the_right():
    # robot -> her along +x: right is -y, so the left plan's wall runs toward -y
    assert P.wall_direction((0, 0), (1, 0), "left") == pytest.approx([0.0, -1.0])
    assert P.wall_direction((0, 0), (1, 0), "right") == pytest.approx([0.0, 1.0])


def test_virtual_wall_reaches_the_edge_without_diagonal_gaps():
    wall = P.virtual_wall((10, 10), ORIGIN, RES, (0.55, 0.55), np.array([1.0, 1.0]) / math.sqrt(2))
    assert wall[5, 5] and wall[9, 9]
    for k in range(5, 9):  # each diagonal step is closed by a 4-neighbour
        assert wall[k, k + 1] or wall[k + 1, k]


def test_path_length_resample_and_simplify():
    pts = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])
    assert P.path_length(pts) == pytest.approx(7.0)
    r = P.resample(pts, 1.0)
    assert len(r) == 8 and r[-1].tolist() == [3.0, 4.0] and r[4].tolist() == [3.0, 1.0]
    lethal = np.zeros((50, 50), bool)
    line = np.array([[0.05 + 0.1 * k, 0.05] for k in range(20)])
    assert P.simplify(line, lethal, ORIGIN, RES).tolist() == [line[0].tolist(), line[-1].tolist()]
    lethal[0:10, 25] = True  # a corner: the L path keeps its bend
    bend = np.array([[0.05, 0.05], [0.05, 1.55], [3.05, 1.55], [3.05, 0.05]])
    assert len(P.simplify(bend, lethal, ORIGIN, RES)) >= 3


def test_near_band_is_the_cells_just_beyond_lethal():
    occupied = np.zeros((1, 12), bool)
    occupied[0, 0] = True
    infl = P.inflate(occupied, RES, radius_m=0.25, margin_m=0.4, scaling=3.0)
    band = P.near_band(infl, 3.0, 0.1)
    # lethal below 0.30 m (cells 0-2), the band 0.30-0.40 m (cells 3), free from cell 4 on
    assert (~np.isfinite(infl)).tolist()[0][:5] == [True, True, True, False, False]
    assert band.tolist()[0][:6] == [False, False, False, True, False, False]
    assert P.near_band(infl, 3.0, 0.0) is None


def test_roomy_sight_refuses_a_graze_but_not_leaving_or_arriving():
    lethal = np.zeros((10, 10), bool)
    band = np.zeros((10, 10), bool)
    band[5, 2:8] = True  # a row of band cells across the middle

    def clear(a, b):
        return bool(P.roomy_sight(lethal, band, ORIGIN, RES, [a], b)[0])

    assert clear([0.25, 0.55], [0.75, 0.55])  # along row 5: starts and ends in the band
    assert not clear([0.45, 0.15], [0.45, 0.95])  # across the band row: it grazes it
    assert clear([0.45, 0.55], [0.45, 0.95])  # from inside the band out: its start run is left
    lethal[8, 4] = True  # a lethal cell on the way stays a block
    assert not clear([0.45, 0.55], [0.45, 0.95])


def test_simplify_with_a_band_keeps_the_corner_wider():
    lethal = np.zeros((30, 30), bool)
    lethal[0:15, 10:12] = True  # a post from the bottom up to y = 1.5 m
    band = np.zeros_like(lethal)
    band[15, 9:13] = True  # the band just above its top
    path = np.array([[0.55, 0.55], [0.55, 1.65], [0.95, 1.65], [1.35, 1.65], [1.75, 1.65],
                     [1.75, 0.55]])  # fmt: skip
    plain = P.simplify(path, lethal, ORIGIN, RES)
    roomy = P.simplify(path, lethal, ORIGIN, RES, band)

    def grazes(pts):
        return [not P.roomy_sight(lethal, band, ORIGIN, RES, [a], b)[0]
                for a, b in zip(pts[:-1], pts[1:], strict=True)]  # fmt: skip

    # string pulled on lethal alone, the first leg cuts across the band over the post's top
    assert plain[1].tolist() == [0.95, 1.65] and any(grazes(plain))
    assert roomy[1].tolist() == [0.55, 1.65] and not any(grazes(roomy))


def box_grid(x0, x1, y0, y1) -> dict:
    """A 10 x 10 m mapper grid (5 cm) centred on the robot at the origin, walls round it,
    one lethal box."""
    res, origin = 0.05, (-5.0, -5.0)
    g = np.zeros((200, 200), np.uint8)
    g[:, :4] = g[:, -4:] = g[:4, :] = g[-4:, :] = 254
    i0, i1 = int((x0 - origin[0]) / res), int((x1 - origin[0]) / res)
    j0, j1 = int((y0 - origin[1]) / res), int((y1 - origin[1]) / res)
    g[j0:j1, i0:i1] = 254
    return {
        "origin": list(origin),
        "resolution": res,
        "frame": "odom",
        "width": 200,
        "height": 200,
        "robot": [0.0, 0.0, 0.0],
        "cells": g,
    }


def inputs_with(grid, range_m=4.5) -> dict:
    return {
        "mapper/grid": grid,
        "state/odometry": {"x": 0.0, "y": 0.0, "yaw": 0.0, "v": 0.0, "w": 0.0},
        "state/turntable": {"angle": 0.0, "rate": 0.0},
        "locker/subject": {"locked": True, "bearing": 0.0, "range_m": range_m, "cell": 255.5},
    }


def test_map_mode_takes_the_shorter_side_round_a_box():
    # the box at 0.8-1.2 m ahead reaches 0.9 m to the left, 0.3 m to the right: right is shorter
    out = Logic({"mode": "map"}).step(inputs_with(box_grid(0.8, 1.2, -0.3, 0.9)), 0.0)
    v = out["decider/verdict"]
    assert v["mode"] == "map" and v["verdict"] == "right"
    assert v["plan"]["reason"] == "shorter" and v["plan"]["right_m"] < v["plan"]["left_m"]
    assert v["path"].shape[1] == 2 and v["path"][0].tolist() == [0.0, 0.0]
    assert (v["path"][1:, 1] < 0.05).all()  # it goes round on the right (-y)
    assert math.dist(v["path"][-1], v["plan"]["goal"]) < 1e-9
    steps = np.hypot(*np.diff(v["path"], axis=0).T)
    assert steps.max() <= 0.15 + 1e-9
    mirrored = Logic({"mode": "map"}).step(inputs_with(box_grid(0.8, 1.2, -0.9, 0.3)), 0.0)
    assert mirrored["decider/verdict"]["verdict"] == "left"


def test_map_mode_forced_side_plans_that_side():
    v = Logic({"mode": "map", "force_side": "left"}).step(
        inputs_with(box_grid(0.8, 1.2, -0.3, 0.9)), 0.0
    )["decider/verdict"]
    assert v["verdict"] == "left" and v["plan"]["reason"] == "forced"
    assert v["path"][:, 1].max() > 0.9  # round the left end of the box


def test_force_lasts_from_the_first_obstruction_until_it_is_passed():
    clear = {"obstructed": False, "reason": None, "blocked_at": None, "same": None}
    first = {"obstructed": True, "reason": None, "blocked_at": (1.0, 0.2), "same": None}
    slid = {"obstructed": True, "reason": None, "blocked_at": (1.1, 0.5), "same": True}
    other = {"obstructed": True, "reason": None, "blocked_at": (2.0, 1.1), "same": False}
    boxed = {"obstructed": True, "reason": "robot boxed in", "blocked_at": None, "same": None}
    start = Force("left")
    assert force_after(start, clear) == start  # no detour begun yet
    engaged = force_after(start, first)
    assert engaged == Force("left", (1.0, 0.2))
    assert force_after(engaged, slid) == Force("left", (1.1, 0.5))  # followed along it
    assert force_after(engaged, boxed) == engaged  # a tick that could not plan says nothing
    assert force_after(engaged, clear) == Force()  # the obstruction is passed: free
    assert force_after(engaged, other) == Force()  # another one is in the way: free
    assert force_after(Force(), first) == Force()  # a free run is never forced


def test_same_obstruction_by_lethal_region():
    lethal = np.zeros((10, 10), bool)
    lethal[2:5, 2] = True  # region A: x in [0.2, 0.3), y in [0.2, 0.5)
    lethal[5, 3] = True  # touches A at a corner: the same region
    lethal[2:4, 6] = True  # region B, two cells from A
    assert P.same_obstruction(lethal, ORIGIN, RES, (0.25, 0.25), (0.35, 0.55))
    assert not P.same_obstruction(lethal, ORIGIN, RES, (0.25, 0.25), (0.65, 0.25))
    # a point one cell off A (its edge moved) is still on A; 3 cells off, on nothing
    assert P.same_obstruction(lethal, ORIGIN, RES, (0.15, 0.25), (0.25, 0.45), reach=1)
    assert not P.same_obstruction(lethal, ORIGIN, RES, (0.55, 0.85), (0.25, 0.45), reach=2)


def inputs_at(grid, robot_xy, her_xy) -> dict:
    """inputs_with, the robot at robot_xy (yaw 0, head ahead), her seen at her_xy."""
    dx, dy = her_xy[0] - robot_xy[0], her_xy[1] - robot_xy[1]
    odometry = {"x": robot_xy[0], "y": robot_xy[1], "yaw": 0.0, "v": 0.0, "w": 0.0}
    subject = {"locked": True, "bearing": math.atan2(dy, dx), "range_m": math.hypot(dx, dy)}
    return {
        **inputs_with(grid),
        "state/odometry": odometry,
        "locker/subject": subject | {"cell": 255.5},
    }


def test_map_mode_force_holds_for_the_first_detour_only():
    # the box at x 0.8-1.2 m reaches 0.9 m left, 0.3 m right of the line to her at (4.5, 0):
    # the right is shorter, the run is forced left
    grid, her = box_grid(0.8, 1.2, -0.3, 0.9), (4.5, 0.0)
    logic = Logic({"mode": "map", "force_side": "left"})
    v = logic.step(inputs_at(grid, (0.0, 0.0), her), 0.0)["decider/verdict"]
    assert v["verdict"] == "left" and v["plan"]["reason"] == "forced"
    assert v["plan"]["left_m"] > v["plan"]["right_m"]
    # beside the box on the left, 0.7 m above its top: the line to her is clear (it passes
    # 0.6 m over the top edge at x = 1.2, beyond the 0.3 m lethal reach): the force ends
    v = logic.step(inputs_at(grid, (1.0, 1.6), her), 0.1)["decider/verdict"]
    assert v["plan"]["reason"] == "no obstruction: paper's verdict"
    # the same box met again from the start: the decider's own choice, the shorter right
    v = logic.step(inputs_at(grid, (0.0, 0.0), her), 0.2)["decider/verdict"]
    assert v["verdict"] == "right" and v["plan"]["reason"] == "shorter"
    assert (v["path"][1:, 1] < 0.05).all()


def test_map_mode_force_ends_when_another_obstruction_blocks_the_line():
    # past the box of x 0.8-1.2 m on the left, at (1.0, 1.6): the line to her at (4.5, 0)
    # crosses x = 2.0-2.2 at y 1.14-1.05, inside a second box (y 0.6-1.4) 0.8 m beyond the
    # first, two lethal regions (each reaches 0.3 m): the first detour is over
    grid, her = box_grid(0.8, 1.2, -0.3, 0.9), (4.5, 0.0)
    i0, i1, j0, j1 = (int((v + 5.0) / 0.05) for v in (2.0, 2.2, 0.6, 1.4))
    grid["cells"][j0:j1, i0:i1] = 254
    logic = Logic({"mode": "map", "force_side": "right"})
    v = logic.step(inputs_at(grid, (0.0, 0.0), her), 0.0)["decider/verdict"]
    assert v["plan"]["reason"] == "forced" and logic.force.at is not None
    v = logic.step(inputs_at(grid, (1.0, 1.6), her), 0.1)["decider/verdict"]
    assert v["plan"]["reason"] != "forced" and logic.force == Force()


def test_map_mode_tie_and_fallbacks_take_the_papers_verdict():
    grid = box_grid(0.8, 1.2, -0.6, 0.6)  # symmetric: a tie
    logic = Logic({"mode": "map"})
    v = logic.step(inputs_with(grid), 0.0)["decider/verdict"]
    paper = Logic({"mode": "paper"}).step(inputs_with(grid), 0.0)["decider/verdict"]["verdict"]
    assert v["plan"]["reason"] == "tie: paper's verdict" and v["verdict"] == paper
    no_grid = {**inputs_with(grid), "mapper/grid": None}
    v = logic.step(no_grid, 0.0)["decider/verdict"]
    assert v["plan"]["reason"] == "no grid: paper's verdict" and v["verdict"] == paper
    assert v["path"].shape == (0, 2)
    shut = box_grid(0.8, 1.2, -5.0, 5.0)  # a wall across the room: no path either side
    v = logic.step(inputs_with(shut), 0.0)["decider/verdict"]
    assert v["plan"]["left_m"] is None and v["plan"]["right_m"] is None
    assert v["plan"]["reason"] == "no path: paper's verdict" and v["verdict"] == paper
    lost = {**inputs_with(grid), "locker/subject": {"locked": False, "cell": None}}
    v = Logic({"mode": "map"}).step(lost, 0.0)["decider/verdict"]  # never seen: no plan
    assert v["verdict"] is None and v["plan"]["reason"] == "no subject"


def test_map_mode_plans_to_her_last_place_while_she_is_hidden():
    # seen at (4.5, 0) past the box that reaches 0.9 m left and 0.3 m right; then lost: the
    # plans go on to the zone round where she was, on the side chosen then, for
    # hidden_plan_s (2 s here) after the last lock, never renewed by a plan while hidden
    grid = box_grid(0.8, 1.2, -0.3, 0.9)
    logic = Logic({"mode": "map", "hidden_plan_s": 2.0})
    seen = logic.step(inputs_at(grid, (0.0, 0.0), (4.5, 0.0)), 0.0)["decider/verdict"]
    assert seen["verdict"] == "right" and logic.last.xy == pytest.approx((4.5, 0.0))
    lost = {**inputs_at(grid, (0.2, -0.1), (4.5, 0.0)), "locker/subject": {"locked": False}}
    v = logic.step(lost, 1.0)["decider/verdict"]
    assert v["verdict"] == "right" and v["plan"]["reason"].endswith(HIDDEN_NOTE)
    assert v["path"][0].tolist() == pytest.approx([0.2, -0.1]) and (v["path"][:, 1] < 0.05).all()
    goal = np.asarray(v["plan"]["goal"])
    assert 2.0 <= np.hypot(*(goal - (4.5, 0.0))) <= 3.0  # in the zone round her last place
    assert logic.last.t == 0.0  # a plan while hidden does not renew the sighting
    v = logic.step(lost, 2.5)["decider/verdict"]  # 2.5 s after the last lock: given up
    assert v["verdict"] is None and v["plan"]["reason"] == "no subject"
    assert logic.last is None


def test_away_from_drops_goals_near_a_spot():
    goals = np.ones((5, 5), bool)  # cell (j, i) centred at (0.05 + 0.1 i, 0.05 + 0.1 j)
    out = P.away_from(goals, ORIGIN, RES, [(0.25, 0.25)], 0.12)
    # centres within 0.12 m of (0.25, 0.25): itself and its 4 neighbours (diagonals 0.141)
    assert (~out).sum() == 5 and not out[2, 2] and not out[1, 2] and out[1, 1]
    assert P.away_from(goals, ORIGIN, RES, [(0.25, 0.25)], 0.0).all()  # 0: off
    assert P.away_from(goals, ORIGIN, RES, np.zeros((0, 2)), 0.3).all()
    assert goals.all()  # not changed in place


def test_blocked_views_remember_where_her_chest_was_hidden_from():
    p = {"blocked_view_m": 0.3, "blocked_view_s": 5.0}
    none = np.zeros((0, 3))
    v = blocked_views_after(none, (1.0, 2.0, 0.5), "inferred", 1.0, p)
    assert v.tolist() == [[1.0, 2.0, 1.0]]
    assert blocked_views_after(v, (1.5, 2.0, 0.0), "tracked", 2.0, p).tolist() == v.tolist()
    v = blocked_views_after(v, (1.05, 2.0, 0.0), "inferred", 3.0, p)  # within 0.1: renewed
    assert v.tolist() == [[1.0, 2.0, 3.0]]
    v = blocked_views_after(v, (1.5, 2.0, 0.0), "inferred", 4.0, p)  # 0.5 m on: a new one
    assert v[:, :2].tolist() == [[1.0, 2.0], [1.5, 2.0]]
    assert blocked_views_after(v, None, None, 8.5, p)[:, 2].tolist() == [4.0]  # 5.5 s: gone
    assert (
        len(blocked_views_after(none, (0, 0, 0), "inferred", 0.0, {**p, "blocked_view_m": 0})) == 0
    )


def test_map_mode_plans_away_from_where_her_chest_stayed_hidden():
    # nothing on the grid between: from 2.5 m the plan is done where it starts, yet the
    # camera says her chest is hidden from here (a child before her, whom the map leaves
    # out); the goal then lies blocked_view_m off the spot
    grid, her = box_grid(4.0, 4.2, 3.0, 3.2), (2.5, 0.0)
    seen = inputs_at(grid, (0.0, 0.0), her)
    logic = Logic({"mode": "map", "blocked_view_m": 0.4})
    v = logic.step(seen, 0.0)["decider/verdict"]
    assert np.hypot(*v["plan"]["goal"]) < 0.15  # tracked: the plan is done at once
    hidden = {**seen, "locker/subject": seen["locker/subject"] | {"chest_state": "inferred"}}
    v = logic.step(hidden, 0.1)["decider/verdict"]
    assert logic.blocked_views[:, :2].tolist() == [[0.0, 0.0]]
    goal = np.asarray(v["plan"]["goal"])
    assert np.hypot(*goal) >= 0.4 and 2.0 <= np.hypot(*(goal - her)) <= 3.0
    assert P.path_length(v["path"]) >= 0.35


def test_sighting_after_keeps_the_last_lock_for_its_hold():
    last = Sighting((1.0, 2.0), "left", 3.0)
    assert sighting_after(last, (4.0, 5.0), "right", 4.0, 10.0) == Sighting(
        (4.0, 5.0), "right", 4.0
    )
    assert sighting_after(last, None, None, 13.0, 10.0) is last  # 10 s old: kept
    assert sighting_after(last, None, None, 13.1, 10.0) is None
    assert sighting_after(None, None, "left", 1.0, 10.0) is None  # no place: nothing kept
    assert sighting_after(last, (4.0, 5.0), None, 4.0, 0.0) is None  # no side, 0 s hold


def test_map_mode_refuses_inputs_no_sensor_can_measure_and_counts_them():
    # a grid origin of 1e308 overflowed the planner's window (the hostile-input fuzz)
    grid = box_grid(0.8, 1.2, -0.3, 0.9)
    logic = Logic({"mode": "map"})
    paper = Logic({"mode": "paper"}).step(inputs_with(grid), 0.0)["decider/verdict"]["verdict"]
    far = {**grid, "origin": [1e308, -5.0]}
    with np.errstate(all="raise"):
        v = logic.step(inputs_with(far), 0.0)["decider/verdict"]
    assert v["plan"]["reason"] == "no grid: paper's verdict" and v["verdict"] == paper
    assert logic.counters["refused_input"] == 1
    # an implausible odometry is refused too: the pose the grid was built at stands in
    lost_pose = {**inputs_with(grid), "state/odometry": {"x": 1e308, "y": 0.0, "yaw": 0.0}}
    v = logic.step(lost_pose, 0.0)["decider/verdict"]
    assert v["verdict"] == "right" and v["plan"]["reason"] == "shorter"
    assert logic.counters["refused_input"] == 2
    # a fresh logic gives what this one gives on the next valid input: nothing poisoned
    fresh = Logic({"mode": "map"}).step(inputs_with(grid), 0.0)["decider/verdict"]
    again = logic.step(inputs_with(grid), 0.0)["decider/verdict"]
    assert again["plan"] == fresh["plan"] and again["path"].tolist() == fresh["path"].tolist()


def test_map_mode_clear_line_is_not_an_obstruction():
    v = Logic({"mode": "map"}).step(inputs_with(box_grid(3.0, 3.2, 2.0, 2.2)), 0.0)
    plan = v["decider/verdict"]["plan"]
    assert plan["reason"] == "no obstruction: paper's verdict"
    # to 2.8 m from her at 4.5 m: the inner zone's far edge (3.0 - 0.2)
    assert plan["left_m"] == plan["right_m"] == pytest.approx(1.7, abs=0.11)


def test_plan_zone_is_the_state_machines_inner_zone():
    assert P.plan_zone({"zone_min_m": 2.0, "zone_max_m": 3.0, "zone_margin_m": 0.2}) == (
        pytest.approx(2.2),
        pytest.approx(2.8),
    )


def test_paper_mode_has_no_plan():
    v = Logic({"mode": "paper"}).step(inputs_with(box_grid(0.8, 1.2, -0.3, 0.9)), 0.0)
    assert v["decider/verdict"]["plan"] is None
    assert v["decider/verdict"]["path"].shape == (0, 2)


def test_her_position_as_the_state_machine_places_her():
    subject = {"locked": True, "bearing": 0.5, "range_m": 2.0}
    xy = her_position(subject, {"angle": 0.25}, (1.0, 2.0, 0.25))
    assert xy == pytest.approx((1.0 + 2.0 * math.cos(1.0), 2.0 + 2.0 * math.sin(1.0)))
    assert her_position(subject, None, (0, 0, 0)) is None


def test_choose_side_rules():
    assert choose_side(3.0, 2.0, "left", 0.25, None) == ("right", "shorter")
    assert choose_side(2.1, 2.0, "left", 0.25, None) == ("left", "tie: paper's verdict")
    assert choose_side(None, 2.0, "left", 0.25, None) == ("right", "no path on the left")
    assert choose_side(None, None, "right", 0.25, None) == ("right", "no path: paper's verdict")
    assert choose_side(2.0, 3.0, "left", 0.25, "right") == ("right", "forced")


def test_choose_side_gives_a_tie_to_the_side_held_and_a_clear_win_to_the_shorter():
    assert choose_side(2.1, 2.0, "left", 0.25, None, "right") == ("right", "tie: the side held")
    assert choose_side(2.0, 2.2, "right", 0.25, None, "left") == ("left", "tie: the side held")
    assert choose_side(2.0, 2.3, "right", 0.25, None, "right") == ("left", "shorter")
    assert choose_side(None, 2.0, "left", 0.25, None, "left") == ("right", "no path on the left")


def held_plan(reason: str, chosen: str | None = "left") -> dict:
    return {"left_m": 2.0, "right_m": 2.1, "chosen": chosen, "reason": reason, "goal": None}


def test_held_after_keeps_a_planned_side_and_lets_it_go_when_the_way_is_clear():
    assert held_after(None, held_plan("shorter"), True) == "left"
    assert held_after("right", held_plan("tie: paper's verdict"), True) == "left"
    assert held_after(None, held_plan("no path on the right (hidden: to her last place)"), True)
    assert held_after(None, held_plan("forced"), True) == "left"
    assert held_after("right", held_plan("no grid: paper's verdict"), True) == "right"
    assert held_after("right", held_plan("no path: paper's verdict"), True) == "right"
    assert held_after("right", held_plan("no obstruction: paper's verdict"), True) is None
    assert held_after("right", held_plan("no subject", None), True) is None
    assert held_after("right", held_plan("shorter"), False) is None


def test_map_mode_a_tie_after_a_clear_choice_keeps_that_side():
    """Right is shorter round the first box (it reaches 0.9 m left, 0.3 m right); then the
    box is symmetric (a tie). Held, the right side stays whatever the paper's verdict says;
    with `side_hold` off the tie is the paper's verdict."""
    lopsided, even = box_grid(0.8, 1.2, -0.3, 0.9), box_grid(0.8, 1.2, -0.6, 0.6)
    paper = Logic({"mode": "paper"}).step(inputs_with(even), 0.0)["decider/verdict"]["verdict"]
    for hold, want in ((True, "right"), (False, paper)):
        logic = Logic({"mode": "map", "side_hold": hold})
        v = logic.step(inputs_with(lopsided), 0.0)["decider/verdict"]
        assert v["verdict"] == "right" and v["plan"]["reason"] == "shorter"
        v = logic.step(inputs_with(even), 0.1)["decider/verdict"]
        assert v["verdict"] == want
        assert v["plan"]["reason"] == ("tie: the side held" if hold else "tie: paper's verdict")


def test_plan_sides_plans_a_passage_the_coarse_grid_shuts_at_the_grids_own_cells(monkeypatch):
    # a wall across x 1.0-1.3 m with a 0.6 m gap, free 5 cm rows 95-106 (y -0.25 to 0.35).
    # At 10 cm the jambs' blocks 47 and 53 are lethal (centres y -0.25 and 0.35) and no block
    # centre lies more than 0.30 m (radius + half a block) from both: no path either side.
    # At 5 cm the jamb cells' centres are y -0.275 and 0.375, and rows 100-101 (centres
    # 0.025, 0.075) lie more than 0.275 m from both: the straight line through the gap
    grid = box_grid(1.0, 1.3, -5.0, 5.0)
    grid["cells"][95:107, 4:-4] = 0  # the room's own walls stay
    pp = P.PlanParams.from_params(Logic({"mode": "map"}).p)
    coarse = P.plan_both_sides(grid, (0.0, 0.0), (4.5, 0.0), pp)
    assert coarse["left"] is None and coarse["right"] is None
    plans = P.plan_sides(grid, (0.0, 0.0), (4.5, 0.0), pp)
    assert plans["left"] is not None and plans["left"] is plans["right"]  # no obstruction
    path = plans["left"].path
    assert np.all(np.abs(path[:, 1]) < 0.1) and path[-1, 0] >= 1.7  # through the gap
    calls = []
    real = P.plan_both_sides
    monkeypatch.setattr(P, "plan_both_sides", lambda *a: calls.append(a[3]) or real(*a))
    P.plan_sides(box_grid(0.8, 1.2, -0.6, 0.6), (0.0, 0.0), (4.5, 0.0), pp)
    assert [c.plan_resolution_m for c in calls] == [0.1]  # both sides planned: no second pass
    P.plan_sides(grid, (0.0, 0.0), (4.5, 0.0), pp)
    assert [c.plan_resolution_m for c in calls[1:]] == [0.1, 0.05]


def test_plan_sides_widens_the_box_when_no_side_has_a_path_in_it():
    # a wall across x 1.0-1.3 m, wall to wall, but for a 1 m gap at y -4.0 .. -3.0: the box
    # round robot (0, 0) and her (3, 0) reaches y -2.9 only (her zone's 2.8 m and a block),
    # so no plan passes in it; the widened box (5 m round the robot) holds the gap
    grid = box_grid(1.0, 1.3, -5.0, 5.0)
    grid["cells"][20:40, 4:-4] = 0  # rows of y -4.0 .. -3.0; the room's own walls stay
    pp = P.PlanParams.from_params(Logic({"mode": "map"}).p)
    narrow = P.plan_sides(grid, (0.0, 0.0), (3.0, 0.0), replace(pp, wide_detour_m=0.0))
    assert narrow["left"] is None and narrow["right"] is None
    plans = P.plan_sides(grid, (0.0, 0.0), (3.0, 0.0), pp)
    assert pp.wide_detour_m == 5.0 and plans["obstructed"]
    assert plans["left"] is None and plans["right"] is not None  # the gap: the right side
    path = plans["right"].path
    assert path[:, 1].min() < -3.0 and path[-1, 0] > 1.3  # through the gap, to her side
