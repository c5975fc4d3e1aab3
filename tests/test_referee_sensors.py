"""Sensor rendering checked against hand geometry (f = (W/2) / tan(hfov/2))."""

import math

import numpy as np
import pytest

from services.referee import sensors as S
from services.referee.profile import load_profile
from services.referee.scenario import parse_scenario
from services.referee.world import World

PROFILE = load_profile()
F_DEPTH = 256 / math.tan(math.radians(35.3))  # 362.4 px
FV_DEPTH = 212 / math.tan(math.radians(30.0))  # 367.2 px

# robot at (1, 3) facing +x; the wall ahead at x = 3 is 2 m from the depth camera
ROOM = """
name = "s"
time_limit_s = 60
[room]
polygon = [[-1, 0], [XMAX, 0], [XMAX, 6], [-1, 6]]
[robot]
pose = [1.0, 3.0, 0.0]
[[person]]
id = "child"
role = "subject"
pose = [-0.5, 1.0, 0.0]
"""


def world(extra="", xmax=3.0, seed=0):
    return World(parse_scenario(ROOM.replace("XMAX", str(xmax)) + extra), PROFILE, seed)


def box(cx, cy, sx, sy, z=(0.0, 1.0)):
    return (
        f'\n[[obstacle]]\nkind = "box"\ncenter = [{cx}, {cy}]\nsize = [{sx}, {sy}]\n'
        f"z = [{z[0]}, {z[1]}]\n"
    )


def test_column_bearings_follow_the_pinhole_convention():
    b = S.column_bearings(512, math.radians(70.6))
    assert b[0] > 0 > b[-1]  # column 0 looks left
    assert b[255] == pytest.approx(math.atan(0.5 / F_DEPTH))


def test_a_wall_at_2_m_reads_2000_mm_across_the_middle():
    img = S.render_depth(world(), np.random.default_rng(1))
    assert img.shape == (424, 512) and img.dtype == np.uint16
    centre = img[190:230, 230:280]
    assert np.median(centre) == pytest.approx(2000, abs=3)  # sigma at 2 m is 6.3 mm
    # forward (optical-axis) depth: a wall square to the axis is 2000 mm at the edges too
    assert np.median(img[190:230, 5:20]) == pytest.approx(2000, abs=4)


def test_floor_rows_read_the_floor_and_rows_above_the_walls_nothing():
    z = S.render_depth_m(world(xmax=8.0))
    k = (212 - 400.5) / FV_DEPTH
    assert z[400, 256] == pytest.approx(0.9 / -k, rel=1e-5)  # floor 1.75 m ahead
    # row 5 looks up at 0.56: the 2.4 m wall 7 m away is below it; nothing returns
    assert z[5, 256] == 0.0


def test_box_edge_falls_on_the_expected_column():
    # box face at x = 2.8 (1.8 m ahead), its left edge at y = 2.7 (0.3 m right of the axis)
    w = world(box(3.0, 2.5, 0.4, 0.4), xmax=6.0)
    edge_u = 256 + F_DEPTH * 0.3 / 1.8  # 316.4
    assert S.depth_pixel_of(w, (2.8, 2.7, 0.9))[0] == pytest.approx(edge_u)
    z = S.render_depth_m(w)
    row = 300  # looks down to 0.47 m height at 1.8 m: on the box
    assert z[row, 317] == pytest.approx(1.8, abs=1e-5)
    # left of it, the camera sees the box's side face y = 2.7 obliquely, out to its far
    # corner (3.2, 2.7) at u = 256 + f * 0.3 / 2.2 = 305.4
    assert z[row, 315] == pytest.approx(0.3 / ((315.5 - 256) / F_DEPTH), rel=1e-4)
    assert z[row, 306] == pytest.approx(0.3 / ((306.5 - 256) / F_DEPTH), rel=1e-4)
    assert z[row, 304] > 2.2


