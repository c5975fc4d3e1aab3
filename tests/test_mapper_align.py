"""Holding the map to the odometry's drifting yaw (services/mapper/align.py), by hand and in
a rendered room whose odometry over-reads every turn."""

import math

import numpy as np
import pytest

from services.common import codec
from services.mapper import align as A
from services.mapper import logic as M

P = M.Logic().p
W, H = 512, 424
FX = 256 / math.tan(math.radians(70.6) / 2)
FY = 212 / math.tan(math.radians(60.0) / 2)


def test_search_angles_reach_both_ways_with_zero_among_them():
    assert np.allclose(
        A.search_angles(0.01, 0.0025),
        [-0.01, -0.0075, -0.005, -0.0025, 0, 0.0025, 0.005, 0.0075, 0.01],
    )


def test_nearest_per_column_is_each_columns_nearest_range():
    cols = np.array([0, 2, 0, 2, 2])
    ranges = np.array([3.0, 2.0, 1.5, 4.0, 2.5])
    assert A.nearest_per_column(cols, ranges, 3).tolist() == [1.5, math.inf, 2.0]


def test_a_scan_point_the_views_lower_edge_cuts_is_no_face():
    t = M.Grid(P).tables
    last = t.rows.size - 1
    cols = np.array([0, 0, 1, 1])
    rows = np.array([10, last, last, 20])
    ranges = np.array([2.0, 0.6, 0.9, 0.7])  # column 0 nearest on the lowest row, column 1 not
    scan = M.face_scan(cols, rows, ranges, t)
    assert scan[0] == math.inf and scan[1] == 0.7 and np.isinf(scan[2:]).all()


def test_a_keyframe_runs_by_increasing_bearing():
    key = A.keyframe((1.0, 2.0, 0.3), 0.1, np.array([0.2, 0.0, -0.2]), np.array([1.0, 2.0, 3.0]))
    assert (key.x, key.y, key.yaw) == (1.0, 2.0, 0.3)
    assert key.bearing == pytest.approx([-0.1, 0.1, 0.3])
    assert key.ranges.tolist() == [3.0, 2.0, 1.0]


def test_profile_costs_are_least_at_the_shift_that_lays_the_scans_together():
    b = np.linspace(-0.5, 0.5, 101)  # 0.01 rad apart
    key = A.Keyframe(0.0, 0.0, 0.0, b, 2.0 + np.sin(8 * b))
    now = b[10:90]
    ranges = 2.0 + np.sin(8 * (now - 0.03))  # read 0.03 rad too far round
    angles = np.array([-0.04, -0.03, -0.02, 0.0])
    costs, counts = A.profile_costs(key, now, ranges, angles, 0.3)
    assert costs[1] == pytest.approx(0.0, abs=1e-9) and costs[0] > 0 and costs[2] > 0
    assert counts.tolist() == [80, 80, 80, 80]


def test_a_column_either_scan_missed_is_not_counted_and_a_gap_is_clipped():
    b = np.array([0.0, 0.01, 0.02, 0.03])
    key = A.Keyframe(0.0, 0.0, 0.0, b, np.array([1.0, 1.0, np.inf, 1.0]))
    # at 0.01 a person 1 m nearer (clipped at 0.3); 0.015 lies between a seen and an unseen
    now, ranges = np.array([0.0, 0.01, 0.015, 0.03]), np.array([1.0, 0.0, 1.0, np.inf])
    costs, counts = A.profile_costs(key, now, ranges, np.array([0.0]), 0.3)
    assert counts.tolist() == [2] and costs[0] == pytest.approx(0.15)


def test_drift_of_refines_the_least_cost_by_a_parabola():
    angles = np.array([-0.03, -0.02, -0.01, 0.0, 0.01, 0.02, 0.03])
    costs = np.array([0.9, 0.8, 0.7, 0.5, 0.2, 0.4, 0.8])
    counts = np.full(7, 100)
    # least at 0.01, neighbours 0.5 and 0.4: 0.5 (0.5 - 0.4) / (0.5 - 0.4 + 0.4) = 0.1 step
    assert A.drift_of(costs, counts, angles, P) == pytest.approx(0.011)


@pytest.mark.parametrize(
    "costs, counts, why",
    [
        ([0.9, 0.8, 0.7, 0.5, 0.2, 0.4, 0.8], [10] * 7, "too few columns seen in both"),
        ([0.9, 0.8, 0.7, 0.5, 0.4, 0.3, 0.1], [100] * 7, "at the search's edge"),
        ([0.9, 0.8, 0.7, 0.5, 0.2, 0.4, 0.8], [100] * 5 + [10] * 2, "a neighbour unfair"),
    ],
)
def test_drift_of_says_nothing_of_an_unclear_match(costs, counts, why):
    angles = np.array([-0.03, -0.02, -0.01, 0.0, 0.01, 0.02, 0.03])
    assert A.drift_of(np.array(costs), np.array(counts), angles, P) == 0.0, why


