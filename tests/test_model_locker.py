"""locker: calibration (eq 4-5), mapping (eq 6, angular), nearest body (eq 7-8), gate, hold."""

import json
import math

import numpy as np
import pytest

from services.locker.calibration import (
    CalibrationSampler,
    angular_offsets,
    calibrate,
    calibration_offset,
    load_calibration,
    save_calibration,
    scaling_factor,
)
from services.locker.logic import (
    Logic,
    body_distances,
    depth_to_range,
    locked_subject,
    marker_in_depth_view,
    marker_in_depth_view_angular,
    range_fits,
    ring_depths,
    ring_gaps,
    target_cell,
    vest_depth,
    vest_fit_costs,
)

IR_SIZE, IR_FOV = (640, 480), (math.radians(62.0), math.radians(48.0))
K_SIZE, K_FOV = (512, 424), (math.radians(70.6), math.radians(60.0))
F_A = 320 / math.tan(math.radians(31.0))  # 532.6 px
F_K = 256 / math.tan(math.radians(35.3))  # 361.4 px
GEOMETRY = {"ir_size": IR_SIZE, "ir_fov": IR_FOV, "depth_size": K_SIZE, "depth_fov": K_FOV}


def marker_msg(centroid):
    visible = centroid is not None
    return {"visible": visible, "centroid": centroid, "count": int(visible)}


def body(id_, u, v=212.0, position=(0.0, 0.0, 3.0)):
    return {"id": id_, "pixel": [u, v], "position": list(position)}


def lock(logic, centroid, bodies, t=0.0):
    inputs = {"airmt/marker": marker_msg(centroid), "kinect/bodies": {"bodies": bodies}}
    return logic.step(inputs, t)["locker/subject"]


def test_calibration_offset_eq4():
    assert calibration_offset([10.0, 5.0], [4.0, 1.0]).tolist() == [6.0, 4.0]


def test_scaling_factor_eq5_keeps_1_on_an_axis_without_displacement():
    # x: 200 / (260 - 10) = 0.8; y: the body did not move (0 px) -> 1
    assert scaling_factor([200.0, 0.0], [260.0, 3.0], [10.0, 2.0]).tolist() == [0.8, 1.0]


def test_marker_in_depth_view_eq6():
    assert marker_in_depth_view([110.0, 22.0], [10.0, 2.0], [0.8, 0.5]).tolist() == [80.0, 10.0]


def test_angular_mapping_of_a_known_bearing():
    m = [-F_A * math.tan(math.radians(10.0)), 0.0]  # IR pixel of bearing 10 deg left
    m_k = marker_in_depth_view_angular(m, IR_SIZE, IR_FOV, K_SIZE, K_FOV, 0.0, 0.0)
    assert m_k.tolist() == pytest.approx([-F_K * math.tan(math.radians(10.0)), 0.0])
    centre = marker_in_depth_view_angular([0.0, 0.0], IR_SIZE, IR_FOV, K_SIZE, K_FOV, 0.02, 0.0)
    assert centre[0] == pytest.approx(-F_K * math.tan(0.02))


def test_body_distances_eq7_and_locked_subject_eq8():
    d = body_distances([[3.0, 4.0], [0.0, 0.0], [0.0, 0.0]], [0.0, 0.0])
    assert d.tolist() == [5.0, 0.0, 0.0]
    assert locked_subject(d) == 1  # a tie goes to the first
    assert locked_subject([]) is None


def test_target_cell_is_continuous_and_clipped():
    # cell i's centre (u = i + 0.5 with n = W) is p = i
    assert target_cell(0.5, 512, 512) == 0.0 and target_cell(300.5, 512, 512) == 300.0
    assert target_cell(256.0, 512, 512) == 255.5  # dead ahead: between the two halves
    assert target_cell(0.0, 512, 512) == 0.0 and target_cell(-1.0, 512, 512) == 0.0
    assert target_cell(512.0, 512, 512) == 511.0
    assert target_cell(300.0, 512, 256) == 149.5


