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
    # radius 0.25 m = 2.5 cells, less half a block (what marked it may lie at its edge):
    # offsets with di^2 + dj^2 <= 4, 13 cells
    assert g.blocked.sum() == 13 and g.blocked[5, 7] and not g.blocked[6, 7]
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


def test_thin_keeps_the_first_cell_of_each_block():
    assert gridplan.thin([(0, 0), (1, 1), (2, 0), (3, 3)], 2) == [(0, 0), (2, 0), (3, 3)]


def test_visible_unknown_counts_the_unknown_in_sight_only():
    # 0.1 m cells, 4 x 4 m all unknown: within 1 m the rays' samples at 0.1..1.0 m are
    # worth r dr dtheta each, 2 pi * 0.1 * (0.1 + ... + 1.0) = 2 pi * 0.55 m^2 in all
    blank = np.zeros((40, 40), dtype=bool)
    g = Coarse((0.0, 0.0), 0.1, blank, ~blank, blank)
    [full] = gridplan.visible_unknown(g, [(20, 20)], 1.0)
    assert full == pytest.approx(2 * math.pi * 0.55)
    # a wall 0.45 m east of the eye: what lies past it is out of sight
    lethal = blank.copy()
    lethal[:, 25] = True
    g = Coarse((0.0, 0.0), 0.1, lethal, ~blank, lethal)
    [walled] = gridplan.visible_unknown(g, [(20, 20)], 1.0)
    assert full / 2 < walled < full
    # 8 x 8 m, the unknown only beyond a wall 2 m east of the eye (all within 3 m of it
    # inside the grid): none in sight; without the wall, some
    wide = np.zeros((80, 80), dtype=bool)
    unknown, lethal = wide.copy(), wide.copy()
    unknown[:, 60:] = True
    lethal[:, 55] = True
    g = Coarse((0.0, 0.0), 0.1, lethal, unknown, lethal)
    assert gridplan.visible_unknown(g, [(35, 40)], 3.0)[0] == 0.0
    g = Coarse((0.0, 0.0), 0.1, wide, unknown, wide)
    assert gridplan.visible_unknown(g, [(35, 40)], 3.0)[0] > 0.0


def test_visible_unknown_counts_what_lies_beyond_the_grid():
    # all seen free: an eye 0.5 m in from the east edge sees unknown only past the edge,
    # the samples 0.6..1.0 m out along the rays within 60 deg of east, and the half-plane
    # past the edge holds about as much as when the grid reaches on and is unknown there
    seen = np.zeros((40, 40), dtype=bool)
    g = Coarse((0.0, 0.0), 0.1, seen, seen, seen)
    assert gridplan.visible_unknown(g, [(20, 20)], 1.0)[0] == 0.0
    [edge] = gridplan.visible_unknown(g, [(34, 20)], 1.0)
    wider = np.zeros((40, 80), dtype=bool)
    past = wider.copy()
    past[:, 40:] = True
    g = Coarse((0.0, 0.0), 0.1, wider, past, wider)
    [held] = gridplan.visible_unknown(g, [(34, 20)], 1.0)
    assert edge == pytest.approx(held)
    assert edge > 0.0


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
    p = {**PARAMS, "explore_lattice_m": 1.0}
    goal, path, kind, unreachable = gridplan.plan(g, (1.5, 5.5), [], [], p)
    assert kind == "frontier" and goal[0] == pytest.approx(6.5)
    assert (4.5, 5.5) in path and unreachable == []  # through the door
    # the frontier cell at row 5 visited: another row of column 6 is chosen
    goal2, *_ = gridplan.plan(g, (1.5, 5.5), [], [goal], p)
    assert goal2[0] == pytest.approx(6.5) and math.dist(goal2, goal) > 1.0


def test_her_lead_outweighs_a_frontier():
    g = room_with_an_unknown_east()
    p = {**PARAMS, "explore_lattice_m": 1.0}
    goal, _, kind, _ = gridplan.plan(g, (1.5, 5.5), [(2.5, 1.5)], [], p)
    assert kind == "lead" and goal == pytest.approx((2.5, 1.5))