def test_the_budget_grows_with_the_turn_only():
    p = {"align_turn_share": 0.1, "align_max_rad": 0.2}
    assert A.budget_after_turn(0.0, None, 1.0, p) == 0.0  # the first frame
    assert A.budget_after_turn(0.0, 0.0, 0.5, p) == pytest.approx(0.05)
    assert A.budget_after_turn(0.01, 3.1, -3.1, p) == pytest.approx(
        0.01 + 0.1 * (2 * math.pi - 6.2)
    )
    assert A.budget_after_turn(0.19, 0.0, 1.0, p) == 0.2
    assert A.within(0.3, 0.2) == 0.2 and A.within(-0.3, 0.2) == -0.2 and A.within(0.1, 0.2) == 0.1


def test_to_map_and_turned_about_by_hand():
    assert A.to_map(A.IDENTITY, (1.0, 2.0, 0.5)) == (1.0, 2.0, 0.5)
    frame = A.turned_about(A.IDENTITY, (1.0, 0.0), math.pi / 2)  # turned about (1, 0)
    x, y, yaw = A.to_map(frame, (2.0, 0.0, 0.0))  # 1 m beyond the pivot: now 1 m left of it
    assert (x, y, yaw) == pytest.approx((1.0, 1.0, math.pi / 2))
    back = A.turned_about(frame, (1.0, 1.0), -math.pi / 2)  # about the point it had reached
    assert A.to_map(back, (2.0, 0.0, 0.0)) == pytest.approx((1.0, 1.0, 0.0))  # it stays
    assert A.to_map(back, (1.0, 0.0, 0.0)) == pytest.approx((0.0, 1.0, 0.0))  # round (1, 1)


def test_odom_view_shows_each_odom_cell_the_map_cell_it_maps_to():
    cells = np.full((200, 200), 255, dtype=np.uint8)
    cells[150, 99] = 254  # map cell about (-0.025, 2.525)
    top = np.zeros((200, 200), dtype=np.uint8)
    top[150, 99] = 60
    frame = (math.pi / 2, 0.0, 0.0)  # p_map = R(90 deg) p_odom: odom (2.525, 0.025) -> there
    out_cells, out_top = A.odom_view([cells, top], frame, (-5.0, -5.0), 0.05)
    assert out_cells[100, 150] == 254 and (out_cells == 254).sum() == 1
    assert out_top[100, 150] == 60 and out_top.sum() == 60
    assert out_cells[0, 0] == 255  # from outside the map: unknown


# ---------------------------------------------------------------- a rendered room

ROOM = (-2.0, 3.5, -1.5, 2.8)  # x0, x1, y0, y1: walls of a room the robot is off-centre in
BOX = (1.2, 1.8, 0.9, 1.6)  # a cabinet (x0, x1, y0, y1), the whole band high


def ray_to_boxes(yaw: np.ndarray) -> np.ndarray:
    """Horizontal range from (0, 0) along each yaw to the room's walls or the cabinet."""
    c, s = np.cos(yaw), np.sin(yaw)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(c > 0, ROOM[1] / c, ROOM[0] / c)
        ty = np.where(s > 0, ROOM[3] / s, ROOM[2] / s)
        walls = np.minimum(np.where(tx > 0, tx, np.inf), np.where(ty > 0, ty, np.inf))
        t1 = np.stack([(BOX[0] - 0) / c, (BOX[2] - 0) / s])
        t2 = np.stack([(BOX[1] - 0) / c, (BOX[3] - 0) / s])
        near = np.nanmax(np.minimum(t1, t2), axis=0)
        far = np.nanmin(np.maximum(t1, t2), axis=0)
    box = np.where((near <= far) & (near > 0), near, np.inf)
    return np.minimum(walls, box)


def room_image(true_yaw: float) -> np.ndarray:
    """The depth image (mm) a level camera 0.9 m up at (0, 0) sees, its axis at true_yaw."""
    a = (W / 2 - (np.arange(W) + 0.5)) / FX  # + left
    s = (H / 2 - (np.arange(H) + 0.5)) / FY
    wall_z = ray_to_boxes(true_yaw + np.arctan(a)) / np.sqrt(1 + a * a)
    with np.errstate(divide="ignore"):
        floor_z = np.where(s < 0, 0.9 / -s, np.inf)
    z = np.minimum(floor_z[:, None], wall_z[None, :])
    z[z < 0.5] = 0.0
    return np.rint(np.minimum(z, 8.0) * 1000).astype(np.uint16)