def test_marker_locks_the_nearest_body():
    # s = (0.8, 0.5), m_0 = 0: marker (100, 0) -> m_k (80, 0) -> body 2
    out = lock(
        Logic({"scale": [0.8, 0.5]}),
        [100.0, 0.0],
        [body(1, 256.0), body(2, 336.0, position=(1, 0, 3))],
    )
    assert out["locked"] and out["how"] == "marker" and out["id"] == 2
    assert out["offset"] == [80.0, 0.0] and out["pixel"] == [336.0, 212.0]
    assert out["distance_px"] == 0.0 and out["cell"] == 335.5
    assert out["bearing"] == pytest.approx(math.atan(-80.0 / F_K))
    assert out["range_m"] == pytest.approx(math.sqrt(10.0))


def test_gate_refuses_a_body_far_from_the_marker_in_pixels():
    params = {"scale": [0.8, 0.5], "gate_px": 60.0, "gate_m": 10.0}
    # m_k = (-160, 0): nearest body 160 px away > gate 60 px
    out = lock(Logic(params), [-200.0, 0.0], [body(1, 256.0), body(2, 336.0)])
    assert not out["locked"] and out["how"] == "gated" and out["distance_px"] == 160.0
    assert out["id"] is None and out["cell"] is None and out["marker_visible"]
    wide = {**params, "gate_px": 200.0}
    assert lock(Logic(wide), [-200.0, 0.0], [body(1, 256.0)])["how"] == "marker"


def test_gate_in_metres_depends_on_the_bodys_range():
    params = {"scale": [1.0, 1.0], "gate_px": 1000.0, "gate_m": 0.28}
    # 40 px off: 40 * 5 / 361.35 = 0.55 m at 5 m (gated), 0.11 m at 1 m (locked)
    far = [body(1, 296.0, position=(0.0, 0.0, 5.0))]
    near = [body(1, 296.0, position=(0.0, 0.0, 1.0))]
    assert lock(Logic(params), [0.0, 0.0], far)["how"] == "gated"
    assert lock(Logic(params), [0.0, 0.0], near)["how"] == "marker"


def test_default_scale_is_the_focal_length_ratio():
    f_k_v = 212 / math.tan(math.radians(30.0))
    f_a_v = 240 / math.tan(math.radians(24.0))
    assert Logic().scale.tolist() == pytest.approx([F_K / F_A, f_k_v / f_a_v])


def test_no_body_and_no_marker():
    assert lock(Logic(), [0.0, 0.0], [])["how"] == "none"
    out = lock(Logic(), None, [body(1, 256.0)])
    assert out["how"] == "none" and not out["marker_visible"] and not out["locked"]


def test_hold_keeps_the_same_id_while_the_marker_is_hidden():
    logic = Logic()
    assert lock(logic, [0.0, 0.0], [body(4, 256.0)], t=0.0)["how"] == "marker"
    held = lock(logic, None, [body(4, 270.0)], t=1.0)
    assert held["how"] == "hold" and held["id"] == 4 and held["pixel"] == [270.0, 212.0]
    assert held["distance_px"] is None and not held["marker_visible"]
    missing = logic.step({"airmt/marker": None, "kinect/bodies": {"bodies": [body(4, 280.0)]}}, 1.5)
    assert missing["locker/subject"]["how"] == "hold"
    assert lock(logic, None, [body(4, 270.0)], t=2.1)["how"] == "none"  # hold_s = 2 s passed


def test_hold_refuses_a_new_id_until_the_marker_returns():
    logic = Logic()
    lock(logic, [0.0, 0.0], [body(4, 256.0)], t=0.0)
    assert lock(logic, None, [body(9, 256.0)], t=0.5)["how"] == "none"
    assert lock(logic, None, [body(4, 256.0)], t=0.6)["how"] == "none"  # lock was dropped
    assert lock(logic, [0.0, 0.0], [body(9, 256.0)], t=0.7)["id"] == 9


def test_linear_is_off_at_the_far_side_where_angular_is_right():
    yaw = math.radians(5.0)  # IR camera turned 5 deg left of the depth camera

    def poses(theta_deg):
        theta = math.radians(theta_deg)
        return [-F_A * math.tan(theta - yaw), 0.0], [-F_K * math.tan(theta), 0.0]

    (m_c, k_c), (m_e, k_e) = poses(0.0), poses(30.0)
    cal = calibrate(m_c, k_c, m_e, k_e, GEOMETRY)
    assert cal["ir_yaw_deg"] == pytest.approx(5.0) and cal["scale"][1] == 1.0
    m, truth = poses(-30.0)
    linear = marker_in_depth_view(m, cal["m0"], cal["scale"])
    angular = marker_in_depth_view_angular(
        m, IR_SIZE, IR_FOV, K_SIZE, K_FOV, math.radians(cal["ir_yaw_deg"]), 0.0
    )
    assert abs(linear[0] - truth[0]) > 10.0  # 22 px off at -30 deg
    assert angular[0] == pytest.approx(truth[0])
    # both right at the two calibration poses
    assert marker_in_depth_view(m_e, cal["m0"], cal["scale"])[0] == pytest.approx(k_e[0])


