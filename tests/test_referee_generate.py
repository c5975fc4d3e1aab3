"""Random rooms: valid, solvable, within their ranges, and the same for the same seed."""

import math

import numpy as np
import pytest

from services.referee import generate, oracle
from services.referee.profile import load_profile
from services.referee.scenario import load_scenario, parse_scenario
from services.referee.world import World


@pytest.fixture(scope="module")
def rooms(tmp_path_factory):
    out = tmp_path_factory.mktemp("rooms")
    return generate.generate_rooms(out, 4, seed=5)


def test_names_and_count(rooms):
    assert [p.name for p in rooms] == [f"room-5-{k}.toml" for k in range(4)]


def test_same_seed_same_files_other_seed_other_files(rooms, tmp_path):
    again = generate.generate_rooms(tmp_path / "a", 4, seed=5)
    assert [p.read_text() for p in again] == [p.read_text() for p in rooms]
    other = generate.generate_rooms(tmp_path / "b", 2, seed=6)
    assert other[0].read_text() != rooms[0].read_text()
    assert "room-6-0" in other[0].read_text()


def test_every_room_loads_within_its_ranges_and_is_solvable(rooms):
    for path in rooms:
        sc = load_scenario(path)
        assert sc.name == path.stem and sc.expect_outcome == "success"
        side = np.ptp(np.asarray(sc.room), axis=0)
        assert (side >= 6.0 - 1e-3).all() and (side <= 10.0 + 1e-3).all()
        assert len(sc.room) in (4, 6)
        assert len(sc.persons) - 1 <= 3 and len(sc.obstacles) <= 8
        gap = math.dist(sc.robot_pose[:2], sc.subject.pose[:2])
        assert 3.5 - 1e-3 <= gap <= 6.0 + 1e-3
        assert math.isfinite(oracle.oracle_length(sc))


def test_polygons_are_rectangles_or_ccw_l_shapes():
    rng = np.random.default_rng(1)
    kinds = set()
    for _ in range(40):
        poly = np.asarray(generate.draw_polygon(rng))
        kinds.add(len(poly))
        assert oracle.signed_area(poly) > 0  # counter-clockwise
        assert poly.min() == pytest.approx(0.0)
        if len(poly) == 6:
            assert len(oracle.reflex_vertices(poly)) == 1  # exactly one inner corner
            w, h = np.ptp(poly, axis=0)
            assert 0.5 * w * h < oracle.signed_area(poly) < 0.91 * w * h
    assert kinds == {4, 6}


def test_obstacle_that_would_cover_the_robot_is_refused():
    room = generate.Room(polygon=[(0, 0), (8, 0), (8, 6), (0, 6)], robot=(2.0, 3.0, 0.0))
    room.persons.append({"id": "child", "role": "subject", "pose": (6.0, 3.0, math.pi)})
    on_robot = {"kind": "box", "center": (2.3, 3.0), "size": (0.4, 0.4), "yaw": 0.0, "z": (0, 1)}
    between = {"kind": "box", "center": (4.0, 3.0), "size": (0.4, 0.4), "yaw": 0.0, "z": (0, 1)}
    through_wall = {"kind": "cylinder", "center": (7.9, 3.0), "radius": 0.3, "z": (0, 1)}
    assert not generate.obstacle_fits(room, on_robot)
    assert generate.obstacle_fits(room, between)
    assert not generate.obstacle_fits(room, through_wall)


def test_walks_keep_off_the_walls_even_round_an_l_corner():
    l_room = np.array([[0, 0], [6, 0], [6, 3], [3, 3], [3, 6], [0, 6]], dtype=float)
    walls = oracle.polygon_edges(l_room)
    rng = np.random.default_rng(3)
    kept = 0
    for _ in range(300):
        s = (float(rng.uniform(0.5, 5.5)), float(rng.uniform(0.5, 2.5)))
        walk = generate.draw_walk(rng, l_room, s, robot=(0.3, 5.7))
        if walk is None:
            continue
        kept += 1
        a, b = np.asarray(walk[0]), np.asarray(walk[1])
        assert 1.0 <= math.dist(a, b) <= 3.0
        assert oracle.segment_segment_distance(a, b, walls[:, 0], walls[:, 1]).min() >= 0.5
    assert kept > 20


HIDDEN_VEST = """
name = "vest-hidden"
time_limit_s = 240
seed = 1
[room]
polygon = [[0, 0], [6.052, 0], [6.052, 5.888], [3.738, 5.888], [3.738, 9.043], [0, 9.043]]
[robot]
pose = [0.681, 2.983, 1.518]
[[person]]
id = "child"
role = "subject"
pose = [1.482, 6.620, -1.787]
[[obstacle]]
kind = "box"
center = [1.062, 4.849]
size = [0.342, 0.882]
z = [0.0, 0.8]
"""
DECOY_IN_FRONT = """
[[person]]
id = "decoy-1"
role = "decoy"
pose = [1.507, 5.984, -1.840]
"""


def test_a_room_whose_decoy_hides_her_vest_from_the_start_is_not_seen():
    # room 67 of seed 1002: a low box on the way and the decoy 0.64 m in front of her leave
    # her chest's centre in the depth camera's sight but only 1 vest LED for the IR camera
    # (airmt needs 2), so she could never be locked; without the decoy 2 show
    alone = parse_scenario(HIDDEN_VEST)
    behind = parse_scenario(HIDDEN_VEST + DECOY_IN_FRONT)
    assert generate.seen_from_start(alone)
    assert not generate.seen_from_start(behind)
    world = World(behind, load_profile(behind.robot_profile), 0)
    world.head = generate.head_toward(world, world.subject_chest())
    assert world.line_of_sight(world.depth_camera_pose()[:3], world.subject_chest(), ("child",))
    assert generate.vest_leds_in_view(world) == 1
