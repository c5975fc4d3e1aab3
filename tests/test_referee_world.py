"""World: plane geometry, limits of motion, people walking, contact and line of sight."""

import math

import numpy as np
import pytest

from services.referee import world as W
from services.referee.profile import load_profile
from services.referee.scenario import parse_scenario

ROOM = """
name = "w"
time_limit_s = 60
[room]
polygon = [[0, 0], [8, 0], [8, 6], [0, 6]]
[robot]
pose = [1.0, 3.0, 0.0]
[[person]]
id = "child"
role = "subject"
pose = [4.0, 3.0, 3.14159]
"""

PROFILE = load_profile()


def world(extra="", seed=0):
    return W.World(parse_scenario(ROOM + extra), PROFILE, seed)


# ---- geometry


def test_signed_area_sign_gives_orientation():
    square = [(0, 0), (2, 0), (2, 2), (0, 2)]
    assert W.polygon_signed_area(square) == 4.0
    assert W.polygon_signed_area(square[::-1]) == -4.0


def test_simple_polygons():
    assert W.polygon_is_simple([(0, 0), (2, 0), (2, 2), (0, 2)])
    assert W.polygon_is_simple([(0, 0), (4, 0), (4, 4), (2, 1), (0, 4)])  # concave
    assert W.polygon_is_simple([(0, 0), (3, 0), (6, 0), (6, 4), (0, 4)])  # a straight corner
    assert not W.polygon_is_simple([(0, 0), (2, 2), (2, 0), (0, 2)])  # bow tie
    assert not W.polygon_is_simple([(0, 0), (2, 0), (1, 0), (1, 1)])  # folds back on itself
    assert not W.polygon_is_simple([(0, 0), (2, 0), (2, 0), (0, 2)])  # repeated corner


def test_segments_intersect_and_touch():
    assert W.segments_intersect((0, 0), (2, 2), (0, 2), (2, 0))
    assert W.segments_intersect((0, 0), (1, 0), (1, 0), (1, 1))  # touching at an end
    assert not W.segments_intersect((0, 0), (1, 0), (0, 1), (1, 1))


def test_point_in_concave_polygon():
    u_shape = [(0, 0), (3, 0), (3, 3), (2, 3), (2, 1), (1, 1), (1, 3), (0, 3)]
    inside = W.point_in_polygon([(0.5, 2), (1.5, 2), (2.5, 2), (1.5, 0.5)], u_shape)
    assert inside.tolist() == [True, False, True, True]


def test_point_segment_distance():
    d = W.point_segment_distance([(1, 1), (3, 0), (-1, 0)], [(0, 0)], [(2, 0)])
    assert d[:, 0] == pytest.approx([1.0, 1.0, 1.0])


def test_point_box_distance_rotated():
    # a 2 x 1 box turned 90 deg: its long side runs along y
    d = W.point_box_distance([(0, 0), (1.5, 0), (0, 2)], (0, 0), (2, 1), math.pi / 2)
    assert d == pytest.approx([0.0, 1.0, 1.0])


def test_ray_segment_hits_at_distance():
    t = W.ray_segment((0, 0), [(1, 0), (-1, 0), (0, 1)], [(3, -1)], [(3, 1)])
    assert t[:, 0].tolist() == [3.0, math.inf, math.inf]


def test_ray_circle_entry_and_exit():
    t_in, t_out = W.ray_circle((0, 0), [(1, 0), (0, 1)], [(5, 0)], [1.0])
    assert (t_in[0, 0], t_out[0, 0]) == (4.0, 6.0)
    assert t_in[1, 0] == math.inf
    t_in, _ = W.ray_circle((5, 0), [(1, 0)], [(5, 0)], [1.0])  # from inside
    assert t_in[0, 0] == 0.0


def test_ray_box_rotated_45():
    # unit-half-size square turned 45 deg: its corner points at the origin, sqrt(2) from centre
    t_in, t_out = W.ray_box((0, 0), [(1, 0)], [(5, 0)], [(1, 1)], [math.pi / 4])
    assert t_in[0, 0] == pytest.approx(5 - math.sqrt(2))
    assert t_out[0, 0] == pytest.approx(5 + math.sqrt(2))
    t_in, _ = W.ray_box((0, 0), [(0, 1)], [(5, 0)], [(1, 1)], [0.0])
    assert t_in[0, 0] == math.inf


def test_segment_meets_prism_by_height():
    assert W.segment_meets_prism((0.4, 0.6), 0.9, 0.9, (0.0, 1.0))
    assert not W.segment_meets_prism((0.4, 0.6), 0.9, 0.9, (0.7, 0.75))  # table top below
    assert not W.segment_meets_prism((1.2, 1.5), 0.0, 0.0, (0.0, 1.0))  # beyond the end


# ---- motion


def test_diff_drive_straight_and_quarter_circle():
    assert W.diff_drive_arc(0, 0, 0, 0.5, 0.0, 2.0) == (1.0, 0.0, 0.0)
    x, y, yaw = W.diff_drive_arc(0, 0, 0, math.pi / 2, math.pi / 2, 1.0)  # radius 1
    assert (x, y, yaw) == pytest.approx((1.0, 1.0, math.pi / 2))


