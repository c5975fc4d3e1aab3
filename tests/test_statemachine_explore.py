"""The search that explores: the grid's plain functions (numbers checked by hand) and the
behaviour's look round, travel and give-up on hand-made grids."""

import math

import numpy as np
import pytest

from services.statemachine import gridplan
from services.statemachine.behaviours import explore
from services.statemachine.gridplan import LETHAL, UNKNOWN, Coarse
from services.statemachine.logic import Logic


def coarse_of(lethal, unknown=None, res=1.0, radius_cells=0.0):
    lethal = np.asarray(lethal, dtype=bool)
    unknown = np.zeros_like(lethal) if unknown is None else np.asarray(unknown, dtype=bool)
    return Coarse((0.0, 0.0), res, lethal, unknown, gridplan.inflate(lethal, radius_cells))


def test_coarsen_any_lethal_all_unknown():
    cells = np.zeros((4, 4), dtype=np.uint8)
    cells[0, 1] = LETHAL  # block (0, 0) lethal
    cells[2:4, 2:4] = UNKNOWN  # block (1, 1) wholly unknown
    cells[0, 2] = UNKNOWN  # block (1, 0): one unknown cell of four: known
    lethal, unknown = gridplan.coarsen(cells, 2)
    assert lethal.tolist() == [[True, False], [False, False]]
    assert unknown.tolist() == [[False, False], [False, True]]


def test_inflate_radius_one_is_a_plus_and_one_and_a_half_a_square():
    mask = np.zeros((5, 5), dtype=bool)
    mask[2, 2] = True
    plus = gridplan.inflate(mask, 1.0)
    assert plus.sum() == 5 and plus[1, 2] and plus[2, 1] and not plus[1, 1]
    square = gridplan.inflate(mask, 1.5)
    assert square.sum() == 9 and square[1:4, 1:4].all()
    edge = np.zeros((3, 3), dtype=bool)
    edge[0, 0] = True  # at the corner: nothing falls off or wraps round
    assert gridplan.inflate(edge, 1.0).tolist() == [
        [True, True, False],
        [True, False, False],
        [False, False, False],
    ]


def test_coarse_grid_inflates_by_the_body_radius():
    cells = np.zeros((20, 20), dtype=np.uint8)
    cells[10, 10] = LETHAL  # 5 cm cells: coarse cell (5, 5) of 10 cm
    g = gridplan.coarse_grid({"cells": cells, "origin": [1.0, 2.0], "resolution": 0.05}, 2, 0.25)
    assert g.res == pytest.approx(0.1) and g.shape == (10, 10)
    assert g.lethal.sum() == 1 and g.lethal[5, 5]
    # radius 0.25 m = 2.5 cells: offsets with di^2 + dj^2 <= 6.25, 21 cells
    assert g.blocked.sum() == 21 and g.blocked[5, 7] and not g.blocked[7, 7]
    assert g.centre((5, 5)) == pytest.approx((1.55, 2.55))
    assert g.cell_of((1.55, 2.55)) == (5, 5)


def test_astar_goes_round_a_wall_without_cutting_its_corner():
    blocked = np.zeros((3, 3), dtype=bool)
    blocked[1, 0:2] = True  # a wall along row 1, open at column 2
    path = gridplan.astar(blocked, (0, 0), (0, 2))
    # (0,0) -> (1,0) -> (2,1) would cut the wall's corner at (1,1): not allowed
    assert path == [(0, 0), (1, 0), (2, 0), (2, 1), (2, 2), (1, 2), (0, 2)]
    assert gridplan.path_length(path) == pytest.approx(6.0)


def test_astar_diagonal_open_grid_and_unreachable():
    open_grid = np.zeros((3, 3), dtype=bool)
    path = gridplan.astar(open_grid, (0, 0), (2, 2))
    assert path == [(0, 0), (1, 1), (2, 2)]
    assert gridplan.path_length(path) == pytest.approx(2 * math.sqrt(2))
    walled = np.zeros((3, 3), dtype=bool)
    walled[:, 1] = True
    assert gridplan.astar(walled, (0, 0), (2, 0)) is None
    assert gridplan.astar(walled, (0, 0), (1, 0)) is None  # a blocked goal
    assert gridplan.astar(walled, (0, 0), (5, 0)) is None  # off the grid


def test_astar_penalty_prefers_known_cells():
    blocked = np.zeros((3, 3), dtype=bool)
    penalty = np.zeros((3, 3))
    penalty[1, 1] = 10.0  # the straight middle is unknown
    path = gridplan.astar(blocked, (0, 1), (2, 1), penalty)
    assert (1, 1) not in path and gridplan.path_length(path) == pytest.approx(2 * math.sqrt(2))


