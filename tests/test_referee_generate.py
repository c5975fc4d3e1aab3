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


# ---- --category: rooms drawn like real homes (services/referee/homes.py)

# sha256 of the rooms the generator wrote before --category existed (at b3d441a): the
# default category must keep them byte for byte
OLD_ROOMS = {
    (5, 0): "825a3dac3728204fd95b09d869ac48d7df3535348af7e1fc4616bb4bad027098",
    (5, 1): "4acfb502a5608d9e4fa96160016ca5aab49a4495c3ae7b3a5763d479d592469e",
    (5, 2): "8775cc0696f60357265ed753134178fe0ba1f9f4a3989986c8d657c9938a005d",
    (5, 3): "da292e9629abebbaca8a2b2cde77a0b2616ff9f02fc7cbcaae2e2ada20b5c5cb",
    (1002, 0): "5270001c47c639e8253913da0a5e6806164d82ee56340dd7795740399db36e8a",
    (1002, 1): "598f4fe9c3acce40f49cc4ab8b8cbf0763e8728e651250cd74029a4fc34fa218",
}


def test_the_default_category_keeps_the_old_rooms_byte_for_byte(rooms, tmp_path):
    import hashlib

    def digest(path):
        return hashlib.sha256(path.read_bytes()).hexdigest()

    for k, path in enumerate(rooms):
        assert digest(path) == OLD_ROOMS[(5, k)], path.name
    for path in generate.generate_rooms(tmp_path, 2, seed=1002, category="default"):
        assert digest(path) == OLD_ROOMS[(1002, int(path.stem.split("-")[-1]))], path.name


@pytest.fixture(scope="module")
def hidden(tmp_path_factory):
    return generate.generate_rooms(tmp_path_factory.mktemp("hidden"), 4, 9, "hidden-start")


def test_hidden_starts_hold_every_sub_kind_out_of_the_depth_view(hidden):
    from services.referee import homes

    kinds = []
    for path in hidden:
        sc = load_scenario(path)
        kind = sc.description.split("(")[1].split(")")[0]
        kinds.append(kind)
        assert homes.reachable(sc)
        _, visible, tracked = homes.start_view(sc, turned=True)
        if kind == "low":  # chest behind the sofa, head above it (her shoulders may show)
            assert not visible[4] and visible[0]
            continue
        assert not homes.start_view(sc, turned=False)[2], path.name  # not tracked at the start
        if kind == "beside":  # seen once the head turns to her
            assert generate.seen_from_start(sc)
        else:
            assert not visible.any() and not tracked
    assert kinds == ["low", "block", "beside", "doorway"]
    assert "hidden-start-9-0" in hidden[0].read_text()
    door = load_scenario(hidden[3])
    assert len(door.room) == 12  # two rooms and a doorway between them


def test_table_rooms_put_a_legless_top_in_the_way(tmp_path):
    from services.referee import homes

    for path in generate.generate_rooms(tmp_path, 2, 9, "table"):
        sc = load_scenario(path)
        tops = [o for o in sc.obstacles if o.z[0] > 0.0 and o.z[1] <= 0.8 + 1e-9]
        assert tops, path.name
        for o in tops:
            assert 0.6 - 1e-9 <= o.z[1] and o.z[1] - o.z[0] == pytest.approx(0.04, abs=2e-3)
        r, s = sc.robot_pose[:2], sc.subject.pose[:2]
        assert any(homes.in_the_way(generate_box(o), r, s) for o in tops)
        assert generate.seen_from_start(sc) and homes.reachable(sc)


def test_the_depth_camera_sees_a_height_from_the_distance_of_its_field_and_range():
    from services.referee import homes

    # eye 0.9 m, 60 deg field: a top at 0.61 m from 0.29 / tan(30 deg) = 0.502 m; a part
    # spanning the eye's height from the least range (0.5 m); 0.2 m above the eye from
    # sqrt(0.5^2 - 0.2^2) = 0.458 m (the range is the longer way round)
    assert homes.near_sight_m(0.9, (0.57, 0.61), 60.0, 0.5) == pytest.approx(0.5023, abs=1e-4)
    assert homes.near_sight_m(0.9, (0.6, 1.0), 60.0, 0.5) == pytest.approx(0.5)
    assert homes.near_sight_m(0.9, (1.1, 1.15), 60.0, 0.5) == pytest.approx(0.4583, abs=1e-4)


