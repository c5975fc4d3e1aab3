"""The mapper's grid, step by step, with numbers checked by hand (docs/mapper.md)."""

import math

import numpy as np
import pytest

from services.common import bus, codec
from services.common.runtime import ServiceShell
from services.mapper import logic as M
from services.statemachine.logic import Logic as StateMachine
from tests.busutil import loopback_pair, wait_subscribers, wait_until

P = M.Logic().p
W, H = 512, 424
FX = 256 / math.tan(math.radians(70.6) / 2)  # 362.5 px
FY = 212 / math.tan(math.radians(60.0) / 2)  # 367.2 px
N = 200  # 10 m / 5 cm


def odom(x=0.0, y=0.0, yaw=0.0):
    return {"x": x, "y": y, "yaw": yaw, "v": 0.0, "w": 0.0}


def inputs(depth=None, ranges=None, head=0.0, pose=(0.0, 0.0, 0.0), bodies=()):
    return {
        "kinect/depth": None if depth is None else {"image": depth},
        "ultrasonic/ranges": ranges,
        "state/turntable": {"angle": head, "rate": 0.0},
        "state/odometry": odom(*pose),
        "kinect/bodies": {"bodies": list(bodies)},
    }


def wall_image(z_wall: float) -> np.ndarray:
    """A level camera 0.9 m up before a wall at forward depth z_wall: the floor where nearer."""
    s = (H / 2 - (np.arange(H) + 0.5)) / FY
    with np.errstate(divide="ignore"):
        floor = np.where(s < 0, 0.9 / -s, np.inf)
    z = np.minimum(floor, z_wall)[:, None] * np.ones((1, W))
    z[z < 0.5] = 0.0
    return np.rint(z * 1000).astype(np.uint16)


def no_echo():
    return {"ranges_m": np.full(8, np.nan), "bearings": np.radians(np.arange(8) * 45.0)}


# ---------------------------------------------------------------- the grid's place


def test_the_robot_sits_in_the_middle_cell_of_a_new_grid():
    assert M.grid_cells(10.0, 0.05) == N
    assert M.centred_origin(0.0, 0.0, N, 0.05) == (-5.0, -5.0)
    i, j = M.cell_of(0.0, 0.0, (-5.0, -5.0), 0.05)
    assert (int(i), int(j)) == (100, 100)


def test_shift_layer_moves_cells_and_brings_in_unknown():
    layer = np.arange(16, dtype=np.float32).reshape(4, 4)
    out = M.shift_layer(layer, 1, 2)  # origin moved 1 cell in x, 2 in y
    assert out[0, 0] == layer[2, 1] and out[1, 2] == layer[3, 3]
    assert (out[2:, :] == 0).all() and (out[:, 3] == 0).all()


def test_recentre_keeps_what_it_knew_where_it_was():
    mapper = M.Logic()
    mapper.step(inputs(), 0.0)
    g = mapper.grid
    i, j = M.cell_of(0.5, 0.5, g.origin, 0.05)  # cell (110, 110)
    assert (int(i), int(j)) == (110, 110)
    g.depth[110, 110] = 3.0
    mapper.step(inputs(pose=(0.9, 0.0, 0.0)), 0.0)  # within recentre_m: no shift
    assert g.origin == (-5.0, -5.0)
    mapper.step(inputs(pose=(1.25, 0.0, 0.0)), 0.0)  # 1.25 m > 1 m: 25 cells
    assert g.origin == pytest.approx((-3.75, -5.0))
    i, j = M.cell_of(0.5, 0.5, g.origin, 0.05)
    assert (int(i), int(j)) == (85, 110)
    assert g.depth[110, 85] == 3.0
    assert (g.depth[:, N - 25 :] == 0).all()  # came in: unknown


# ---------------------------------------------------------------- depth