def test_frontier_cells_are_free_cells_next_to_unknown():
    lethal = np.zeros((3, 4), dtype=bool)
    unknown = np.zeros((3, 4), dtype=bool)
    unknown[:, 3] = True  # the last column never seen
    lethal[0, 2] = True
    got = sorted(gridplan.frontier_cells(coarse_of(lethal, unknown)))
    assert got == [(2, 1), (2, 2)]  # (2, 0) is lethal, column 1 has no unknown neighbour


def test_far_side_points_beside_and_beyond_a_shadowed_edge():
    lethal = np.zeros((5, 5), dtype=bool)
    unknown = np.zeros((5, 5), dtype=bool)
    lethal[2, 2] = True  # centre (2.5, 2.5)
    unknown[2, 3] = True  # its shadow to +x
    pts = gridplan.far_side_points(coarse_of(lethal, unknown), (0.5, 2.5), 1.0, 0.5)
    # line of sight along +x: 0.5 beyond, 1.0 to either side
    assert pts == [pytest.approx((3.0, 3.5)), pytest.approx((3.0, 1.5))]


def test_unknown_area_and_thin():
    unknown = np.zeros((5, 5), dtype=bool)
    unknown[0:2, 0:2] = True
    g = coarse_of(np.zeros((5, 5), dtype=bool), unknown, res=0.5)
    assert gridplan.unknown_area(g, (0, 0), 0.5) == pytest.approx(4 * 0.25)
    assert gridplan.unknown_area(g, (4, 4), 0.5) == 0.0
    assert gridplan.thin([(0, 0), (1, 1), (2, 0), (3, 3)], 2) == [(0, 0), (2, 0), (3, 3)]


def test_carrot_looks_ahead_along_the_path():
    path = [(0.0, 0.0), (0.2, 0.0), (0.4, 0.0), (0.6, 0.0)]
    assert gridplan.carrot(path, (0.19, 0.05), 0.3) == (0.6, 0.0)
    assert gridplan.carrot(path, (0.0, 0.0), 0.3) == (0.4, 0.0)
    assert gridplan.carrot(path, (0.6, 0.0), 0.3) == (0.6, 0.0)


PARAMS = Logic().p


def room_with_an_unknown_east():
    """10 x 10 cells of 1 m: the robot at (1.5, 5.5), columns 7-9 unknown, a wall down
    column 4 but for a door in row 5."""
    lethal = np.zeros((10, 10), dtype=bool)
    unknown = np.zeros((10, 10), dtype=bool)
    unknown[:, 7:] = True
    lethal[:, 4] = True
    lethal[5, 4] = False
    return coarse_of(lethal, unknown)


def test_plan_drives_through_the_door_to_the_frontier_and_skips_the_visited():
    g = room_with_an_unknown_east()
    p = {**PARAMS, "explore_lattice_m": 1.0, "explore_info_radius_m": 1.0}
    goal, path, kind, unreachable = gridplan.plan(g, (1.5, 5.5), [], [], p)
    assert kind == "frontier" and goal[0] == pytest.approx(6.5)
    assert (4.5, 5.5) in path and unreachable == []  # through the door
    # the frontier cell at row 5 visited: another row of column 6 is chosen
    goal2, *_ = gridplan.plan(g, (1.5, 5.5), [], [goal], p)
    assert goal2[0] == pytest.approx(6.5) and math.dist(goal2, goal) > 1.0


def test_her_lead_outweighs_a_frontier():
    g = room_with_an_unknown_east()
    p = {**PARAMS, "explore_lattice_m": 1.0, "explore_info_radius_m": 1.0}
    goal, _, kind, _ = gridplan.plan(g, (1.5, 5.5), [(2.5, 1.5)], [], p)
    assert kind == "lead" and goal == pytest.approx((2.5, 1.5))


def test_an_unreachable_viewpoint_is_reported_and_another_taken():
    g = room_with_an_unknown_east()
    g.blocked[5, 4] = True  # the door shut: nothing east is reachable
    p = {**PARAMS, "explore_lattice_m": 1.0, "explore_info_radius_m": 1.0, "explore_tries": 3}
    goal, path, kind, unreachable = gridplan.plan(g, (1.5, 5.5), [], [], p)
    assert goal is None and path == [] and kind is None and len(unreachable) == 3