def test_a_viewpoints_score_is_its_area_less_its_way_plus_its_kinds_bonus():
    # 0.25 m per m^2: 8 m^2 in sight is worth 2 m, less 3 m of way, plus the kind's bonus
    p = {
        "explore_info_weight": 0.25,
        "explore_lead_bonus_m": 5.0,
        "explore_suspect_bonus_m": 8.0,
        "explore_far_bonus_m": 1.5,
    }
    assert gridplan.score(8.0, 3.0, "frontier", p) == pytest.approx(-1.0)
    assert gridplan.score(8.0, 3.0, "lead", p) == pytest.approx(4.0)
    assert gridplan.score(8.0, 3.0, "suspect", p) == pytest.approx(7.0)
    assert gridplan.score(8.0, 3.0, "far side", p) == pytest.approx(0.5)


def test_viewpoints_the_body_cannot_reach_are_not_planned_to():
    g = room_with_an_unknown_east()
    region = gridplan.reachable(g, g.cell_of((1.5, 5.5)))
    assert region[5, 8] and region[0, 0]  # through the door
    g.blocked[5, 4] = True  # the door shut: nothing east is reachable
    region = gridplan.reachable(g, g.cell_of((1.5, 5.5)))
    assert not region[5, 8] and not region[5, 4] and region[0, 0]
    p = {**PARAMS, "explore_lattice_m": 1.0, "explore_tries": 3}
    assert gridplan.candidates(g, (1.5, 5.5), [], [], p)  # frontiers east of the wall ...
    goal, path, kind, unreachable = gridplan.plan(g, (1.5, 5.5), [], [], p)
    assert goal is None and path == [] and kind is None and unreachable == []  # ... no A*


def test_the_far_side_of_a_rooms_wall_is_no_viewpoint_but_that_of_a_block_is():
    # 0.1 m cells, 3 x 3 m: seen floor west of a wall at column 15, unknown east of it
    lethal = np.zeros((30, 30), dtype=bool)
    unknown = np.zeros((30, 30), dtype=bool)
    lethal[:, 15] = True
    unknown[:, 16:] = True
    g = Coarse((0.0, 0.0), 0.1, lethal, unknown, gridplan.inflate(lethal, 2.5))
    far = gridplan.standable(g, (2.2, 1.5))  # 0.65 m beyond the wall
    assert far is not None and not gridplan.near_seen_floor(g, far, 0.5)
    # a thin wall with the floor seen up to it: 0.35 m beyond, the floor lies within 0.5 m
    # but across the wall, so it is no anchor
    g = Coarse((0.0, 0.0), 0.1, lethal, unknown, gridplan.inflate(lethal, 0.5))
    beyond = gridplan.standable(g, (1.95, 1.5))
    assert beyond is not None and not gridplan.near_seen_floor(g, beyond, 0.5)
    assert gridplan.near_seen_floor(g, gridplan.standable(g, (1.05, 1.5)), 0.5)
    # a block (0.3 m) in the seen floor, unknown only in its shadow: beside it lies floor
    lethal = np.zeros((30, 30), dtype=bool)
    unknown = np.zeros((30, 30), dtype=bool)
    lethal[13:16, 15:18] = True
    unknown[13:16, 18:24] = True
    g = Coarse((0.0, 0.0), 0.1, lethal, unknown, gridplan.inflate(lethal, 2.5))
    beside = gridplan.standable(g, (2.4, 2.3))
    assert beside is not None and gridplan.near_seen_floor(g, beside, 0.5)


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


def perfect_step(pose: list, head: float, drive: dict, turn: dict, dt: float = 0.1) -> float:
    """A perfect body and head: they do in dt what they are told (pose moved in place; the
    new head angle returned)."""
    pose[2] += drive["w"] * dt
    pose[0] += drive["v"] * dt * math.cos(pose[2])
    pose[1] += drive["v"] * dt * math.sin(pose[2])
    step = min(turn["rate"] * dt, abs(turn["angle"] - head))
    return head + math.copysign(step, turn["angle"] - head)