def test_a_hanging_shelf_shows_only_in_the_top_rows():
    w = world(box(3.0, 3.0, 0.4, 1.0, z=(1.5, 1.8)), xmax=6.0)
    z = S.render_depth_m(w)
    col = z[:, 256]
    on_shelf = np.nonzero((col[:300] > 1.79) & (col[:300] < 2.21))[0]  # the floor is below
    # front face from slope 0.9/1.8 to 0.6/1.8 (rows 28.4-89.6); underside to 0.6/2.2 (row 111.9)
    assert on_shelf.min() == 28 and on_shelf.max() == 111
    assert col[30] == pytest.approx(1.8, abs=1e-5)
    underside = col[95:111]
    assert np.all(np.diff(underside) > 0)  # deeper towards the shelf's back edge
    assert col[100] == pytest.approx(0.6 / ((212 - 100.5) / FV_DEPTH), rel=1e-5)
    assert np.all(np.abs(col[112:300] - 2.0) > 0.21)


def test_a_table_top_is_seen_by_depth_but_not_by_the_ultrasonic_ring():
    w = world(box(2.75, 3.0, 0.5, 1.0, z=(0.7, 0.75)), xmax=4.5)
    # the depth camera looks down on the top: rows just above the top's front edge
    z = S.render_depth_m(w)
    v_front = 212 + FV_DEPTH * 0.15 / 1.5  # the 0.75 m top's front edge, 1.5 m ahead
    row = int(v_front) - 2
    assert z[row, 256] == pytest.approx(0.15 / -((212 - row - 0.5) / FV_DEPTH), rel=1e-5)
    assert 1.5 < z[row, 256] < 2.0
    ranges = S.render_ultrasonic(w, np.random.default_rng(0))
    assert ranges[0] == pytest.approx(3250, abs=20)  # the wall 3.5 m ahead, not the table


def test_ultrasonic_ranges_to_walls_and_a_low_box():
    w = world(box(2.5, 3.0, 0.4, 0.4, z=(0.0, 0.3)), xmax=6.0)
    r = S.render_ultrasonic(w, np.random.default_rng(0))
    assert len(r) == 8 and all(isinstance(x, int) for x in r)
    assert r[0] == pytest.approx(1050, abs=20)  # box face at x = 2.3, sensor at x = 1.25
    assert r[4] == pytest.approx(1750, abs=20)  # back wall x = -1
    assert r[2] == pytest.approx(2750, abs=20)  # left wall y = 6, sensor at y = 3.25
    assert r[6] == pytest.approx(2750, abs=20)  # right wall y = 0


def test_depth_range_limits_and_invalid_pixels():
    near = world(box(1.5, 3.0, 0.1, 2.0), xmax=6.0)  # face 0.45 m ahead: too near
    img = S.render_depth(near, np.random.default_rng(0))
    assert np.all(img[150:300, 200:300] == 0)
    wall = S.render_depth(world(), np.random.default_rng(0))
    zeros = int(np.sum(wall[100:300] == 0))  # rows that all see the wall
    assert 0 < zeros < 0.004 * wall[100:300].size


def test_same_seed_same_images_other_seed_other_noise():
    w = world(box(2.0, 2.0, 0.4, 0.4) + "[ir]\nstrays = 3\n", xmax=4.0)
    a = [S.render_depth(w, np.random.default_rng(5)), S.render_ir(w, np.random.default_rng(5))]
    b = [S.render_depth(w, np.random.default_rng(5)), S.render_ir(w, np.random.default_rng(5))]
    c = S.render_depth(w, np.random.default_rng(6))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c)
    u1 = S.render_ultrasonic(w, np.random.default_rng(5))
    assert u1 == S.render_ultrasonic(w, np.random.default_rng(5))


# ---- IR


def ir_world(yaw=math.pi, extra=""):
    text = ROOM.replace("XMAX", "6.0").replace(
        "pose = [-0.5, 1.0, 0.0]", f"pose = [3.0, 3.0, {yaw}]"
    )
    return World(parse_scenario(text + extra), PROFILE, 0)