def test_a_point_at_a_known_pixel_marks_the_known_cell():
    # pixel (254, 210) is sampled (stride 4 from 2); at 2 m: a = 1.5 / FX, height 0.9 + 2 * 1.5 / FY
    img = np.zeros((H, W), np.uint16)
    img[210, 254] = 2000
    a = (256 - 254.5) / FX
    x, y = 2.0, 2.0 * a  # 2.0000, 0.0083 m: cell (140, 100)
    assert 0.9 + 2.0 * (212 - 210.5) / FY == pytest.approx(0.908, abs=1e-3)  # in the band
    mapper = M.Logic()
    grid = mapper.step(inputs(depth=img), 0.0)["mapper/grid"]
    i, j = M.cell_of(x, y, (-5.0, -5.0), 0.05)
    assert (int(i), int(j)) == (140, 100)
    assert mapper.grid.depth[100, 140] == pytest.approx(P["l_hit_depth"])
    assert np.count_nonzero(mapper.grid.depth) == 1  # one lone pixel: its column clears nothing
    assert grid["cells"][100, 140] == M.cost_of(P["l_hit_depth"], P)
    # the head turned 90 deg left: the same pixel lies at (-0.0083, 2.0): cell (99, 140)
    turned = M.Logic()
    turned.step(inputs(depth=img, head=math.pi / 2), 0.0)
    assert turned.grid.depth[140, 99] == pytest.approx(P["l_hit_depth"])


def test_a_lethal_cell_carries_the_highest_point_seen_in_it():
    img = np.zeros((H, W), np.uint16)
    img[210, 254] = 2000  # 0.908 m high, cell (140, 100) (the test above)
    img[218, 254] = 2000  # the same column lower: 0.9 - 2 * (218.5 - 212) / FY
    mapper = M.Logic()
    for t in (0.0, 0.1):  # two frames: 2 * 0.85 >= lethal_l 1.2
        grid = mapper.step(inputs(depth=img), t)["mapper/grid"]
    assert grid["cells"][100, 140] == M.LETHAL
    assert mapper.grid.top[100, 140] == pytest.approx(0.9 + 2.0 * (212 - 210.5) / FY, abs=1e-4)
    assert grid["top"][100, 140] == 91  # 90.8 cm rounded up
    assert np.count_nonzero(grid["top"]) == 1


def test_lethal_tops_by_hand():
    cells = np.array([[254, 254, 254, 0]], np.uint8)
    depth = np.array([[2.0, 2.0, 0.0, 2.0]], np.float32)  # the third: the ring's alone
    top = np.array([[0.604, 0.0, 0.7, 0.8]], np.float32)
    got = M.lethal_tops(cells, depth, top, 1.2)
    assert got.tolist() == [[61, 255, 255, 0]]  # no height seen: unknown; not lethal: 0


def test_a_floor_point_and_a_point_over_the_body_mark_nothing():
    img = np.zeros((H, W), np.uint16)
    img[400, 254] = int(0.9 / ((400.5 - 212) / FY) * 1000)  # the floor at 1.75 m
    img[20, 254] = 1000  # 0.9 + (212 - 20.5) / FY = 1.42 m high at 1 m
    mapper = M.Logic()
    mapper.step(inputs(depth=img), 0.0)
    assert np.count_nonzero(mapper.grid.depth) == 0


def test_full_band_distance_by_hand():
    # the view's lower edge reaches 0.08 m at (0.9 - 0.08) / tan 30 deg = 1.420 m
    assert M.full_band_m(0.9, 0.08, 1.2, math.radians(60.0), 0.5) == pytest.approx(1.4203, 1e-4)


def test_a_column_clears_its_plane_before_the_wall_and_marks_the_wall():
    mapper = M.Logic()
    mapper.step(inputs(depth=wall_image(3.0)), 0.0)
    g = mapper.grid
    row = g.depth[100]  # y in [0, 0.05): the camera's axis
    i_wall = int(math.floor((3.0 + 5.0) / 0.05))  # 160
    assert row[i_wall] == pytest.approx(P["l_hit_depth"])
    # free from the full-band distance (1.42 m: cell 128) to one cell before the wall
    assert np.allclose(row[129 : i_wall - 1], -P["l_free_depth"])
    assert (row[100:128] == 0).all()  # too near to see the whole band: not cleared
    assert (row[i_wall + 1 :] == 0).all()  # behind the wall: unknown
    assert np.allclose(g.ring[100, 129 : i_wall - 1], -P["l_free_depth"])


def test_a_column_with_a_near_dropout_clears_nothing():
    img = wall_image(3.0)
    img[300:, 200:300] = 0  # the floor rows read nothing: something nearer than 0.5 m
    mapper = M.Logic()
    mapper.step(inputs(depth=img), 0.0)
    assert (mapper.grid.depth[100, 129:159] == 0).all()