def test_never_seen_it_looks_round_a_full_circle_then_drives_to_a_frontier():
    logic = Logic()
    pose, head, t = [0.0, 0.0, 0.0], 0.0, 0.0
    grid = open_grid(unknown_east_of_m=2.0)
    states, drives, travels = [], [], []
    for _ in range(300):
        out = logic.step(tick_inputs(tuple(pose), head, grid), t)
        drive, turn = out["cmd/drive"], out["cmd/turntable"]
        states.append(out["statemachine/state"]["head"])
        drives.append((drive["v"], drive["w"]))
        head = perfect_step(pose, head, drive, turn)
        t += 0.1
        e = logic.mem.explore
        if e.phase == "travel" and (not travels or travels[-1] != (e.kind, e.goal)):
            travels.append((e.kind, e.goal))
    first = states.index("explore")
    assert first == pytest.approx(5, abs=1)  # explore_first_s = 0.5 s of the sweep first
    e = logic.mem.explore
    assert e.visited[0] == pytest.approx((0.0, 0.0), abs=1e-6)  # the look from the start
    kind, goal = travels[0]  # the first travel after the look
    assert kind == "frontier" and goal[0] > 1.0  # toward the unknown east
    assert max(v for v, _ in drives) <= PARAMS["explore_v"] + 1e-9
    assert max(v for v, _ in drives) > PARAMS["v_max"]  # open floor: faster than an approach
    assert math.hypot(pose[0], pose[1]) > 0.5  # it drove


def test_look_counts_gaze_turned_its_way_only():
    e = explore.ExploreMemory(direction=1)
    assert explore.gaze_turned(e, 1.0) == 0.0  # no gaze last tick
    e.last_gaze = 3.0
    assert explore.gaze_turned(e, -3.0) == pytest.approx(2 * math.pi - 6.0)  # across +-pi
    assert explore.gaze_turned(e, 2.9) == 0.0  # turned back: not counted


def test_a_look_turns_the_way_the_head_has_travel_left_and_takes_two_seconds():
    e = explore.ExploreMemory(direction=1)
    explore.begin_look(e, 1.8)  # head far left: the gaze turns right (head back across)
    assert e.direction == -1 and e.phase == "look" and e.turned == 0.0
    explore.begin_look(e, -0.3)
    assert e.direction == 1
    # a look from a head at +1.8 rad (the scan's sweep): the head runs to -2.97 at 120 deg/s
    # while the body turns the same way; 300 deg of gaze take under 2.2 s, not 5.6
    logic = Logic()
    logic.mem.explore.first_t = -10.0  # never seen for 10 s: exploring is due
    pose, head, t, ticks = [0.0, 0.0, 0.0], 1.8, 0.0, 0
    while logic.mem.explore.phase != "travel" and ticks < 100:
        out = logic.step(tick_inputs(tuple(pose), head, open_grid(2.0)), t)
        head = perfect_step(pose, head, out["cmd/drive"], out["cmd/turntable"])
        t, ticks = t + 0.1, ticks + 1
    assert logic.mem.explore.phase == "travel"
    assert ticks * 0.1 <= 2.2
    assert pose[2] < 0.0  # the body turned right with the head


def travelling_east():
    """A machine exploring, 3 m from its viewpoint straight east, since t = 0."""
    logic = Logic()
    e = logic.mem.explore
    e.phase, e.goal, e.path = "travel", (3.0, 0.0), [(0.0, 0.0), (3.0, 0.0)]
    e.best_m, e.best_t, e.travel_t, e.checked_t = 3.0, 0.0, 0.0, 0.0
    logic.head.state = "explore"
    return logic, e


def test_a_viewpoint_with_no_progress_is_given_up_and_not_tried_again_for_a_while():
    logic, e = travelling_east()
    logic.mem.last_seen_t = None
    logic.step(tick_inputs((0.0, 0.0, 0.0), 0.0, open_grid()), 8.5)  # 8.5 s > explore_stuck_s
    assert e.failed == [((3.0, 0.0), 8.5)] and e.visited == [] and e.phase == "look"
    retry = PARAMS["explore_retry_s"]
    assert e.excluded(8.5 + retry - 0.1, retry) == [(3.0, 0.0)]
    assert e.excluded(8.5 + retry, retry) == []  # the map has grown since: worth a new try


def test_progress_is_the_way_left_along_the_path_not_the_straight_distance():
    # round a block: the path first leads away from the goal at (2, 0)
    path = [(0.0, 0.0), (0.0, 1.0), (2.0, 1.0), (2.0, 0.0)]
    assert gridplan.path_remaining(path, (0.0, 0.0)) == pytest.approx(4.0)
    # 0.8 m up the first leg: farther from the goal in a straight line, 0.8 m nearer by the way
    assert gridplan.path_remaining(path, (0.0, 0.8)) == pytest.approx(0.2 + 3.0)
    assert math.dist((0.0, 0.8), (2.0, 0.0)) > math.dist((0.0, 0.0), (2.0, 0.0))


