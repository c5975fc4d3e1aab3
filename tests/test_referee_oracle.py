"""The oracle in rooms whose shortest route is known by hand."""

import heapq
import math
from pathlib import Path

import numpy as np
import pytest

from services.referee import oracle
from services.referee.scenario import Obstacle, Person, Scenario, load_scenario

ROOM = ((0.0, 0.0), (9.0, 0.0), (9.0, 7.0), (0.0, 7.0))


def person(pid, x, y, role="decoy", path=()):
    return Person(pid, role, (x, y, math.pi), 0.15, 1.1, tuple(path), 0.4, 0.0)


def scene(persons, obstacles=(), room=ROOM, robot=(1.5, 3.5, 0.0)):
    return Scenario(
        "t", "", 60.0, 1, 0, "carmi", tuple(room), 2.4, robot, 0.0,
        tuple(persons), tuple(obstacles), None, None, 0, "t.toml",
    )  # fmt: skip


def box(cx, cy, sx, sy, z=(0.0, 1.0), yaw=0.0):
    return Obstacle("box", (cx, cy), (sx, sy), yaw, None, z)


def test_point_segment_distance_by_hand():
    a, b = np.array([0.0, 0.0]), np.array([2.0, 0.0])
    assert oracle.point_segment_distance(np.array([1.0, 1.0]), a, b) == pytest.approx(1.0)
    assert oracle.point_segment_distance(np.array([3.0, 4.0]), a, b) == pytest.approx(
        math.hypot(1, 4)
    )


def test_segment_distance_crossing_and_apart():
    o, x = np.array([0.0, 0.0]), np.array([2.0, 2.0])
    assert oracle.segment_segment_distance(o, x, np.array([0.0, 2.0]), np.array([2.0, 0.0])) == 0.0
    d = oracle.segment_segment_distance(
        o, np.array([2.0, 0.0]), np.array([0.0, 1.0]), np.array([2.0, 1.5])
    )
    assert d == pytest.approx(1.0)


def test_point_in_polygon_l_shape():
    l_room = np.array([[0, 0], [6, 0], [6, 3], [3, 3], [3, 6], [0, 6]], dtype=float)
    inside = oracle.point_in_polygon(np.array([[1.0, 1.0], [4.0, 4.0], [1.0, 5.0]]), l_room)
    assert inside.tolist() == [True, False, True]
    assert oracle.reflex_vertices(l_room).tolist() == [[3.0, 3.0]]
    assert oracle.signed_area(l_room) == pytest.approx(27.0)


def test_empty_room_is_the_straight_line_to_the_zone():
    # subject 5.3 m ahead: the robot stops as soon as it is 3 m from her
    length = oracle.oracle_length(scene([person("c", 6.8, 3.5, "subject")]))
    assert length == pytest.approx(2.3, abs=0.01)


def test_start_inside_zone_costs_nothing():
    assert oracle.oracle_length(scene([person("c", 4.0, 3.5, "subject")])) == 0.0


def test_the_subject_final_position_counts():
    walker = person("c", 4.0, 3.5, "subject", path=[(4.0, 3.5), (7.8, 3.5)])
    assert oracle.oracle_length(scene([walker])) == pytest.approx(7.8 - 1.5 - 3.0, abs=0.01)


def test_round_a_low_pillar_tangent_arc_tangent():
    # pillar radius 0.5 + robot 0.25: circle of 0.75 round (3, 3.5); subject at (8.5, 3.5).
    # Route: tangent from the start, arc, tangent toward her, stop 3 m from her.
    pillar = Obstacle("cylinder", (3.0, 3.5), None, 0.0, 0.5, (0.0, 0.5))
    r, d1, d2 = 0.75, 1.5, 5.5
    arc = r * ((math.pi - math.acos(r / d1)) - math.acos(r / d2))
    expected = math.sqrt(d1**2 - r**2) + arc + math.sqrt(d2**2 - r**2) - 3.0
    length = oracle.oracle_length(scene([person("c", 8.5, 3.5, "subject")], [pillar]))
    assert length == pytest.approx(expected, rel=0.01)
    assert length > 5.5 - 3.0 + 0.1  # the detour is real


def test_thin_wall_is_gone_round_by_its_end():
    # a 2 m wall across the line, low enough to see over: the route bends round an end.
    wall = box(3.0, 3.5, 0.1, 2.0, z=(0.0, 0.5))
    length, path = oracle.oracle_path(scene([person("c", 8.5, 3.5, "subject")], [wall]))
    corner = np.array([2.95, 4.5])  # the near end's robot-side corner
    lower = np.linalg.norm(corner - [1.5, 3.5]) + np.linalg.norm(corner - [8.5, 3.5]) - 3.0
    assert lower < length < lower + 0.25 * math.pi / 2 + 0.1 + 0.05
    assert len(path) >= 3 and abs(path[1][1] - 3.5) > 1.0  # it bent at a wall end