def test_a_table_top_seen_before_stays_when_the_ring_passes_under_it():
    mapper = M.Logic()
    g = mapper.grid
    mapper.step(inputs(), 0.0)
    g.depth[100, 110] = P["l_max"]  # a table top 0.5 m ahead, from the depth camera
    for k in range(10):  # the ring's beam passes under it: no echo, free to 4 m
        grid = mapper.step(inputs(ranges=no_echo()), 0.1 * (k + 1))["mapper/grid"]
    assert g.ring[100, 110] == pytest.approx(P["l_min"])
    assert grid["cells"][100, 110] == M.LETHAL


# ---------------------------------------------------------------- the ring


def test_an_echo_marks_its_range_and_clears_before_it():
    ranges = no_echo()
    ranges["ranges_m"][0] = 1.0  # front: the sensor on the body edge, so x = 1.25 m
    mapper = M.Logic()
    mapper.step(inputs(ranges=ranges), 0.0)
    ring = mapper.grid.ring
    assert ring[100, 125] == pytest.approx(P["l_hit_ring"])  # x 1.25: cell 125
    assert np.allclose(ring[100, 106:124], -P["l_free_ring"])  # x 0.3 .. 1.2
    # the back sensor (4) had no echo: free to 4 m behind its place (x = -0.25 - 4)
    assert np.allclose(ring[100, 100 - 80 : 100 - 6], -P["l_free_ring"])
    assert ring[100, 100 - 86] == 0


def test_a_far_echo_clears_up_to_it_and_marks_nothing():
    """An echo 3 m from the front sensor (x 3.25 m): its arc is 0.8 m wide there, a doorway's
    width; beyond ring_mark_max_m (2 m) it marks no cell, but clears the cone before it."""
    assert P["ring_mark_max_m"] == 2.0
    ranges = no_echo()
    ranges["ranges_m"][0] = 3.0
    mapper = M.Logic()
    mapper.step(inputs(ranges=ranges), 0.0)
    ring = mapper.grid.ring
    assert ring.max() <= 0.0  # nothing marked anywhere
    assert ring[100, 165] == 0  # x 3.25: the echo's cell, unknown
    assert np.allclose(ring[100, 106:164], -P["l_free_ring"])  # x 0.3 .. 3.2: free
    ranges["ranges_m"][0] = 1.9  # nearer than 2 m: marked
    mapper.step(inputs(ranges=ranges), 0.1)
    assert ring[100, 143] > 0  # x 2.15: cell 143


# ---------------------------------------------------------------- people


def test_a_tracked_body_is_not_marked_and_its_cells_are_cleared():
    body = {"id": 1, "pixel": [256.0, 212.0], "position": [0.0, 0.0, 3.0], "chest_state": "tracked"}
    mapper = M.Logic()
    g = mapper.grid
    mapper.step(inputs(), 0.0)
    g.ring[100, 158] = 2.0  # her legs, seen by the ring a moment ago (x 2.9)
    mapper.step(inputs(depth=wall_image(3.0), bodies=[body]), 0.0)
    assert g.depth[100, 160] <= 0  # the wall at 3 m behind her chest, within 0.4 m: not marked
    assert g.ring[100, 158] == 0.0
    assert g.depth[100 + 10, 160] == pytest.approx(P["l_hit_depth"])  # 0.5 m aside: marked


# ---------------------------------------------------------------- time and cost


def test_evidence_fades_toward_unknown_with_decay_s():
    mapper = M.Logic()
    mapper.step(inputs(), 0.0)
    mapper.grid.depth[50, 50] = 3.5
    mapper.step(inputs(), 0.5)  # ticks longer than 1 s count as 1 s
    mapper.step(inputs(), 1.0)
    assert mapper.grid.depth[50, 50] == pytest.approx(3.5 * math.exp(-1.0 / 40.0), rel=1e-5)
    assert M.decay_factor(40.0, 40.0) == pytest.approx(math.exp(-1.0))


RING_BEARINGS = np.radians(np.arange(8) * 45.0)
JAMB_XY = (0.3 * math.cos(math.radians(32)), 0.3 * math.sin(math.radians(32)))  # (0.254, 0.159)