def test_a_stop_holding_the_travel_gives_the_viewpoint_up_and_remembers_what_the_ring_met():
    logic, e = travelling_east()
    logic.reset(overrides={"explore_backup_s": 0.0})  # no back-off (the next test)
    e = logic.mem.explore
    e.phase, e.goal, e.path = "travel", (3.0, 0.0), [(0.0, 0.0), (3.0, 0.0)]
    e.best_m, e.best_t, e.travel_t, e.checked_t = 3.0, 0.0, 0.0, 0.0
    logic.head.state = "explore"
    inputs = tick_inputs((0.0, 0.0, 0.0), 0.0, open_grid())
    ranges = np.full(8, np.nan)
    ranges[0] = 0.10  # someone 10 cm in front: inside stop_m, not in the map
    inputs["ultrasonic/ranges"]["ranges_m"] = ranges
    t = 0.0
    while e.phase == "travel" and t < 3.0:
        out = logic.step(inputs, t)
        assert out["cmd/drive"]["v"] == 0.0  # the obstacle's speed cap, the ring's stop
        t = round(t + 0.1, 6)
    assert t - 0.1 == pytest.approx(PARAMS["explore_held_s"], abs=0.11)
    assert e.failed and e.failed[0][0] == (3.0, 0.0)
    ((bump, _),) = e.bumps
    assert bump == pytest.approx((PARAMS["explore_radius_m"] + 0.10, 0.0))
    # plans keep off it: the cells round it are blocked on the grid planned on
    g = explore.coarse(logic.context(inputs, t))
    assert g.blocked[g.cell_of(bump)[1], g.cell_of(bump)[0]]
    later = logic.context(inputs, t + PARAMS["explore_bump_s"])
    g = explore.coarse(later)
    assert not g.blocked[g.cell_of(bump)[1], g.cell_of(bump)[0]]


def test_a_travel_held_nose_to_an_echo_backs_off_once_then_plans_again():
    # 10 cm from someone ahead, nothing behind: held 1 s, it backs straight off for
    # explore_backup_s (1.5 s) at explore_backup_v, then plans again from where it stands;
    # the pose is this test's input and stays, so the one there is is boxed in by what the
    # ring met (0.35 m ahead, kept 0.45 m off): no way, the goal is given up
    logic, e = travelling_east()
    inputs = tick_inputs((0.0, 0.0, 0.0), 0.0, open_grid())
    ranges = np.full(8, np.nan)
    ranges[0] = 0.10
    inputs["ultrasonic/ranges"]["ranges_m"] = ranges
    t, backing = 0.0, []
    while e.phase == "travel" and t < 6.0:
        out = logic.step(inputs, t)
        if out["cmd/drive"]["v"] < 0.0:
            backing.append(t)
        t = round(t + 0.1, 6)
    hold, backup = PARAMS["explore_held_s"], PARAMS["explore_backup_s"]
    assert backing[0] == pytest.approx(hold, abs=0.11)
    assert backing[-1] - backing[0] == pytest.approx(backup - 0.1, abs=0.11)
    assert e.backups == 1 and e.failed[0][0] == (3.0, 0.0)
    assert t - 0.1 == pytest.approx(hold + backup, abs=0.11)
    back = np.full(8, np.nan)
    back[4] = 0.3  # a wall 0.3 m behind: no back-off, given up at the first hold
    logic, e = travelling_east()
    inputs = tick_inputs((0.0, 0.0, 0.0), 0.0, open_grid())
    inputs["ultrasonic/ranges"]["ranges_m"] = np.where(np.isnan(back), ranges, back)
    t = 0.0
    while e.phase == "travel" and t < 3.0:
        assert logic.step(inputs, t)["cmd/drive"]["v"] == 0.0
        t = round(t + 0.1, 6)
    assert e.backups == 0 and t - 0.1 == pytest.approx(hold, abs=0.11)