def test_ir_pixel_of_a_point_on_the_depth_axis():
    w = ir_world()
    # IR camera 4 cm right, 3 cm up, turned 1.5 deg left of the depth camera at (1, 3, 0.9)
    fwd, left, up = 2.0, 0.04, -0.03
    a = math.radians(1.5)
    fwd_ir = fwd * math.cos(a) + left * math.sin(a)
    left_ir = -fwd * math.sin(a) + left * math.cos(a)
    f = 320 / math.tan(math.radians(31.0))
    fv = 240 / math.tan(math.radians(24.0))
    u, v = S.ir_pixel_of(w, (3.0, 3.0, 0.9))
    assert u == pytest.approx(320 - f * left_ir / fwd_ir)
    assert v == pytest.approx(240 - fv * up / fwd_ir)
    assert u > 320  # the point lies right of the IR axis, which is turned left


def test_vest_leds_facing_the_camera_light_up_where_projected():
    w = ir_world()
    spots = S.ir_spots(w)
    assert len(spots) == 4  # the two front columns at +-15 deg, two heights
    img = S.render_ir(w, np.random.default_rng(0))
    for u, v, radius in spots:
        assert img[int(v), int(u)] > 200
        assert radius == pytest.approx(5.0 / 1.85, rel=0.05)  # about 1.85 m away
    assert np.median(img) < 25  # dark background
    led = (
        3.0 + 0.15 * math.cos(math.pi - math.radians(15)),
        3.0 + 0.15 * math.sin(math.pi - math.radians(15)),
        0.8,
    )
    expected = S.ir_pixel_of(w, led)
    assert any(math.hypot(u - expected[0], v - expected[1]) < 1e-9 for u, v, _ in spots)


def test_leds_turned_away_or_hidden_are_not_seen():
    side_on = ir_world(yaw=math.pi / 2)  # facing +y: the 90 deg LEDs point away (-x is back)
    assert all(u < 1000 for u, _, _ in S.ir_spots(side_on))
    hidden = ir_world(extra=box(2.0, 3.0, 0.2, 1.0, z=(0.0, 1.5)))
    assert S.ir_spots(hidden) == []


def test_faces_camera_limit():
    assert S.faces_camera((0, 0, 0), 0.0, (1, 0, 0), math.radians(75))
    assert S.faces_camera((0, 0, 0), 0.0, (1, 3.0, 0), math.radians(75))  # 71.6 deg
    assert not S.faces_camera((0, 0, 0), 0.0, (1, 4.0, 0), math.radians(75))  # 76 deg


def test_draw_blob_is_centred_and_clipped_at_the_border():
    img = np.zeros((20, 20), np.uint8)
    S.draw_blob(img, 10.5, 5.5, 2.0, 250)
    assert img[5, 10] == 250 and img[5, 10] > img[5, 12] > img[5, 14]
    S.draw_blob(img, 0.0, 0.0, 2.0, 250)  # partly outside: no error
    assert img[0, 0] > 100


# ---- bodies


def test_body_ids_survive_a_short_loss_and_change_after_a_long_one():
    w = ir_world()
    tracker = S.BodyTracker(PROFILE)

    def look(head, ticks):
        out = []
        for _ in range(ticks):
            w.head = head
            out = tracker.frame(w)
            w.t += 0.1
        return out

    first = look(0.0, 1)
    assert len(first) == 1
    b = first[0]
    assert tracker.person_of(b["id"]) == "child" and tracker.person_of(99) is None
    assert b["position"] == pytest.approx([0.0, 0.72 * 1.1 - 0.9, 1.85 + 0.15])
    assert b["pixel"][0] == pytest.approx(256.0)
    assert look(1.2, 3) == []  # head turned away for 0.3 s
    assert look(0.0, 1)[0]["id"] == b["id"]
    look(1.2, 10)  # away 1.0 s: longer than lost_s = 0.5
    again = look(0.0, 1)[0]["id"]
    assert again != b["id"] and tracker.person_of(again) == "child"