def test_in_cones_is_each_cone_up_to_its_reach():
    x = np.array([0.45, JAMB_XY[0], 0.0])
    y = np.array([0.0, JAMB_XY[1], 0.0])
    everywhere = np.full(8, 4.0)
    # 0.45 m ahead: on the front sensor's axis; the jamb end at 32 deg, 0.3 m: 88 deg off the
    # front sensor's axis (it sits at 0.25, 0) and 58 deg off the left diagonal's (at 0.18,
    # 0.18: dx 0.08, dy -0.02); the robot's centre is behind every sensor
    cones = M.in_cones(x, y, (0.0, 0.0, 0.0), RING_BEARINGS, everywhere, 0.25, 15.0)
    assert cones.tolist() == [True, False, False]
    front_echo = everywhere.copy()
    front_echo[0] = 0.1  # an echo 0.1 m from the sensor: it observes no farther (0.2 m on)
    cones = M.in_cones(x, y, (0.0, 0.0, 0.0), RING_BEARINGS, front_echo, 0.25, 15.0)
    assert cones.tolist() == [False, False, False]


def test_cone_reach_is_the_echo_or_ring_max_and_nothing_for_a_negative_reading():
    reach = M.cone_reach([0.7, math.nan, 5.0, -1.0], 4.0)
    assert reach.tolist() == [0.7, 4.0, 4.0, 0.0]


def test_the_blind_disc_is_the_cells_within_depth_min_m_of_the_camera():
    mapper = M.Logic()
    mapper.step(inputs(), 0.0)
    g = mapper.grid
    cells = set(g.blind_cells((0.0, 0.0, 0.0), 0.0).tolist())
    # cell [100, 109] is centred 0.476 m ahead (x 0.475, y 0.025), [100, 110] 0.526 m
    assert 100 * N + 109 in cells and 100 * N + 110 not in cells
    assert 100 * N + 100 in cells  # the cell under the camera


def test_cells_no_sensor_observes_keep_their_evidence():
    """The jamb of room 7101-3: 0.3 m away at 32 deg, between the ring's front and diagonal
    cones and inside the depth camera's 0.5 m blind range: it stays lethal however long the
    robot stands there, while a mark 1 m ahead in the camera's view fades."""
    mapper = M.Logic()
    mapper.step(inputs(ranges=no_echo()), 0.0)
    g = mapper.grid
    ji, jj = (int(v) for v in M.cell_of(*JAMB_XY, g.origin, g.res))
    fi, fj = (int(v) for v in M.cell_of(1.0, 0.0, g.origin, g.res))
    g.depth[jj, ji] = g.ring[jj, ji] = 3.5
    g.depth[fj, fi] = 3.5
    for t in range(1, 45):  # 44 ticks of 1 s, as long as the map stop held the robot
        mapper.step(inputs(ranges=no_echo()), float(t))
    assert g.depth[jj, ji] == 3.5 and g.ring[jj, ji] == 3.5
    # 3.5 * exp(-44 / 40) = 1.165: below lethal_l 1.2
    assert g.depth[fj, fi] == pytest.approx(3.5 * math.exp(-44 / 40), rel=1e-4)
    cells = mapper.message((0.0, 0.0, 0.0))["cells"]
    assert cells[jj, ji] == M.LETHAL and cells[fj, fi] != M.LETHAL


def test_a_ring_mark_in_the_blind_disc_fades_where_a_cone_observes_it():
    """0.45 m straight ahead, beyond an echo 0.1 m from the front sensor: the cone does not
    observe it, so it holds; with the echo at 0.3 m the cone reaches it and it fades (the
    echo's own cells, 0.55 m ahead, are re-marked instead)."""
    blocked = {"ranges_m": np.full(8, np.nan), "bearings": RING_BEARINGS}
    for echo, kept in ((0.1, True), (0.3, False)):
        blocked["ranges_m"][0] = echo
        mapper = M.Logic()
        mapper.step(inputs(), 0.0)
        g = mapper.grid
        i, j = (int(v) for v in M.cell_of(0.45, 0.0, g.origin, g.res))
        g.ring[j, i] = 2.0
        mapper.step({**inputs(), "ultrasonic/ranges": dict(blocked)}, 1.0)
        if kept:
            assert g.ring[j, i] == 2.0
        else:  # faded, then cleared by the free ray up to the echo
            expected = 2.0 * math.exp(-1 / 40) - P["l_free_ring"]
            assert g.ring[j, i] == pytest.approx(expected, rel=1e-5)


