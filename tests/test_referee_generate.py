"""Random rooms: valid, solvable, within their ranges, and the same for the same seed."""

import math

import numpy as np
import pytest

from services.referee import generate, oracle
from services.referee.scenario import load_scenario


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