def test_a_travel_a_stop_held_is_planned_again_before_its_viewpoint_is_given_up():
    # the map's stop has held it since t = 0 (a wall's corner the pursuit cut; the ring
    # met nothing ahead, so nothing is remembered): once 0.3 m (explore_replan_moved_m)
    # from where it began or last replanned, planned again from where it stands, at most
    # explore_replans (2) times, each hold counted from the last replan; then given up
    logic, e = travelling_east()
    e.replan_xy = (-0.5, 0.0)  # it began 0.5 m back
    e.path = [(-0.5, 0.0), (0.0, 1.0), (3.0, 1.0), (3.0, 0.0)]  # a stale way round
    here = tick_inputs((0.0, 0.0, 0.0), 0.0, open_grid())
    logic.mem.stop_t = 0.0
    ctx = logic.context(here, 1.0)
    assert explore.stop_held(ctx) and explore.replan_held(ctx)
    assert (e.replans, e.replan_t, e.replan_xy, e.goal) == (1, 1.0, (0.0, 0.0), (3.0, 0.0))
    assert gridplan.path_length(e.path) == pytest.approx(3.0, abs=0.15)  # straight there now
    assert not explore.stop_held(logic.context(here, 1.5))  # counted from the replan
    ctx = logic.context(here, 2.0)
    assert explore.stop_held(ctx) and not explore.replan_held(ctx)  # held where replanned
    on = tick_inputs((0.4, 0.0, 0.0), 0.0, open_grid())
    assert explore.replan_held(logic.context(on, 2.0)) and e.replans == 2
    farther = tick_inputs((0.8, 0.0, 0.0), 0.0, open_grid())
    assert not explore.replan_held(logic.context(farther, 3.0))  # spent
    logic.step(farther, 3.0)
    assert e.failed == [((3.0, 0.0), 3.0)] and e.phase == "look"
    explore.begin_travel(e, 4.0, (0.8, 0.0))  # the next travel may be replanned as often
    assert (e.replans, e.replan_t, e.replan_xy) == (0, -math.inf, (0.8, 0.0))


def test_paths_keep_off_walls_through_the_clearance_band():
    # a wall along y = 0 (row 0) of a 2 m x 1 m grid of 10 cm cells; from (0.15, 0.45)
    # to (1.85, 0.45) the straight row 4 lies in the band; with a cost the path bows out
    lethal = np.zeros((10, 20), dtype=bool)
    lethal[0, :] = True
    unknown = np.zeros_like(lethal)
    blocked = gridplan.inflate(lethal, 2.5)
    near = gridplan.inflate(lethal, 5.5) & ~blocked
    g = Coarse((0.0, 0.0), 0.1, lethal, unknown, blocked, near)
    cheap = gridplan.path_to(g, (0.15, 0.45), (18, 4), 2.0, 0.0)
    kept = gridplan.path_to(g, (0.15, 0.45), (18, 4), 2.0, 2.0)
    assert max(y for _, y in cheap) == pytest.approx(0.45)  # straight along the band
    assert max(y for _, y in kept) >= 0.65  # out of the band, 0.2 m farther off the wall
    assert gridplan.step_penalty(g, 2.0, 2.0)[4, 5] == 2.0
    assert gridplan.step_penalty(g, 2.0, 2.0)[8, 5] == 0.0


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