def test_costs_follow_nav2():
    assert M.cost_of(0.0, P) == M.UNKNOWN
    assert M.cost_of(1.2, P) == M.LETHAL and M.cost_of(3.5, P) == M.LETHAL
    assert M.cost_of(-0.3, P) == M.FREE and M.cost_of(-2.0, P) == M.FREE
    # 0.85: p 0.7006 between p_free 0.4256 and p_lethal 0.7685 -> 253 * 0.8020 = 203
    assert M.cost_of(0.85, P) == 203
    lut = M.cost_table(P)
    l = np.array([-2.0, -0.3, 0.0, 0.85, 1.2, 3.5], np.float32)
    assert M.costs(l, lut, P["l_min"]).tolist() == [0, 0, 255, 203, 254, 254]


def test_layers_combine_occupied_first():
    d = np.array([2.0, -1.0, -0.5, 0.0], np.float32)
    r = np.array([-2.0, 0.5, -1.5, 0.0], np.float32)
    assert M.combined(d, r).tolist() == [2.0, 0.5, -1.5, 0.0]


def test_no_odometry_no_grid_and_the_message_fits_its_schema():
    mapper = M.Logic()
    assert mapper.step({**inputs(), "state/odometry": None}, 0.0) == {}
    grid = mapper.step(inputs(depth=wall_image(3.0), ranges=no_echo()), 0.0)["mapper/grid"]
    payload = codec.encode("mapper.grid", grid, stamp_ns=0, tick=0, seq=0, sender="t")
    back = codec.decode(payload, "mapper.grid")
    assert back["cells"].shape == (N, N) and back["cells"].dtype == np.uint8
    assert back["origin"] == [-5.0, -5.0] and back["frame"] == "odom"


# ---------------------------------------------------------------- a bad grid


def bad_grids():
    good = {
        "origin": [0.0, 0.0],
        "resolution": 0.05,
        "frame": "odom",
        "width": 4,
        "height": 3,
        "robot": [0.0, 0.0, 0.0],
        "cells": np.zeros((3, 4), np.uint8),
        "top": np.zeros((3, 4), np.uint8),
    }
    return good, [
        ({**good, "cells": np.zeros((4, 3), np.uint8)}, "cells"),
        ({**good, "top": np.zeros((3, 5), np.uint8)}, "top"),
        ({**good, "origin": [0.0, math.inf]}, "origin[1]"),
        ({**good, "robot": [math.nan, 0.0, 0.0]}, "robot[0]"),
        ({**good, "resolution": 0.0}, "resolution"),
    ]


@pytest.mark.parametrize("case", range(5))
def test_a_malformed_grid_is_refused_naming_its_field(case):
    _, bad = bad_grids()
    body, field = bad[case]
    payload = codec.encode("mapper.grid", body, stamp_ns=0, tick=0, seq=0, sender="t")
    with pytest.raises(codec.MessageError) as err:
        codec.decode(payload, "mapper.grid")
    assert err.value.field == field


def test_the_statemachine_drops_and_counts_a_malformed_grid():
    svc, test = loopback_pair()
    try:
        shell = ServiceShell(svc, "statemachine", StateMachine())
        topic = bus.key("carmi", "mapper/grid")
        assert wait_subscribers(test, topic)
        _, bad = bad_grids()
        for body, _ in bad[:2]:
            payload = codec.encode("mapper.grid", body, stamp_ns=0, tick=0, seq=0, sender="t")
            test.put(topic, payload)
        assert wait_until(lambda: shell.dropped.get("mapper/grid") == 2)
        assert shell.received.get("mapper/grid", 0) == 0
        shell.close()
    finally:
        test.close()
        svc.close()


# ---------------------------------------------------------------- hostile inputs