def test_angular_mode_in_the_logic():
    theta = math.radians(-20.0)
    m = [-F_A * math.tan(theta), 0.0]
    u = 256 - F_K * math.tan(theta)
    bodies = [body(1, 256.0), body(2, u)]
    assert lock(Logic({"mapping": "angular"}), m, bodies)["id"] == 2
    with pytest.raises(ValueError):
        Logic({"mapping": "conic"})


def test_calibrate_with_the_body_off_centre_keeps_both_poses_exact():
    cal = calibrate([30.0, 10.0], [5.0, 0.0], [230.0, 10.0], [165.0, 0.0])
    # s_x = (165 - 5) / (230 - 30) = 0.8; m0_x = 30 - 5 / 0.8 = 23.75; y kept at s = 1
    assert cal["scale"] == [0.8, 1.0] and cal["m0"] == [23.75, 10.0]
    assert marker_in_depth_view([30.0, 10.0], cal["m0"], cal["scale"])[0] == pytest.approx(5.0)


def test_angular_offsets_from_one_pose():
    yaw, pitch = angular_offsets([0.0, 0.0], [0.0, 0.0], IR_SIZE, IR_FOV, K_SIZE, K_FOV)
    assert (yaw, pitch) == (0.0, 0.0)


def test_calibration_file_round_trip_and_the_locker_loads_it(tmp_path):
    path = tmp_path / "calibration.json"
    save_calibration(path, [20.0, -4.0], [0.5, 0.7], 1.5, 0.0)
    assert load_calibration(path)["m0"] == [20.0, -4.0]
    logic = Logic({"calibration": str(path)})
    assert logic.map_marker([120.0, 6.0]).tolist() == pytest.approx([50.0, 7.0])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"m0": [0, 0]}))
    with pytest.raises(KeyError):
        load_calibration(bad)


def test_calibration_sampler_needs_a_marker_and_exactly_one_body():
    sampler = CalibrationSampler()
    one = [{"offset": [5.0, 0.0]}]
    assert sampler.add("centre", {"visible": True, "centroid": [28.0, 10.0]}, one)
    assert sampler.add("centre", {"visible": True, "centroid": [32.0, 10.0]}, one)
    assert not sampler.add("centre", {"visible": True, "centroid": [0.0, 0.0]}, one * 2)
    assert not sampler.add("edge", {"visible": False, "centroid": None}, one)
    sampler.add("edge", {"visible": True, "centroid": [230.0, 10.0]}, [{"offset": [165.0, 0.0]}])
    assert sampler.skipped == 2
    assert sampler.result()["scale"] == [0.8, 1.0]
    with pytest.raises(ValueError):
        CalibrationSampler().result()


def test_reset_clears_the_hold():
    logic = Logic()
    lock(logic, [0.0, 0.0], [body(4, 256.0)], t=0.0)
    logic.reset(seed=1)
    assert lock(logic, None, [body(4, 256.0)], t=0.1)["how"] == "none"
    assert np.isinf(logic.held_t)


