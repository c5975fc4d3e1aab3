"""The map safety: the body's disc swept by the command against the mapper's grid."""

import math

import numpy as np
import pytest

from services.statemachine import footprint as F
from tests.grids import FREE, uniform_grid
from tests.test_statemachine_logic import T, inputs, prime


def grid_with(*lethal_xy, res=0.05, origin=(-5.0, -5.0), n=200):
    cells = np.zeros((n, n), np.uint8)
    for x, y in lethal_xy:
        cells[int((y - origin[1]) // res), int((x - origin[0]) // res)] = F.LETHAL
    return {
        "origin": list(origin),
        "resolution": res,
        "frame": "odom",
        "width": n,
        "height": n,
        "robot": [0.0, 0.0, 0.0],
        "cells": cells,
    }


def test_arc_poses_straight_and_turning_by_hand():
    straight = F.arc_poses((0.0, 0.0, 0.0), 0.3, 0.0, 0.5, 0.025)
    assert len(straight) == 6 and straight[-1] == pytest.approx([0.15, 0.0])
    # a quarter circle of radius 1: v 1 m/s, w 1 rad/s for pi/2 s ends at (1, 1)
    arc = F.arc_poses((0.0, 0.0, 0.0), 1.0, 1.0, math.pi / 2, 0.1)
    assert arc[-1] == pytest.approx([1.0, 1.0])
    assert np.hypot(arc[:, 0], arc[:, 1] - 1.0) == pytest.approx(1.0)
    assert F.arc_poses((0.0, 0.0, 0.0), 0.0, 1.5, 0.5, 0.025).shape == (0, 2)


def test_a_cell_the_sweep_enters_stops_one_beside_it_does_not():
    # 0.3 m/s for 0.5 s: the disc (0.25 m) reaches x 0.40; a cell centred at x 0.375 is met
    ahead = grid_with((0.36, 0.0))
    assert F.map_stop_reason(ahead, (0.0, 0.0, 0.0), 0.3, 0.0, 0.25, 0.5) is not None
    beyond = grid_with((0.46, 0.0))  # centre 0.475: out of reach
    assert F.map_stop_reason(beyond, (0.0, 0.0, 0.0), 0.3, 0.0, 0.25, 0.5) is None
    aside = grid_with((0.2, 0.31))  # centre (0.225, 0.325): 0.325 from the line, > 0.25
    assert F.map_stop_reason(aside, (0.0, 0.0, 0.0), 0.3, 0.0, 0.25, 0.5) is None
    behind = grid_with((-0.36, 0.0))
    assert F.map_stop_reason(behind, (0.0, 0.0, 0.0), 0.3, 0.0, 0.25, 0.5) is None
    assert "behind" in F.map_stop_reason(behind, (0.0, 0.0, 0.0), -0.3, 0.0, 0.25, 0.5)


def test_cells_under_the_body_now_and_turns_in_place_never_stop():
    under = grid_with((0.1, 0.0))
    assert F.map_stop_reason(under, (0.0, 0.0, 0.0), 0.3, 0.0, 0.25, 0.5) is None
    ahead = grid_with((0.36, 0.0))
    assert F.map_stop_reason(ahead, (0.0, 0.0, 0.0), 0.0, 1.5, 0.25, 0.5) is None
    assert F.map_stop_reason(None, (0.0, 0.0, 0.0), 0.3, 0.0, 0.25, 0.5) is None


def test_the_margin_stops_an_arc_into_a_post_the_body_disc_would_miss():
    # a post's cell centred at (0.025, 0.275), 0.2761 m left of the body's centre (as in room
    # hidden-start-9402-11, where the body touched a post whose nearest cell was 0.28 m off):
    # arcing left at v 0.2, w 0.4 for 0.5 s passes 0.2736 m from it (at 0.05 m of travel),
    # beyond the 0.25 m disc and inside 0.25 + 0.04
    post = grid_with((0.01, 0.26))
    assert F.map_stop_reason(post, (0, 0, 0), 0.2, 0.4, 0.25, 0.5) is None
    assert F.map_stop_reason(post, (0, 0, 0), 0.2, 0.4, 0.25, 0.5, 0.04) is not None


def test_inside_the_margin_only_coming_nearer_stops():
    # the cell ahead-left, centre (0.025, 0.275), 0.2761 m now: forward passes 0.275 m from it
    # (nearer: stops), backward only leaves it (0.2964 m after 0.1 m)
    ahead_left = grid_with((0.01, 0.26))
    assert F.map_stop_reason(ahead_left, (0, 0, 0), 0.2, 0.0, 0.25, 0.5, 0.04) is not None
    assert F.map_stop_reason(ahead_left, (0, 0, 0), -0.2, 0.0, 0.25, 0.5, 0.04) is None
    # mirrored: the cell behind-left, centre (-0.025, 0.275)
    behind_left = grid_with((-0.04, 0.26))
    assert F.map_stop_reason(behind_left, (0, 0, 0), 0.2, 0.0, 0.25, 0.5, 0.04) is None
    assert F.map_stop_reason(behind_left, (0, 0, 0), -0.2, 0.0, 0.25, 0.5, 0.04) is not None
    # a cell under the body itself (0.225 m) never stops, margin or not
    under = grid_with((0.2, 0.0))
    assert F.map_stop_reason(under, (0, 0, 0), 0.3, 0.0, 0.25, 0.5, 0.04) is None


def test_the_sweep_follows_the_turn():
    # v 0.3, w 1.5 for 0.5 s: the arc bends left, heading 0.75 rad at its end
    end = F.arc_poses((0.0, 0.0, 0.0), 0.3, 1.5, 0.5, 0.025)[-1]
    tip = end + 0.2 * np.array([math.cos(0.75), math.sin(0.75)])
    assert F.map_stop_reason(grid_with(tuple(tip)), (0, 0, 0), 0.3, 1.5, 0.25, 0.5) is not None
    # a cell right of straight ahead (centre (0.325, -0.175)): met driving straight (0.247 m
    # from (0.15, 0)), missed turning left
    right = grid_with((0.31, -0.19))
    assert F.map_stop_reason(right, (0, 0, 0), 0.3, 0.0, 0.25, 0.5) is not None
    assert F.map_stop_reason(right, (0, 0, 0), 0.3, 1.5, 0.25, 0.5) is None


def test_the_statemachine_stops_the_base_for_a_mapped_table_and_keeps_turning():
    logic = prime("approach")
    grid = grid_with(*[(0.36, y) for y in np.arange(-0.5, 0.5, 0.05)])  # a table edge ahead
    out = logic.step({**inputs(bearing=0.3, head=0.0), "mapper/grid": grid}, T)
    assert out["cmd/drive"]["v"] == 0.0
    assert out["statemachine/state"]["safety"].startswith("map: occupied cell")
    free = prime("approach")
    out = free.step({**inputs(bearing=0.0, head=0.0), "mapper/grid": grid_with()}, T)
    assert out["cmd/drive"]["v"] > 0.0 and out["statemachine/state"]["safety"] is None


def test_the_window_holds_every_lethal_cell_near_the_robot_even_at_the_grid_edge():
    rng = np.random.default_rng(11)
    grid = grid_with()
    grid["cells"][rng.random((200, 200)) < 0.05] = F.LETHAL
    everything = F.lethal_cells(grid)
    centres = F.cell_centres(everything, grid["origin"], 0.05)
    for x, y in [(0.0, 0.0), (0.013, -0.49), (-4.9, 4.95), (5.2, 0.0), (-7.0, -7.0)]:
        for d in (0.05, 0.3, 0.82):
            near = np.hypot(centres[:, 0] - x, centres[:, 1] - y) <= d
            got = F.lethal_cells(grid, (x, y, d))
            assert {tuple(c) for c in everything[near]} <= {tuple(c) for c in got}
            assert len(got) < len(everything) / 4  # a window, not the whole grid


def test_the_margin_is_off_only_while_the_papers_maneuver_goes_round():
    logic = prime("approach")
    assert logic.map_margin() == logic.p["map_margin_m"] == 0.04
    for state in ("pathfinding", "maneuver", "reset"):
        logic.base.state = state
        assert logic.map_margin() == 0.0
    logic.base.state = "follow_path"
    assert logic.map_margin() == 0.04


def test_echo_points_lie_at_the_range_beyond_the_ring_and_spread_across_the_cone():
    pose = (1.0, 2.0, math.pi / 2)  # facing +y
    ranges = [0.5, math.nan, 2.0, math.nan]
    bearings = [0.0, math.pi / 2, math.pi, 3 * math.pi / 2]
    pts = F.echo_points(pose, ranges, bearings, 0.25)
    assert pts == pytest.approx(np.array([[1.0, 2.75], [1.0, -0.25]]))
    near = F.echo_points(pose, ranges, bearings, 0.25, 0.3, within_m=1.0)
    assert len(near) == 3  # the front echo, and either side of its axis at the same reach
    assert np.hypot(near[:, 0] - 1.0, near[:, 1] - 2.0) == pytest.approx([0.75] * 3)


def test_an_arc_that_swings_the_body_into_a_point_beside_it_meets_it():
    # a point 0.4 m to the left and a little ahead; straight on at 0.3 m/s passes it at 0.4 m
    point = [(0.1, 0.4)]
    assert not F.arc_meets_points((0.0, 0.0, 0.0), 0.3, 0.0, 0.35, 0.5, point)
    # a left arc (0.3 m/s, 1.5 rad/s: radius 0.2 m) ends at (0.136, 0.054), 0.348 m from it
    assert F.arc_meets_points((0.0, 0.0, 0.0), 0.3, 1.5, 0.35, 0.5, point)
    # turning on the spot sweeps nothing; a point it is already within and moves away
    # from does not hold it
    assert not F.arc_meets_points((0.0, 0.0, 0.0), 0.0, 0.8, 0.35, 0.5, point)
    assert not F.arc_meets_points((0.0, 0.0, 0.0), 0.3, 0.0, 0.35, 0.5, [(-0.1, 0.3)])


def test_unmapped_echoes_are_those_no_lethal_cell_explains():
    cells = np.zeros((40, 40), dtype=np.uint8)
    cells[20, 30] = F.LETHAL  # the cell of (1.52, 1.02) on 5 cm cells from (0, 0)
    grid = {"cells": cells, "origin": [0.0, 0.0], "resolution": 0.05}
    pts = [(1.52, 1.02), (1.6, 1.05), (0.5, 0.5)]
    left = F.unmapped(pts, grid, 0.1)
    assert left.tolist() == [[0.5, 0.5]]  # the wall's echoes are the map's; a person's is not
    assert F.unmapped(pts, None, 0.1).shape == (3, 2)


def test_known_cells_are_those_of_the_grid_not_unknown():
    cells = np.full((40, 40), 255, dtype=np.uint8)
    cells[10, 10] = 0  # (0.52, 0.52) on 5 cm cells from (0, 0): seen free
    cells[20, 30] = F.LETHAL  # (1.52, 1.02)
    grid = {"cells": cells, "origin": [0.0, 0.0], "resolution": 0.05}
    pts = [(0.52, 0.52), (1.52, 1.02), (0.9, 0.9), (-0.1, 0.5), (2.1, 0.5), (1e300, 0.0)]
    assert F.known_cells(pts, grid).tolist() == [True, True, False, False, False, False]
    assert F.known_cells(pts, None).tolist() == [False] * 6


def test_the_axis_points_come_first_in_echo_points():
    pts = F.echo_points((0.0, 0.0, 0.0), [0.5, 0.7], [0.0, math.pi / 2], 0.25, 0.3)
    axis = F.on_axis(len(pts), 0.3)
    assert axis.tolist() == [True, True, False, False, False, False]
    assert pts[axis] == pytest.approx(np.array([[0.75, 0.0], [0.0, 0.95]]))
    assert F.on_axis(2, 0.0).tolist() == [True, True]  # no spread: every point is an axis point


def test_echoes_no_sensor_can_measure_are_left_out_without_a_warning():
    """The fuzz's hostile ranges (-1e308 passes 'nearer than 1 m') and bearings: no point,
    and no int cast of an index that cannot fit (the tests turn warnings into errors)."""
    ranges = np.array([-1e308, 0.5, np.inf, 0.4, 1e308, 0.3, -0.1, np.nan])
    bearings = np.array([0.0, 0.0, 0.0, np.inf, 0.0, np.nan, 0.0, 0.0])
    pts = F.echo_points((0.0, 0.0, 0.0), ranges, bearings, 0.2, 0.0, 1.0)
    assert pts.tolist() == [[0.7, 0.0]]  # only the 0.5 m echo dead ahead
    grid = uniform_grid(FREE)
    far = np.array([[1e300, 0.0], [0.7, 0.0], [-1e300, 1e300]])
    assert F.unmapped(far, grid, 0.15).tolist() == far.tolist()  # none explained