def test_a_tall_wall_that_hides_her_costs_more_than_a_low_one():
    subject = person("c", 6.0, 3.5, "subject")
    low = oracle.oracle_length(scene([subject], [box(4.5, 3.5, 0.2, 1.0, z=(0.0, 0.5))]))
    tall = oracle.oracle_length(scene([subject], [box(4.5, 3.5, 0.2, 1.0, z=(0.0, 2.0))]))
    assert low == pytest.approx(1.5, abs=0.01)  # nothing in the way: 4.5 m to 3 m
    assert tall > low + 0.2


def test_a_table_top_does_not_hide_her_but_stops_the_body():
    subject = person("c", 6.8, 3.5, "subject")
    table = box(3.0, 3.5, 1.0, 1.0, z=(0.7, 0.75))
    assert oracle.oracle_length(scene([subject], [table])) > 2.3 + 0.1
    shelf = box(3.0, 3.5, 1.0, 1.0, z=(1.5, 2.0))  # above the body: no detour
    assert oracle.oracle_length(scene([subject], [shelf])) == pytest.approx(2.3, abs=0.01)


def test_walled_in_subject_is_unreachable():
    pen = [box(7.0, 5.0, 4.0, 0.2), box(7.0, 2.0, 4.0, 0.2), box(5.0, 3.5, 0.2, 3.2)]
    assert oracle.oracle_length(scene([person("c", 7.5, 3.5, "subject")], pen)) == math.inf


def test_robot_spawned_in_a_box_is_unreachable():
    assert (
        oracle.oracle_length(scene([person("c", 7.5, 3.5, "subject")], [box(1.5, 3.5, 1, 1)]))
        == math.inf
    )


def test_l_shaped_room_goes_round_the_inner_corner():
    l_room = ((0, 0), (6, 0), (6, 3), (3, 3), (3, 6), (0, 6))
    subject = person("c", 1.5, 5.5, "subject")
    length, path = oracle.oracle_path(scene([subject], room=l_room, robot=(5.5, 1.5, 0.0)))
    corner = np.array([3.0, 3.0])
    lower = np.linalg.norm(corner - [5.5, 1.5])  # at the corner she is in sight, 2.9 m off
    assert np.linalg.norm(corner - [1.5, 5.5]) < 3.0
    assert lower * 0.8 < length < lower + 0.3


def test_oracle_finds_a_way_through_clutter():
    obs = [box(3.25, 3.5, 1.0, 1.0)] + [
        box(4.5 + 0.4 * k, 5.2 - 0.3 * k, 0.4, 0.4) for k in range(6)
    ]
    people = [person("c", 6.5, 3.5, "subject"), person("d1", 6.5, 4.2), person("d2", 6.2, 2.8)]
    length = oracle.oracle_length(scene(people, obs))
    assert math.isfinite(length) and length > 2.0


def test_side_oracle_closes_one_side_of_an_off_centre_wall():
    # the wall reaches 2 m left of the line and 1 m right: going right is shorter
    wall = box(3.0, 4.0, 0.1, 3.0, z=(0.0, 0.5))
    sc = scene([person("c", 8.5, 3.5, "subject")], [wall])
    assert oracle.first_blocking(sc) == wall
    plain = oracle.oracle_length(sc)
    right = oracle.side_oracle_length(sc, "right")
    left = oracle.side_oracle_length(sc, "left")
    assert right == pytest.approx(plain, abs=1e-9)
    # by hand, round the robot-side corners: the left end is 1 m farther from the line
    lo = math.dist((1.5, 3.5), (2.95, 5.5)) + math.dist((2.95, 5.5), (8.5, 3.5)) - 3.0
    assert lo < left < lo + 0.25 * math.pi / 2 + 0.15
    assert left > right + 1.0


def test_side_oracle_without_blocking_obstacle_is_the_oracle():
    sc = scene([person("c", 6.8, 3.5, "subject")], [box(3.0, 6.0, 0.5, 0.5)])
    assert oracle.first_blocking(sc) is None
    assert oracle.side_oracle_length(sc, "left") == pytest.approx(2.3, abs=0.01)


# ---------------------------------------------------------------- the shipped scenarios

SCENARIO_DIR = Path(oracle.__file__).parent / "scenarios"
PAPER_SIDES = {
    "empty": None,
    "uniform-clear": "left",
    "uniform-scatter-left": "right",
    "uniform-scatter-right": "left",
    "nonuniform-clear": "right",
    "nonuniform-scatter-left": "right",
    "nonuniform-scatter-right": "left",
    "local-minimum": None,
}