def test_bodies_listed_left_to_right_at_most_six():
    people = "".join(
        f'\n[[person]]\nid = "d{i}"\nrole = "decoy"\npose = [4.5, {0.6 + 0.6 * i}, 3.14]\n'
        for i in range(8)
    )
    w = World(parse_scenario(ROOM.replace("XMAX", "6.0") + people), PROFILE, 0)
    bodies = S.BodyTracker(PROFILE).frame(w)
    assert len(bodies) == 6
    us = [b["pixel"][0] for b in bodies]
    assert us == sorted(us)
    assert len({b["id"] for b in bodies}) == 6


def test_stray_spots_show_on_the_walls_in_view():
    # the subject stands behind the robot: every spot seen is a stray on a wall
    plain = world(xmax=4.0)
    assert S.ir_spots(plain) == []
    w = world("[ir]\nstrays = 30\n", xmax=4.0)
    spots = S.ir_spots(w)
    assert 0 < len(spots) < 30
    for u, v, radius in spots:
        assert 0 <= u < 640 and 0 <= v < 480
        assert radius > 10.0 / 5.0  # stray patches are large: 10 px at 1 m, none 5 m away
    img = S.render_ir(w, np.random.default_rng(0))
    assert img.max() > 200


def test_bench_render_reports_every_renderer():
    from services.tools.bench.render import bench_render, bench_scenario

    sc = bench_scenario(obstacles=50, seed=0)
    assert len(sc.obstacles) == 50 and len(sc.persons) == 3 and sc.subject.id == "child"
    out = bench_render(n=3, obstacles=50, seed=0)
    assert out["obstacles"] == 50
    for key in ("depth", "ir", "ultrasonic", "bodies"):
        assert set(out[key]) == {"median_ms", "p99_ms", "n"} and out[key]["n"] == 3
        assert 0 < out[key]["median_ms"] <= out[key]["p99_ms"]


def test_bodies_are_tracked_past_the_depth_range_up_to_their_own_limit():
    def at(x):
        text = ROOM.replace("XMAX", "9.0").replace(
            "pose = [-0.5, 1.0, 0.0]", f"pose = [{x}, 3.0, 3.14]"
        )
        return World(parse_scenario(text), PROFILE, 0)

    five = at(6.0)  # chest 5 m ahead: beyond the depth's reliable 4.5 m, within 5.5 m tracking
    assert five.depth_frame_of(five.chest_of(five.scenario.subject))[2] > 4.5
    assert len(S.BodyTracker(PROFILE).frame(five)) == 1
    assert S.BodyTracker(PROFILE).frame(at(6.6)) == []  # 5.6 m


def subject_ids_while_a_decoy_crosses(speed: float) -> list[int | None]:
    # the decoy walks across the sight line y = 3 at x = 2, hiding the child's chest while
    # |y - 3| < 0.15 m: 0.3 m of its walk
    text = ROOM.replace("XMAX", "6.0").replace("pose = [-0.5, 1.0, 0.0]", "pose = [3.0, 3.0, 3.14]")
    text += '\n[[person]]\nid = "d"\nrole = "decoy"\npose = [2.0, 1.5, 1.57]\n'
    text += f"path = [[2.0, 4.5]]\nspeed = {speed}\n"
    w = World(parse_scenario(text), PROFILE, 0)
    tracker = S.BodyTracker(PROFILE)
    ids = []
    for _ in range(int(3.0 / speed / 0.1)):
        bodies = tracker.frame(w)
        ids.append(next((b["id"] for b in bodies if tracker.person_of(b["id"]) == "child"), None))
        w.step(0.0, 0.0, 0.0, 0.0, 0.1)
    return ids


def test_a_short_occlusion_keeps_the_id_a_long_one_changes_it():
    short = subject_ids_while_a_decoy_crosses(1.0)  # hidden 0.3 s
    assert None in short
    assert len({i for i in short if i is not None}) == 1
    long = subject_ids_while_a_decoy_crosses(0.3)  # hidden 1.0 s
    assert sum(i is None for i in long) >= 9
    assert len({i for i in long if i is not None}) == 2