def test_referee_frames_lock_the_subject_not_a_decoy():
    sensors = pytest.importorskip("services.referee.sensors")
    import dataclasses
    from pathlib import Path

    from services.airmt.logic import Logic as Airmt
    from services.referee.profile import load_profile
    from services.referee.scenario import parse_scenario
    from services.referee.world import World

    path = Path(__file__).parents[1] / "services/referee/scenarios/empty.toml"
    scenario = parse_scenario(path.read_text(), str(path))
    profile = load_profile()
    cases = [  # robot x, y, head; how: subject 5.5 m off is beyond body tracking, a decoy not
        (1.0, 2.5, 0.2, "gated"),
        (1.0, 4.5, -0.2, "gated"),
        (1.0, 3.5, 0.0, "marker"),
        (3.0, 3.5, 0.0, "marker"),
        (4.5, 3.0, 0.2, "marker"),
    ]
    for x, y, head, how in cases:
        pose = dataclasses.replace(scenario, robot_pose=(x, y, 0.0), robot_head=head)
        world = World(pose, profile, 0)
        rng = np.random.default_rng(0)
        marker = Airmt().step({"airmt/frame": {"image": sensors.render_ir(world, rng)}}, 0)
        tracker = sensors.BodyTracker(profile)
        bodies = {"bodies": tracker.frame(world)}
        out = Logic().step({"airmt/marker": marker["airmt/marker"], "kinect/bodies": bodies}, 0)
        assert out["locker/subject"]["how"] == how
        if how == "marker":
            assert tracker.person_of(out["locker/subject"]["id"]) == "child"


def test_ring_gaps_pair_only_blobs_stacked_one_above_the_other():
    # two azimuths, both rings: (10, 20)-(10, 40) and (30, 21)-(30, 41) stack; the level
    # pairs (dy 1) and the leaning cross pairs (dx 20 over dy 19-21) do not
    blobs = [[10, 20], [10, 40], [30, 21], [30, 41]]
    assert sorted(ring_gaps(blobs, max_slant=0.2, min_gap_px=3.0).tolist()) == [20.0, 20.0]
    assert ring_gaps([[10, 20], [12, 21]], 0.2, 3.0).size == 0


def test_vest_depth_is_focal_times_spacing_over_the_gap():
    # f_y = 500 px, rings 0.15 m apart, gap 25 px -> 500 * 0.15 / 25 = 3.0 m
    assert vest_depth([[5, 100], [5, 125]], 0.15, 500.0, 0.2, 3.0) == pytest.approx(3.0)
    assert vest_depth([[5, 100]], 0.15, 500.0, 0.2, 3.0) is None


def test_depth_to_range_off_the_axis():
    # column 820 with c_x = 320 and f_x = 500: tan = 1 -> range = depth * sqrt(2)
    assert depth_to_range(2.0, 820.0, 320.0, 500.0) == pytest.approx(2.0 * math.sqrt(2.0))
    assert depth_to_range(2.0, 320.0, 320.0, 500.0) == pytest.approx(2.0)


def test_ring_depths_give_one_depth_per_ring_a_lone_ring_may_be():
    # blobs 20 px below the centre row 240, f_y = 500 px; rings 0.13 and 0.28 m below the
    # camera -> 500 * 0.13 / 20 = 3.25 m or 500 * 0.28 / 20 = 7.0 m
    blobs = [[300, 259.5], [310, 260.5]]
    ranges = ring_depths(blobs, [0.28, 0.13], 500.0, 240.0, 3.0)
    assert ranges == pytest.approx([7.0, 3.25])
    assert ring_depths([[300, 241]], [0.28, 0.13], 500.0, 240.0, 3.0) == []  # too near the centre
    assert ring_depths([[300, 200]], [0.28, 0.13], 500.0, 240.0, 3.0) == []  # above: no ring


def test_range_fits_within_the_gate_of_any_range_and_always_without_one():
    # at 4 m the gate is 0.35 + 0.05 * 4 = 0.55 m
    assert range_fits(4.5, [4.0], 0.35, 0.05)
    assert not range_fits(3.4, [4.0], 0.35, 0.05)
    assert range_fits(3.4, [4.0, 3.3], 0.35, 0.05)
    assert range_fits(1.0, [], 0.35, 0.05)