def test_inputs_no_sensor_gives_are_refused_and_counted_without_a_warning():
    """The fuzz's OverflowError and RuntimeWarnings: odometry at 1e300 m (the origin
    overflowed), a head angle of 1e308, a body at 1e300 m, a negative echo, and a depth
    image of another size (its sampled pixels did not broadcast)."""
    logic = M.Logic()
    assert logic.step(inputs(pose=(1e300, 0.0, 0.0)), 0.0) == {}
    assert logic.counters["refused_pose"] == 1
    assert logic.step(inputs(head=1e308, depth=wall_image(2.0)), 0.1)["mapper/grid"]
    assert logic.counters["refused_head"] == 1
    # the ring still maps beside a refused depth frame; -1e300 m says nothing at all
    echo = no_echo()
    echo["ranges_m"][0] = 1.0
    echo["ranges_m"][4] = -1e300
    far = {"id": 1, "pixel": [256.0, 200.0], "position": [0.0, 0.0, 1e300]}
    out = logic.step(inputs(depth=np.zeros((2, 3), np.uint16), ranges=echo, bodies=[far]), 0.2)
    assert logic.counters == {"refused_pose": 1, "refused_head": 1, "refused_depth": 1}
    cells = out["mapper/grid"]["cells"]
    row = cells[N // 2]  # the robot's row: +x is the front sensor's axis
    assert 0 < row[N // 2 + 25] < M.LETHAL  # 0.25 + 1.0 m ahead: one echo's evidence
    assert row[N // 2 + 10] == M.FREE  # 0.5 m ahead: seen through
    assert row[N // 2 - 10] == M.UNKNOWN  # 0.5 m behind: the negative reading cleared nothing
    assert M.echo_ranges([1.0, np.nan, 9.0, -1.0], 4.0).tolist()[:3] == [1.0, np.inf, np.inf]
    assert np.isnan(M.echo_ranges([-1.0], 4.0)[0])


# ---------------------------------------------------------------- fast paths = definitions


def sampled_ranges(zmm, t):
    """Per-pixel forward depth (m) and horizontal range of sampled raw depths (the definition)."""
    z = M.mm_to_m(zmm)
    return z, z * t.range_per_z[None, :]


FAR = {**P, "clear_max_m": 5.5}  # clearing a metre past marking (docs/mapper.md)


def test_band_bounds_are_in_band_at_every_raw_depth():
    for p in (P, FAR):
        t = M.depth_tables(p)
        shape = (t.rows.size, t.cols.size)
        reach = max(p["mark_max_m"], p["clear_max_m"])
        for mm in range(0, int(reach * 1000) + 300):  # 4.5 m ahead, or 3.67 m at the edge
            zmm = np.full(shape, mm, np.uint16)
            z, ranges = sampled_ranges(zmm, t)
            heights = M.point_heights(z, t, p["mount_height_m"])
            assert np.array_equal(M.band_of(zmm, t), M.in_band(z, heights, ranges, p)), mm
            stop = M.in_band(z, heights, ranges, p, reach)
            assert np.array_equal(M.stop_of(zmm, t), stop), mm


def test_clearing_past_marking_stops_at_the_band():
    """With clear_max_m 5.5 m beyond mark_max_m 4.5 m the band between is seen through but
    not marked: a wall 5.0 m ahead ends its columns' clearing one cell short of it (it used
    to clear through it, to the farthest return) and marks nothing; a wall 7 m ahead clears
    them to 5.5 m."""
    assert FAR["mark_max_m"] == 4.5
    t = M.depth_tables(FAR)
    centre = int(np.argmin(np.abs(t.bearing)))
    for z, want in ((5.0, 5.0 * t.range_per_z[centre] - 0.05), (7.0, 5.5)):
        zmm = M.sample_mm(wall_image(z), t)
        assert not M.band_of(zmm, t).any()
        free = M.column_free_range(zmm, M.stop_of(zmm, t), t, FAR)
        assert free[centre] == pytest.approx(want, abs=0.01)


def test_clearing_past_marking_marks_as_before():
    """A mapper clearing to 5.5 m marks the same cells from a frame as one clearing to 4.5 m
    and clears a superset."""
    near, far = M.Logic(), M.Logic({"clear_max_m": 5.5})
    image = wall_image(5.0)
    image[200:, 250:262] = 3000  # a post 3 m ahead, in the band
    for logic in (near, far):
        logic.step(inputs(depth=image), 0.0)
    assert np.array_equal(near.grid.depth > 0, far.grid.depth > 0)
    assert ((near.grid.depth < 0) <= (far.grid.depth < 0)).all()
    assert (far.grid.depth < 0).sum() > (near.grid.depth < 0).sum()


def free_range_by_pixel(zmm, t, p):
    """column_free_range from the range of every pixel (the definition)."""
    z, ranges = sampled_ranges(zmm, t)
    reach = max(p["mark_max_m"], p["clear_max_m"])
    band = M.in_band(z, M.point_heights(z, t, p["mount_height_m"]), ranges, p, reach)
    nearest = np.where(band, ranges, np.inf).min(axis=0) - p["resolution_m"]
    farthest = np.where(z > 0, ranges, 0.0).max(axis=0)
    free = np.minimum(np.minimum(nearest, farthest), p["clear_max_m"])
    dropout = ((z == 0) & t.must_return[:, None]).any(axis=0)
    return np.where(dropout, 0.0, free)


def test_column_free_range_is_the_nearest_band_point_by_pixel():
    rng = np.random.default_rng(7)
    walls = [wall_image(z) for z in (1.0, 2.2, 3.0, 4.0, 5.0, 6.0)]
    for image in walls + [rng.integers(0, 6000, (H, W)).astype(np.uint16) for _ in range(5)]:
        noisy = image.copy()
        noisy[rng.random(image.shape) < 0.002] = 0  # dropouts
        for p in (P, FAR):
            tp = M.depth_tables(p)
            zmm = M.sample_mm(noisy, tp)
            got = M.column_free_range(zmm, M.stop_of(zmm, tp), tp, p)
            assert np.array_equal(got, free_range_by_pixel(zmm, tp, p))


def test_prefix_samples_are_the_samples_short_of_each_reach():
    samples = np.arange(0.0, 4.0, 0.025)
    reach = np.array([0.0, -1.0, 0.0125, 0.025, 1.3, 3.99, 4.0, 9.0])
    ray, k = M.prefix_samples(samples, reach)
    want = np.nonzero(samples[None, :] < reach[:, None])
    assert np.array_equal(ray, want[0]) and np.array_equal(k, want[1])
    assert np.bincount(ray, minlength=reach.size).tolist() == [0, 0, 1, 1, 52, 160, 160, 160]


def test_points_index_is_flat_index_of_cell_of():
    rng = np.random.default_rng(3)
    x, y = rng.uniform(-7.0, 7.0, 5000), rng.uniform(-7.0, 7.0, 5000)
    x[:3], y[:3] = -5.0, 4.999999  # the first cell's edge, the last row's
    i, j = M.cell_of(x, y, (-5.0, -5.0), 0.05)
    got = M.points_index(x, y, (-5.0, -5.0), 0.05, N)
    assert np.array_equal(got, M.flat_index(i, j, N))


def test_a_frame_adds_its_evidence_once_per_cell_and_a_hit_wins():
    layer = np.zeros((2, 2), np.float32)
    free = M.free_not_hit(4, np.array([0, 0, 1, 2]), np.array([2, 2, 3]))
    assert sorted(set(free.tolist())) == [0, 1]
    M.add_once(layer, free, np.float32(-0.4))
    M.add_once(layer, np.array([2, 2, 3]), np.float32(0.85))
    assert layer.ravel().tolist() == pytest.approx([-0.4, -0.4, 0.85, 0.85])


def test_body_cells_are_the_cells_whose_centre_is_near_a_body():
    people = np.array([[0.0, 0.0], [0.52, 0.1]])
    cells = M.body_cells(people, (-5.0, -5.0), 0.05, N, 0.4)
    j, i = np.divmod(np.arange(N * N), N)
    xc, yc = -5.0 + (i + 0.5) * 0.05, -5.0 + (j + 0.5) * 0.05
    near = ((xc[:, None] - people[:, 0]) ** 2 + (yc[:, None] - people[:, 1]) ** 2 <= 0.16).any(1)
    assert set(cells.tolist()) == set(np.flatnonzero(near).tolist())
    assert 200 < len(set(cells.tolist())) < 2 * math.pi * 64  # two overlapping discs of 201