def table_top_at(sc, gap_m: float, z=(0.57, 0.61)):
    """sc with one 1.0 x 0.8 m box at heights z, its near side gap_m ahead of the robot."""
    import dataclasses

    from services.referee.scenario import Obstacle

    x, y, yaw = sc.robot_pose
    c = (x + (gap_m + 0.4) * math.cos(yaw), y + (gap_m + 0.4) * math.sin(yaw))
    top = Obstacle("box", c, (0.8, 1.0), yaw, None, z)
    return dataclasses.replace(sc, obstacles=(top,))


def test_a_start_blind_to_a_table_top_is_refused_and_the_room_drawn_again(monkeypatch):
    from services.referee import homes

    sc = parse_scenario(homes.draw_special_room(9528, 25, "table", None))
    assert not homes.blind_start(sc)
    assert homes.blind_start(table_top_at(sc, 0.40))  # the camera sees it from 0.50 m
    assert not homes.blind_start(table_top_at(sc, 0.55))
    assert not homes.blind_start(table_top_at(sc, 0.10, z=(0.0, 0.6)))  # the ring sees it
    assert not homes.blind_start(table_top_at(sc, 0.10, z=(1.3, 1.4)))  # above the body
    monkeypatch.setattr(homes, "blind_start", lambda _sc: False)
    before = parse_scenario(homes.draw_special_room(9528, 25, "table", None))
    monkeypatch.undo()
    assert homes.blind_start(before)  # the room the rule refused: 0.40 m from a top


def generate_box(o) -> dict:
    return {"kind": "box", "center": o.center, "size": o.size, "yaw": o.yaw, "z": o.z}


def test_passage_rooms_leave_one_way_0_7_to_1_0_m_wide(tmp_path):
    paths = generate.generate_rooms(tmp_path, 2, 9, "passage")
    for path, kind in zip(paths, ("wall", "between"), strict=True):
        sc = load_scenario(path)
        assert f"passage ({kind})" in sc.description
        poly = np.asarray(sc.room)
        row = [o for o in sc.obstacles[: 2 if kind == "between" else 1]]
        axis = 0 if row[0].size[0] < row[0].size[1] else 1  # the row runs along 1 - axis
        span = poly.max(axis=0)[1 - axis]
        ends = sorted(
            e for o in row for e in (o.center[1 - axis] - o.size[1 - axis] / 2,
                                     o.center[1 - axis] + o.size[1 - axis] / 2)
        )  # fmt: skip
        inner = [b - a for a, b in zip(ends[1::2], ends[2::2], strict=False)]
        gaps = [ends[0], *inner, span - ends[-1]]
        wide = [g for g in gaps if g > 0.1]
        assert len(wide) == 1 and 0.7 - 1e-3 <= wide[0] <= 1.0 + 1e-3, (path.name, gaps)
        assert generate.seen_from_start(sc)


def test_a_mixed_batch_takes_each_category_in_turn(tmp_path):
    paths = generate.generate_rooms(tmp_path, 4, 9, "mixed")
    assert [p.stem for p in paths] == ["room-9-0", "table-9-1", "passage-9-2", "hidden-start-9-3"]
    assert paths[3].read_text() == generate.draw_room(9, 3, "hidden-start")  # doorway
    assert paths[0].read_text() == generate.draw_room(9, 0)
    with pytest.raises(ValueError, match="unknown category"):
        generate.generate_rooms(tmp_path, 1, 9, "attic")


UNREACHABLE = """
name = "walled-in"
time_limit_s = 3
trials = 1
[room]
polygon = [[0, 0], [8, 0], [8, 6], [0, 6]]
[robot]
pose = [1.5, 3.0, 0.0]
[[person]]
id = "child"
role = "subject"
pose = [6.0, 3.0, 3.14]
[[obstacle]]
kind = "box"
center = [4.5, 3.0]
size = [0.2, 5.9]
z = [0.0, 2.4]
[expect]
outcome = "success"
"""


def test_a_subject_that_can_never_be_reached_is_refused_yet_runs_to_timeout():
    from services.referee import homes
    from tests.busutil import run_once

    sc = parse_scenario(UNREACHABLE)  # a full-height wall of furniture, no way round
    assert not homes.reachable(sc)
    assert not homes.acceptable(sc, "hidden-start", "block")
    run, _ = run_once(sc)
    trial = run.result["trials"][0]
    assert trial["outcome"] == "timeout" and "message" not in trial
    assert trial["oracle_m"] is None and trial["found_s"] is None