def test_step_respects_acceleration_speed_and_head_limits():
    w = world()
    w.step(2.0, 0.0, 3.0, 10.0, 0.1)
    assert w.v == pytest.approx(0.05)  # 0.5 m/s^2 over 0.1 s
    assert w.head == pytest.approx(math.radians(12.0))  # 120 deg/s over 0.1 s
    assert w.head_rate == pytest.approx(math.radians(120.0))
    for _ in range(30):
        w.step(2.0, 0.0, 3.0, 10.0, 0.1)
    assert w.v == pytest.approx(0.5)
    assert w.head == pytest.approx(math.radians(170.0))
    assert w.t == pytest.approx(3.1)
    w2 = world()
    w2.step(0.0, -9.0, -0.1, 0.5, 0.1)
    assert w2.w == pytest.approx(-0.3)  # 3 rad/s^2
    assert w2.head == pytest.approx(-0.05)  # the command's own rate limit


def test_odometry_drifts_reproducibly():
    a, b = world(seed=3), world(seed=3)
    for _ in range(50):
        a.step(0.3, 0.2, 0.0, 1.0, 0.1)
        b.step(0.3, 0.2, 0.0, 1.0, 0.1)
    assert a.odometry() == b.odometry()
    x, y, yaw, v, w = a.odometry()
    true_dx, true_dy = a.x - 1.0, a.y - 3.0
    assert math.hypot(x - true_dx, y - true_dy) < 0.2  # a few percent of ~1.4 m driven
    assert (x, y) != (true_dx, true_dy)


def test_person_walks_its_path_then_faces_along_the_last_leg():
    sc = parse_scenario(
        ROOM.replace(
            "pose = [4.0, 3.0, 3.14159]",
            "pose = [4.0, 3.0, 3.14159]\npath = [[4, 4], [6, 4]]\nspeed = 0.5\nstart_s = 2.0",
        )
    )
    p = sc.subject
    assert W.person_pose_at(p, 1.0) == (4.0, 3.0, 3.14159)
    assert W.person_pose_at(p, 3.0) == pytest.approx((4.0, 3.5, math.pi / 2))
    assert W.person_pose_at(p, 6.0) == pytest.approx((5.0, 4.0, 0.0))
    assert W.person_pose_at(p, 60.0) == pytest.approx((6.0, 4.0, 0.0))


# ---- contact and sight


def test_collisions_with_wall_box_and_person():
    w = world('\n[[obstacle]]\nkind = "box"\ncenter = [2.0, 1.0]\nsize = [0.5, 0.5]\n')
    assert w.collisions() == []
    assert w.clearance() == pytest.approx(0.75)  # 1 m to the wall x = 0, minus 0.25
    w.x, w.y = 0.2, 3.0
    assert w.collisions() == ["wall"]
    w.x, w.y = 2.0, 1.5
    assert w.collisions() == ["obstacle-0"]
    assert w.clearance() == pytest.approx(0.0)  # disc edge just on the box face y = 1.25
    w.x, w.y = 3.65, 3.0
    assert w.collisions() == ["child"]


def test_a_high_shelf_is_no_collision():
    w = world(
        '\n[[obstacle]]\nkind = "box"\ncenter = [2.0, 1.0]\nsize = [0.5, 0.5]\nz = [1.3, 1.6]\n'
    )
    w.x, w.y = 2.0, 1.0
    assert w.collisions() == []


def test_line_of_sight_blocked_by_box_person_and_wall():
    w = world(
        '\n[[obstacle]]\nkind = "box"\ncenter = [2.5, 3.0]\nsize = [0.4, 0.4]\nz = [0.0, 0.5]\n'
        '\n[[person]]\nid = "d"\nrole = "decoy"\npose = [3.0, 1.0, 0.0]\n'
    )
    eye = (1.0, 3.0, 0.9)
    assert w.line_of_sight(eye, (4.0, 3.0, 0.8), ignore=("child",))  # over the low box
    assert not w.line_of_sight(eye, (4.0, 3.0, 0.0), ignore=("child",))  # into the box
    assert not w.line_of_sight(eye, (4.0, 3.0, 0.8))  # the child's own body
    assert not w.line_of_sight(eye, (5.0, -1.0, 0.8))  # d stands at (3, 1); also a wall
    assert not w.line_of_sight((1.0, 5.0, 0.9), (1.0, 7.0, 0.9))  # through the wall y = 6
    assert w.line_of_sight((1.0, 5.0, 0.9), (1.0, 7.0, 3.0)) is False
    assert w.line_of_sight((1.0, 5.9, 2.5), (1.0, 7.0, 2.6))  # above the 2.4 m walls


def test_subject_in_view_needs_frustum_range_and_sight():
    w = world()
    assert w.subject_in_view()  # 3 m straight ahead
    w.head = math.radians(60)  # 35.3 deg half-FOV: out of the frustum
    assert not w.subject_in_view()
    w.head = 0.0
    w.x = -1.0  # 5 m: beyond 4.5 m
    assert not w.subject_in_view()


def test_strays_are_fixed_by_the_scenario_seed():
    a = world("[ir]\nstrays = 4\n", seed=1)
    b = world("[ir]\nstrays = 4\n", seed=2)
    assert a.strays == b.strays and len(a.strays) == 4
    for (x, y, z), _ in a.strays:
        assert W.point_segment_distance([(x, y)], a.wall_a, a.wall_b).min() == pytest.approx(
            0.0, abs=1e-9
        )
        assert 0.2 <= z <= 2.0
    assert np.isfinite([s[1] for s in a.strays]).all()