def test_path_blocked_when_the_map_sees_something_on_it():
    g = room_with_an_unknown_east()
    assert not gridplan.path_blocked(g, [(1.5, 5.5), (2.5, 5.5), (3.5, 5.5)])
    assert gridplan.path_blocked(g, [(1.5, 5.5), (4.5, 4.5)])


# ---------------------------------------------------------------- the behaviour


def subject(locked=False):
    return {"locked": locked, "marker_visible": False, "bearing": None, "range_m": None}


def tick_inputs(pose, head, grid=None):
    return {
        "locker/subject": subject(),
        "decider/verdict": {"left": -100.0, "right": -120.0, "verdict": None},
        "ultrasonic/ranges": {
            "ranges_m": np.full(8, np.nan),
            "bearings": np.arange(8) * (np.pi / 4),
        },
        "state/turntable": {"angle": head, "rate": 0.0},
        "state/odometry": {"x": pose[0], "y": pose[1], "yaw": pose[2], "v": 0.0, "w": 0.0},
        "mapper/grid": grid,
    }


def open_grid(unknown_east_of_m=None):
    """A 10 x 10 m grid of 5 cm cells round (0, 0), all free, unknown east of a line."""
    cells = np.zeros((200, 200), dtype=np.uint8)
    if unknown_east_of_m is not None:
        cells[:, int((unknown_east_of_m + 5.0) / 0.05) :] = UNKNOWN
    return {"cells": cells, "origin": [-5.0, -5.0], "resolution": 0.05, "robot": [0, 0, 0]}


def test_never_seen_it_looks_round_a_full_circle_then_drives_to_a_frontier():
    logic = Logic()
    pose, head, t = [0.0, 0.0, 0.0], 0.0, 0.0
    grid = open_grid(unknown_east_of_m=2.0)
    states, drives = [], []
    for _ in range(300):
        out = logic.step(tick_inputs(tuple(pose), head, grid), t)
        drive, turn = out["cmd/drive"], out["cmd/turntable"]
        states.append(out["statemachine/state"]["head"])
        drives.append((drive["v"], drive["w"]))
        # a perfect body and head: they do in 0.1 s what they are told
        pose[2] += drive["w"] * 0.1
        pose[0] += drive["v"] * 0.1 * math.cos(pose[2])
        pose[1] += drive["v"] * 0.1 * math.sin(pose[2])
        step = min(turn["rate"] * 0.1, abs(turn["angle"] - head))
        head += math.copysign(step, turn["angle"] - head)
        t += 0.1
    first = states.index("explore")
    assert first == pytest.approx(20, abs=1)  # explore_first_s = 2 s of the sweep first
    e = logic.mem.explore
    assert e.visited[0] == pytest.approx((0.0, 0.0), abs=1e-6)  # the look from the start
    assert e.phase == "travel" and e.kind == "frontier"
    assert e.goal[0] > 1.0  # toward the unknown east
    assert max(v for v, _ in drives) <= PARAMS["explore_v"] + 1e-9
    assert math.hypot(pose[0], pose[1]) > 0.5  # it drove


def test_look_counts_gaze_turned_its_way_only():
    e = explore.ExploreMemory(direction=1)
    assert explore.gaze_turned(e, 1.0) == 0.0  # no gaze last tick
    e.last_gaze = 3.0
    assert explore.gaze_turned(e, -3.0) == pytest.approx(2 * math.pi - 6.0)  # across +-pi
    assert explore.gaze_turned(e, 2.9) == 0.0  # turned back: not counted


def test_a_viewpoint_with_no_progress_is_given_up_and_never_tried_again():
    logic = Logic()
    e = logic.mem.explore
    e.phase, e.goal, e.path = "travel", (3.0, 0.0), [(0.0, 0.0), (3.0, 0.0)]
    e.best_m, e.best_t, e.travel_t, e.checked_t = 3.0, 0.0, 0.0, 0.0
    logic.head.state = "explore"
    logic.mem.last_seen_t = None
    logic.step(tick_inputs((0.0, 0.0, 0.0), 0.0, open_grid()), 8.5)  # 8.5 s > explore_stuck_s
    assert e.visited == [(3.0, 0.0)] and e.phase == "look"