def test_vest_fit_costs_weigh_the_gap_across_the_view_and_the_range_miss():
    # f = 400 px, gate_m 0.25, range tolerance 0.4 m (no fraction), the vest at 2.0 m.
    # her: 50 px at 2.0 m -> 0.25 m across -> 1.0; on the vest's range -> 0: cost 1.0
    # him: 40 px at 2.5 m -> 0.25 m across -> 1.0; 0.5 m behind -> (0.5 / 0.4)^2: 2.5625
    p = {"gate_m": 0.25, "range_gate_m": 0.4, "range_gate_frac": 0.0}
    costs = vest_fit_costs([50.0, 40.0], [2.0, 2.5], [2.0], 400.0, p)
    assert costs.tolist() == pytest.approx([1.0, 2.5625])
    # the range miss is to the nearest range a lone ring gives
    assert vest_fit_costs([40.0], [2.5], [2.0, 2.6], 400.0, p).tolist() == pytest.approx(
        [1.0 + (0.1 / 0.4) ** 2]
    )
    # the fraction widens the tolerance with range: 0.4 + 0.1 * 2.5 = 0.65 m
    wide = vest_fit_costs([40.0], [2.5], [2.0], 400.0, {**p, "range_gate_frac": 0.1})
    assert wide.tolist() == pytest.approx([1.0 + (0.5 / 0.65) ** 2])


def test_a_body_whose_chest_is_inferred_locks_as_a_tracked_one():
    # her lower body behind a sofa: the camera infers her chest; the marker still picks her
    def with_state(state):
        bodies = [
            {**body(1, 256.0), "chest_state": "tracked"},
            {**body(2, 336.0, position=(1, 0, 3)), "chest_state": state},
        ]
        logic = Logic({"scale": [0.8, 0.5]})
        marker = lock(logic, [100.0, 0.0], bodies)
        held = lock(logic, None, bodies, t=0.5)
        return marker, held

    marker, held = with_state("inferred")
    assert marker["locked"] and marker["how"] == "marker" and marker["id"] == 2
    assert held["locked"] and held["how"] == "hold" and held["id"] == 2
    # the same lock, and the chest's state handed on (the state machine seeks a clear view)
    assert marker["chest_state"] == held["chest_state"] == "inferred"
    tracked = with_state("tracked")
    assert tracked[0]["chest_state"] == tracked[1]["chest_state"] == "tracked"
    same = [{k: v for k, v in d.items() if k != "chest_state"} for d in (marker, held, *tracked)]
    assert same[:2] == same[2:]
    assert lock(Logic(), None, [])["chest_state"] is None  # no lock, no chest


def test_a_body_or_marker_no_camera_can_see_is_left_out_without_a_warning():
    """The fuzz's RuntimeWarnings (overflow in the range and distance norms): a body at 1e300
    m, a chest pixel far off the view, a marker centroid or blob at 1e300 px."""
    logic = Logic()
    far = body(9, 256.0, position=(0.0, 0.0, 1e300))
    off = body(8, 1e300)
    near = body(4, 256.0)
    got = lock(logic, [0.0, 0.0], [far, off, near])
    assert (got["how"], got["id"]) == ("marker", 4)
    assert logic.counters == {"implausible_body": 2, "implausible_marker": 0}
    # a wild centroid: taken as hidden, so the hold keeps the lock of t = 0
    got = lock(logic, [1e300, 0.0], [near], t=0.1)
    assert (got["how"], got["id"]) == ("hold", 4)
    wild_blob = {**marker_msg([0.0, 0.0]), "blobs": [[320.0, 240.0], [-1e308, 1e308]]}
    got = logic.step({"airmt/marker": wild_blob, "kinect/bodies": {"bodies": [near]}}, 0.2)
    assert got["locker/subject"]["how"] == "hold"
    assert logic.counters == {"implausible_body": 2, "implausible_marker": 2}


def test_bodies_with_a_hidden_chest_and_no_lock_are_suspects():
    # she behind a sofa (chest inferred, vest hidden) and a decoy in plain sight: only she
    # is a suspect; once the marker locks her she is the subject, not a suspect
    bodies = [
        {**body(1, 256.0), "chest_state": "tracked"},
        {**body(2, 336.0, position=(1, 0, 3)), "chest_state": "inferred"},
    ]
    logic = Logic({"scale": [0.8, 0.5]})
    unlocked = lock(logic, None, bodies)
    assert not unlocked["locked"]
    [s] = unlocked["suspects"]
    assert s["id"] == 2 and s["range_m"] == pytest.approx(math.sqrt(10.0))
    # 80 px right of centre, f = 256 / tan(35.3 deg) = 361.6 px: atan(-80 / 361.6)
    assert s["bearing"] == pytest.approx(-0.2175, abs=1e-3)
    locked = lock(logic, [100.0, 0.0], bodies)
    assert locked["locked"] and locked["id"] == 2 and locked["suspects"] == []