def shipped():
    return sorted(SCENARIO_DIR.rglob("*.toml"))


def test_every_paper_scenario_is_shipped_with_its_side():
    assert {p.stem for p in SCENARIO_DIR.glob("*.toml")} == set(PAPER_SIDES)  # the paper suite
    extra = {p.stem for p in (SCENARIO_DIR / "extra").glob("*.toml")}
    assert extra >= {"calibration", "moving-subject"}
    for name, side in PAPER_SIDES.items():
        sc = load_scenario(SCENARIO_DIR / f"{name}.toml")
        assert sc.name == name
        assert sc.expect_first_verdict == side and sc.expect_outcome == "success"
        assert len(sc.persons) == 3
        gap = math.dist(sc.robot_pose[:2], oracle.final_position(sc.subject))
        assert 4.5 <= gap <= 6.5  # the paper spawns the robot about 5 m away


@pytest.mark.parametrize("path", shipped(), ids=lambda p: p.stem)
def test_every_shipped_scenario_has_a_finite_oracle(path):
    sc = load_scenario(path)
    assert math.isfinite(oracle.oracle_length(sc))


@pytest.mark.parametrize("name", [n for n in PAPER_SIDES if n != "empty"])
def test_paper_obstacles_block_the_straight_line(name):
    # the standpoint straight ahead is not reachable straight: pathfinding must happen
    sc = load_scenario(SCENARIO_DIR / f"{name}.toml")
    straight = math.dist(sc.robot_pose[:2], oracle.final_position(sc.subject)) - 3.0
    assert oracle.oracle_length(sc) > straight + 0.2


@pytest.mark.parametrize("name", [n for n, side in PAPER_SIDES.items() if side])
def test_the_paper_side_is_the_shorter_route_in_each_layout(name):
    sc = load_scenario(SCENARIO_DIR / f"{name}.toml")
    chosen = oracle.side_oracle_length(sc, sc.expect_first_verdict)
    other = oracle.side_oracle_length(sc, "left" if sc.expect_first_verdict == "right" else "right")
    if name == "uniform-clear":  # the paper: both ways about equal (3.029 vs 3.005 m)
        assert chosen == pytest.approx(other, rel=0.02)
    else:
        assert chosen < 0.9 * other


def grid_route_length(sc, h=0.1, r=0.25):
    """Independent reference: 16-connected Dijkstra over free grid cells to a good one.

    It can only be longer than the true shortest (grid directions, snapping), bar a few
    centimetres of corner cutting between cells checked only at their centres.
    """
    world = oracle.body_world(sc)
    lo, hi = np.min(sc.room, axis=0), np.max(sc.room, axis=0)
    xs, ys = np.arange(lo[0], hi[0] + h / 2, h), np.arange(lo[1], hi[1] + h / 2, h)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pts = np.stack([gx.ravel(), gy.ravel()], 1)
    free = (oracle.point_clearance(world, pts) >= r).reshape(gx.shape)
    good = oracle.good_standpoints(world, sc, pts, r, (2.0, 3.0), 0.9).reshape(gx.shape)
    i0 = int(round((sc.robot_pose[0] - lo[0]) / h))
    j0 = int(round((sc.robot_pose[1] - lo[1]) / h))
    moves = [(a, b) for a in range(-2, 3) for b in range(-2, 3) if math.gcd(a, b) == 1]
    dist = {(i0, j0): 0.0}
    heap = [(0.0, i0, j0)]
    while heap:
        d, i, j = heapq.heappop(heap)
        if good[i, j]:
            return d
        for a, b in moves:
            u, v = i + a, j + b
            mid = (i + a // 2, j + b // 2) if abs(a) == 2 or abs(b) == 2 else (u, v)
            inside = 0 <= u < len(xs) and 0 <= v < len(ys)
            if (
                inside
                and free[u, v]
                and free[mid]
                and d + h * math.hypot(a, b) < dist.get((u, v), math.inf)
            ):
                dist[(u, v)] = d + h * math.hypot(a, b)
                heapq.heappush(heap, (dist[(u, v)], u, v))
    return math.inf


@pytest.mark.parametrize("name", ["nonuniform-scatter-right", "local-minimum"])
def test_oracle_is_never_beaten_by_a_grid_search(name):
    sc = load_scenario(SCENARIO_DIR / f"{name}.toml")
    best = oracle.oracle_length(sc)
    grid = grid_route_length(sc)
    assert best <= grid + 0.05  # nothing shorter was missed
    assert grid < best * 1.1  # and the grid finds a route of about the same length