def marker_travel_given_up_by(move: bool, seconds: float = 12.0) -> float | None:
    """Exploring at (0, 0): her marker shows every other second, along a gaze 0.6 rad left
    and then 0.6 rad right in turn (each a new standpoint 1 m along it). The body stays
    where it is (move False) or drives 0.4 m/s along +x. When was a viewpoint given up?"""
    logic = Logic()
    logic.head.state = "explore"
    logic.mem.explore.phase = "look"
    pose = [0.0, 0.0, 0.0]
    for k in range(int(seconds / 0.1)):
        t = 5.0 + 0.1 * k
        head = 0.6 if (k // 10) % 2 == 0 else -0.6
        inputs = glimpse_inputs(tuple(pose), head, open_grid()) if k % 20 < 10 else None
        logic.step(inputs or tick_inputs(tuple(pose), head, open_grid()), t)
        if logic.mem.explore.failed:
            return t - 5.0
        if move:
            pose[0] += 0.04
    return None


def test_a_marker_travel_that_switches_standpoints_without_coming_nearer_is_given_up():
    """Each glimpse plans to a new standpoint; the travel's clocks go on across them, so
    `explore_stuck_s` (8 s) of no progress gives it up (fresh room hidden-start-9127-81
    turned between two for 220 s). Driving on, it comes nearer each in turn: not given up."""
    given_up = marker_travel_given_up_by(move=False)
    assert given_up is not None and 8.0 <= given_up <= 9.5
    assert marker_travel_given_up_by(move=True) is None


def test_her_marker_without_a_map_creeps_as_the_scan_does():
    """No grid: straight ahead at `creep_v` (0.15 m/s, nothing in front), head centred."""
    logic = Logic()
    ctx = logic.context(glimpse_inputs((0.0, 0.0, 0.0), 0.0, None), 5.0)
    explore.explore_glimpse(ctx)
    assert logic.mem.explore.kind != "marker"
    assert ctx.head_target == 0.0 and ctx.scan_v == pytest.approx(0.15)


def test_suspect_cells_see_the_body_past_no_lethal_cell():
    # 1 m cells; a body at (5.5, 5.5); a sofa down column 4, rows 3-7, west of it
    lethal = np.zeros((10, 10), dtype=bool)
    lethal[3:8, 4] = True
    g = coarse_of(lethal)
    cells = set(gridplan.suspect_cells(g, (5.5, 5.5), (1.2, 3.0), 0.15))
    assert (7, 5) in cells  # 2 m east: nothing between
    assert (5, 8) in cells  # 3 m north, along x = 5.5
    assert (2, 5) not in cells  # 3 m west, behind the sofa
    assert (6, 5) not in cells  # 1 m: nearer than the zone
    assert (4, 3) not in cells  # the sofa's own cell: the body cannot stand there


def suspect_tick(pose, head, grid, her_xy):
    """The tick's inputs, the locker reporting her body (chest hidden) while she lies within
    the camera's 70 deg field."""
    inputs = tick_inputs(pose, head, grid)
    r, bearing = math.dist(pose[:2], her_xy), 0.0
    a = math.atan2(her_xy[1] - pose[1], her_xy[0] - pose[0]) - pose[2] - head
    bearing = math.atan2(math.sin(a), math.cos(a))
    seen = abs(bearing) < math.radians(35)
    inputs["locker/subject"] = {
        **subject(),
        "suspects": [{"id": 4, "bearing": bearing, "range_m": r}] if seen else [],
    }
    return inputs


def test_a_body_behind_a_sofa_draws_the_search_to_where_its_chest_shows():
    # she 3 m ahead behind a sofa 2 m wide at x = 2.0-2.1; the room's east unknown beyond
    # 4 m (a frontier the other way would do as well without her)
    grid = open_grid(unknown_east_of_m=4.0)
    cells = grid["cells"]
    cells[int(4.0 / 0.05) : int(6.0 / 0.05), int(7.0 / 0.05) : int(7.1 / 0.05)] = LETHAL
    her = (3.0, 0.0)
    logic = Logic()
    pose, head, t = [0.0, 0.0, 0.0], 0.0, 0.0
    gazes = []
    for _ in range(300):
        out = logic.step(suspect_tick(tuple(pose), head, grid, her), t)
        drive, turn = out["cmd/drive"], out["cmd/turntable"]
        head = perfect_step(pose, head, drive, turn)
        t += 0.1
        e = logic.mem.explore
        if e.phase == "travel":
            gazes.append((e.kind, e.goal, pose[2] + head, tuple(pose)))
    kind, goal, *_ = gazes[0]
    assert kind == "suspect"
    assert 1.2 <= math.dist(goal, her) <= 3.0 + 0.1
    assert abs(goal[1]) > 1.0 or goal[0] > 2.1  # round the sofa's end, or past it
    # the head holds her place while it drives there (once the first turn is done)
    first = [g for g in gazes if g[1] == goal]
    for _, _, gaze, p in first[len(first) // 2 :]:
        want = math.atan2(her[1] - p[1], her[0] - p[0])
        assert abs(math.atan2(math.sin(gaze - want), math.cos(gaze - want))) < math.radians(20)


def test_a_suspects_standpoint_given_up_leads_to_the_next_at_once():
    """Travelling to a standpoint round a body whose chest is hidden (at (3, 2)), no
    progress for explore_stuck_s: the next standpoint round it is driven to on that tick,
    no look round first; any other kind of viewpoint given up starts a look."""
    for kind, phase in (("suspect", "travel"), ("frontier", "look")):
        logic, e = travelling_east()
        logic.mem.last_seen_t = None
        e.kind, e.suspects = kind, [((3.0, 2.0), 8.0)]
        e.target = (3.0, 2.0) if kind == "suspect" else None
        logic.step(tick_inputs((0.0, 0.0, 0.0), 0.0, open_grid()), 8.5)
        assert e.failed[0] == ((3.0, 0.0), 8.5)
        assert e.phase == phase, kind
        if kind == "suspect":
            assert e.kind == "suspect" and e.goal != (3.0, 0.0)
            assert 1.2 <= math.dist(e.goal, (3.0, 2.0)) <= 3.0 + 0.1


def test_a_travel_arc_turns_in_place_before_an_echo_within_its_margin():
    """Travelling at 0.3 m/s straight on, the body's disc (0.25 m) is carried to (0.15, 0) in
    the 0.5 s horizon; an echo at (0.4, 0.29) is then 0.383 m off: within 0.25 + 0.15 (an
    axis echo where the map has seen the place), not within 0.25 + 0.1 (a spread copy)."""
    from services.statemachine.context import Ctx

    logic = Logic()
    point = np.array([[0.4, 0.29]])
    for margin, meets in ((0.15, True), (0.1, False)):
        ctx = Ctx(t=1.0, p=logic.p, mem=logic.mem, pose=(0.0, 0.0, 0.0))
        ctx.scan_v, ctx.scan_w = 0.3, 0.0
        ctx.mem.echoes = [(0.5, 0.5, point, np.array([margin]), np.zeros(1, bool))]
        assert explore.arc_meets_echo(ctx) is meets


def test_a_travel_blocked_by_an_echo_takes_the_arc_of_the_fan_that_passes_it():
    """An echo 0.493 m off at (0.4, 0.29), left ahead: the straight arc to the carrot at
    (1, 0) at 0.3 m/s ends at (0.15, 0), 0.383 m from it, inside the body's 0.25 m and the
    echo's 0.15 m; the fan at half speed (0.15 m/s) ends its straight arc at (0.075, 0),
    0.436 m off, and that arc comes nearest the carrot. With the echo dead ahead no arc
    comes nearer the carrot and passes it: a turn in place."""
    from services.statemachine.context import Ctx

    logic = Logic()
    for echo, moves in (((0.4, 0.29), True), ((0.3, 0.0), False)):
        ctx = Ctx(t=1.0, p=logic.p, mem=logic.mem, pose=(0.0, 0.0, 0.0))
        ctx.scan_v, ctx.scan_w = 0.3, 0.0
        ctx.mem.echoes = [(0.5, 0.5, np.array([echo]), np.array([0.15]), np.zeros(1, bool))]
        assert explore.arc_meets_echo(ctx)
        explore.pass_obstruction(ctx, (1.0, 0.0))
        if moves:
            assert (ctx.scan_v, ctx.scan_w) == (0.15, 0.0)
            assert not explore.arc_meets(ctx, ctx.scan_v, ctx.scan_w)
        else:
            assert (ctx.scan_v, ctx.scan_w) == (0.0, 0.0)


def test_a_travel_arc_into_a_mapped_cell_takes_the_arc_of_the_fan_that_passes_it():
    """A jamb cell left ahead, centre (0.275, 0.225): the straight arc to the carrot at
    0.4 m/s carries the body (0.25 m, with the map's 0.04 m margin) to (0.2, 0), 0.237 m
    from it, and the map's stop would hold it at once (a 0.85 m door, fresh room
    hidden-start-9118-147: every travel through it given up, held by a stop). The travel
    takes an arc of the fan that passes the cell and comes nearer the carrot instead."""
    from services.statemachine import pursuit
    from services.statemachine.context import Ctx

    logic, e = travelling_east()
    grid = open_grid()
    grid["cells"][104, 105] = LETHAL  # row y in [0.20, 0.25), column x in [0.25, 0.30)
    ctx = Ctx(t=1.0, p=logic.p, mem=logic.mem, pose=(0.0, 0.0, 0.0), grid=grid)
    ctx.ranges = np.full(8, np.nan)
    assert pursuit.sweep_hits(grid, ctx.pose, logic.p["explore_v"], 0.0, logic.p)
    explore.drive_path(ctx)
    assert ctx.scan_v > 0.0 and ctx.scan_w < 0.0  # round the cell, on its right
    assert not pursuit.sweep_hits(grid, ctx.pose, ctx.scan_v, ctx.scan_w, logic.p)