def test_her_heading_is_a_lead():
    logic = Logic()
    s = logic.mem.search
    s.sighted((0.0, 0.0), 0.0, 0.5)
    s.sighted((0.1, 0.0), 0.2, 0.5)  # too soon after: no velocity yet
    assert s.velocity is None
    s.sighted((0.5, 0.0), 1.0, 0.5)
    assert s.velocity == pytest.approx((0.5, 0.0))
    s.last_place = (0.5, 0.0)
    logic.mem.last_seen_t = 1.0
    ctx = logic.context(tick_inputs((0.0, 0.0, 0.0), 0.0), 3.0)
    # 2 s at 0.5 m/s: 1 m on from her last place
    assert explore.leads(ctx) == [(0.5, 0.0), pytest.approx((1.5, 0.0))]
    ctx = logic.context(tick_inputs((0.0, 0.0, 0.0), 0.0), 21.0)
    assert explore.leads(ctx)[1] == pytest.approx((3.5, 0.0))  # at most explore_lead_max_m


def test_exploring_off_with_a_zero_speed():
    logic = Logic()
    logic.reset(overrides={"explore_v": 0.0})
    for k in range(40):
        out = logic.step(tick_inputs((0.0, 0.0, 0.0), 0.0, open_grid()), k * 0.1)
        assert out["statemachine/state"]["head"] == "scan"


# ---------------------------------------------------------------- her marker without her body


def test_nearest_standable_moves_a_point_off_the_wall():
    """1 m cells, a wall down column 4 inflated by nothing: (4.5, 5.5) lies on it; the
    nearest free cell centres are (3.5, 5.5) and (5.5, 5.5), 1 m away, (3, 5) first in
    the offsets' order; within 0.5 m there is none."""
    g = room_with_an_unknown_east()
    g.blocked[5, 4] = True
    assert gridplan.nearest_standable(g, (4.5, 5.5), 0.5) is None
    assert gridplan.nearest_standable(g, (4.5, 5.5), 1.0) in ((3, 5), (5, 5))
    assert gridplan.nearest_standable(g, (2.5, 2.5), 0.5) == (2, 2)  # free: its own cell


def test_ray_standpoint_takes_the_farthest_point_with_a_free_cell():
    """From (1.5, 5.5) east along row 5, the door shut: at 3 m, 2.75 m and 2.5 m the point
    ((4.5, 5.5), (4.25, 5.5), (4.0, 5.5)) is in the wall's cell (4, 5), and a 0.4 m snap
    holds no other cell; at 2.25 m, (3.75, 5.5) is cell (3, 5), free. West, 3 m down to
    1.75 m land outside the grid; 1.5 m, (0.0, 5.5), is cell (0, 5)."""
    g = room_with_an_unknown_east()
    g.blocked[5, 4] = True
    assert gridplan.ray_standpoint(g, (1.5, 5.5), 0.0, 3.0, 0.4) == (3, 5)
    assert gridplan.ray_standpoint(g, (1.5, 5.5), math.pi, 3.0, 0.4) == (0, 5)


def glimpse_inputs(pose, head, grid):
    inputs = tick_inputs(pose, head, grid)
    inputs["locker/subject"] = {**subject(), "marker_visible": True}
    return inputs


def test_her_marker_while_exploring_drives_toward_it_with_the_head_held():
    """Exploring at (0, 0) facing east, head 90 deg left: her marker shows. The goal is
    the 10 cm cell of the point 1 m along the gaze, (0, 1) -> cell centre (0.05, 1.05);
    the head is held on the gaze (90 deg), the body turns toward the goal, and it stays
    in `explore` (the scan's creep would have gone to `scan`)."""
    logic = Logic()
    logic.head.state = "explore"
    logic.mem.explore.phase = "look"
    head = math.pi / 2
    out = logic.step(glimpse_inputs((0.0, 0.0, 0.0), head, open_grid()), 5.0)
    e = logic.mem.explore
    assert out["statemachine/state"]["head"] == "explore"
    assert e.kind == "marker" and e.goal == pytest.approx((0.05, 1.05))
    assert out["cmd/turntable"]["angle"] == pytest.approx(head)
    assert out["cmd/drive"]["w"] > 0.0  # turning left toward the goal
    # the marker gone: it travels on to the goal, the head still on the gaze
    out = logic.step(tick_inputs((0.0, 0.0, 0.5), head - 0.5, open_grid()), 5.1)
    assert e.phase == "travel" and e.kind == "marker"
    assert out["cmd/turntable"]["angle"] == pytest.approx(head - 0.5)


def test_her_marker_without_a_map_creeps_as_the_scan_does():
    """No grid: straight ahead at `creep_v` (0.15 m/s, nothing in front), head centred."""
    logic = Logic()
    ctx = logic.context(glimpse_inputs((0.0, 0.0, 0.0), 0.0, None), 5.0)
    explore.explore_glimpse(ctx)
    assert logic.mem.explore.kind != "marker"
    assert ctx.head_target == 0.0 and ctx.scan_v == pytest.approx(0.15)