# ---- bodies as the Kinect v2 tracks them: enough of the body, the chest tracked or inferred


def behind(extra: str, height: float = 1.1) -> World:
    """The robot's camera at (1, 3, 0.9) looking +x at a child 3 m away, at (4, 3)."""
    text = ROOM.replace("XMAX", "6.0").replace(
        "pose = [-0.5, 1.0, 0.0]", f"pose = [4.0, 3.0, 3.14]\nheight = {height}"
    )
    return World(parse_scenario(text + extra), PROFILE, 0)


def test_a_child_behind_a_sofa_with_head_and_shoulders_above_it_is_tracked_inferred():
    # a 0.9 m child right behind a 0.7 m sofa (x 3.3-3.8): the sight line to her chest
    # (0.648 m) passes x = 3.8 at 0.9 - 0.252 * 2.8 / 3 = 0.665 m, inside the sofa; to her
    # shoulders (0.738 m) at 0.749 m, above it
    w = behind(box(3.55, 3.0, 0.5, 1.6, z=(0.0, 0.7)), height=0.9)
    _, visible = (m[0] for m in S.joints_in_sight(w, w.scenario.persons, 5.5))
    names = [j[0] for j in S.BODY_JOINTS]
    assert [n for n, v in zip(names, visible, strict=True) if v] == [
        "head", "neck", "shoulder_left", "shoulder_right",
    ]  # fmt: skip
    assert not w.subject_in_view()  # the chest alone, as the referee tracked before
    bodies = S.BodyTracker(PROFILE).frame(w)
    assert len(bodies) == 1 and bodies[0]["chest_state"] == "inferred"
    # head, neck and both shoulders in sight: their mean stands on her axis
    assert bodies[0]["position"] == pytest.approx([0.0, 0.72 * 0.9 - 0.9, 3.0])
    assert bodies[0]["pixel"][0] == pytest.approx(256.0)


def test_a_child_in_plain_sight_has_her_chest_tracked():
    bodies = S.BodyTracker(PROFILE).frame(behind(""))
    assert len(bodies) == 1 and bodies[0]["chest_state"] == "tracked"


def test_a_taller_sofa_hiding_her_shoulders_hides_her():
    # 0.78 m: the shoulders' sight line (0.749 m at x = 3.8) is inside; head and neck alone
    # are 2 of 9 joints
    w = behind(box(3.55, 3.0, 0.5, 1.6, z=(0.0, 0.78)), height=0.9)
    assert S.BodyTracker(PROFILE).frame(w) == []


def test_a_sliver_past_a_wall_is_no_body_half_a_body_is_one():
    # a full-height block at x 2.8-3.2 (2 m from the camera, 1 m before her) whose left edge
    # is at y = 3 + e: a joint offset L across her (at 3 m) shows past it when L * 2/3 > e.
    # Left shoulder L = 0.12 m (0.08 at the block), left hip 0.09 (0.06), centre line 0.
    def bodies(edge):
        return S.BodyTracker(PROFILE).frame(behind(box(3.0, 3.0 + edge - 1.0, 0.4, 2.0, (0, 2.4))))

    assert bodies(0.07) == []  # the left shoulder only: 1 of 9
    assert bodies(0.05) == []  # left shoulder and hip: 2 of 9
    half = bodies(-0.02)  # centre line and left side: 7 of 9, the right shoulder hidden
    assert len(half) == 1 and half[0]["chest_state"] == "tracked"
    assert S.body_tracked(np.array([1, 0, 1, 1, 0, 0, 0, 0, 0], bool), 0.6)  # head, shoulders
    assert not S.body_tracked(np.array([1, 1, 1, 0, 1, 1, 0, 0, 0], bool), 0.6)  # 5 of 9
    assert S.body_tracked(np.array([1, 1, 1, 0, 1, 1, 1, 0, 0], bool), 0.6)  # 6 of 9