def turn_in_place(mapper, turn_error: float, total: float = 3.0, steps: int = 60):
    """Turn the robot in place by `total` rad in `steps` frames, its odometry reading every
    turn 1 + turn_error times as large; the last true yaw and odometry yaw."""
    for k in range(steps + 1):
        true_yaw = total * k / steps
        odom = {"x": 0.0, "y": 0.0, "yaw": true_yaw * (1 + turn_error), "v": 0.0, "w": 0.0}
        mapper.step(
            {
                "kinect/depth": {"image": room_image(true_yaw)},
                "state/turntable": {"angle": 0.0, "rate": 0.0},
                "state/odometry": odom,
            },
            0.1 * k,
        )
    return true_yaw, odom["yaw"]


def cabinet_in_the_map(mapper, true_yaw: float, odom_yaw: float) -> float:
    """Share of the cabinet's front face cells, placed as the odometry now places them,
    that the map holds lethal."""
    e = odom_yaw - true_yaw
    y = np.linspace(BOX[2] + 0.03, BOX[3] - 0.03, 12)
    x = np.full_like(y, BOX[0] + 0.02)
    xo, yo = math.cos(e) * x - math.sin(e) * y, math.sin(e) * x + math.cos(e) * y
    cells = mapper.step(
        {"state/odometry": {"x": 0.0, "y": 0.0, "yaw": odom_yaw, "v": 0, "w": 0}}, 99.0
    )
    g = mapper.grid
    return float(np.mean(cells["mapper/grid"]["cells"].reshape(-1)[g.index(xo, yo)] == M.LETHAL))


def test_a_turn_the_odometry_over_reads_turns_the_map_frame_with_it():
    aligned, drifting = M.Logic(), M.Logic({"align": False})
    ends = turn_in_place(aligned, 0.05), turn_in_place(drifting, 0.05)
    # 3 rad turned, read as 3.15: the map frame lies 0.15 rad behind the odometry's
    assert aligned.grid.frame[0] == pytest.approx(-0.15, abs=0.005)
    assert drifting.grid.frame == A.IDENTITY
    # the cabinet's face, mapped early in the turn, where the odometry places it now
    assert cabinet_in_the_map(aligned, *ends[0]) >= 0.8
    assert cabinet_in_the_map(drifting, *ends[1]) <= 0.5  # the drift align is for


def test_a_turn_the_odometry_reads_true_leaves_the_map():
    mapper = M.Logic({"align": True})
    ends = turn_in_place(mapper, 0.0)
    assert abs(mapper.grid.frame[0]) <= 0.002
    assert cabinet_in_the_map(mapper, *ends) == 1.0


def test_a_step_that_raises_puts_the_frame_back():
    mapper = M.Logic({"align": True})
    turn_in_place(mapper, 0.05, total=1.0, steps=20)
    g = mapper.grid
    saved = mapper.snapshot()
    before = g.frame, g.key, g.turn_yaw, g.drift_budget
    g.frame, g.key, g.turn_yaw, g.drift_budget = (9.0, 9.0, 9.0), None, 9.0, 9.0
    mapper.restore(saved)
    assert (g.frame, g.key, g.turn_yaw, g.drift_budget) == before


def test_a_grid_from_a_turned_map_frame_fits_its_schema_in_the_odometry_frame():
    mapper = M.Logic({"align": True})
    true_yaw, odom_yaw = turn_in_place(mapper, 0.05)
    assert mapper.grid.frame != A.IDENTITY
    odom = {"x": 0.0, "y": 0.0, "yaw": odom_yaw, "v": 0.0, "w": 0.0}
    grid = mapper.step(
        {
            "kinect/depth": {"image": room_image(true_yaw)},
            "state/odometry": odom,
            "state/turntable": {"angle": 0.0, "rate": 0.0},
        },
        7.0,
    )["mapper/grid"]
    back = codec.decode(
        codec.encode("mapper.grid", grid, stamp_ns=0, tick=0, seq=0, sender="t"), "mapper.grid"
    )
    assert back["frame"] == "odom" and back["robot"] == pytest.approx([0.0, 0.0, odom_yaw])
    assert back["cells"].shape == (200, 200) and back["top"].shape == (200, 200)
    # a lethal cell's top is known (depth) or 255 (ring), never blended by the turn
    lethal = back["cells"] == M.LETHAL
    assert (
        lethal.sum() > 100 and (back["top"][lethal] > 0).all() and (back["top"][~lethal] == 0).all()
    )
