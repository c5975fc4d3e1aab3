"""services/people: each step on hand-built depth frames, the tracker, and referee frames."""

import math
from pathlib import Path

import numpy as np
import pytest

from services.common.topology import load_topology, mermaid
from services.people import logic as L
from services.referee import sensors
from services.referee.engine import person_near, services_for
from services.referee.profile import load_profile
from services.referee.scenario import load_scenario
from services.referee.world import World
from services.tools.bench.people import ClearMot, match_frame
from services.tools.bench.stages import synthetic_depth

P = L.Logic().p
SCENARIOS = Path(__file__).resolve().parents[1] / "services" / "referee" / "scenarios"


def frame(*boxes, noise=0.0, invalid=0.0):
    """Depth frame (mm) of the floor and boxes (x_left, x_right, z_near, z_far, top) m,
    the camera 0.9 m up and level, as the CARMI head."""
    rng = np.random.default_rng(0)
    return synthetic_depth(rng, boxes, noise=noise, invalid=invalid, limits=(0.5, 8.0))


def child(x=0.0, z=3.0, top=1.2, width=0.3):
    """A box-shaped child: `width` square, `top` high, its near face at z, centred on x."""
    return (x - width / 2, x + width / 2, z, z + width, top)


# ---------------------------------------------------------------- the camera


def test_back_projection_puts_a_pixel_on_its_ray_at_its_depth():
    depth = np.zeros((424, 512), np.uint16)
    depth[0, 0] = 2000  # top-left pixel, centre (0.5, 0.5), 2 m ahead
    x, y, z = L.back_project(depth, {**P, "stride": 1})
    fx = 256 / math.tan(math.radians(70.6 / 2))
    fy = 212 / math.tan(math.radians(60.0 / 2))
    assert z[0, 0] == pytest.approx(2.0)
    assert x[0, 0] == pytest.approx(2.0 * (0.5 - 256) / fx, rel=1e-5)
    assert y[0, 0] == pytest.approx(2.0 * (212 - 0.5) / fy, rel=1e-5)
    assert L.project([x[0, 0], y[0, 0], z[0, 0]], P) == pytest.approx([0.5, 0.5], abs=1e-3)


def test_a_tilted_camera_lifts_what_it_sees_ahead():
    # tilted up 30 deg, a point 2 m along the optical axis is 2 sin 30 = 1 m above the camera
    lat, h, fwd = L.to_floor(np.array([0.0]), np.array([0.0]), np.array([2.0]), 0.9, math.pi / 6)
    assert (lat[0], h[0], fwd[0]) == pytest.approx((0.0, 1.9, math.sqrt(3.0)))
    assert L.from_floor(0.0, 1.9, math.sqrt(3.0), {**P, "tilt_deg": 30.0}) == pytest.approx(
        [0.0, 0.0, 2.0]
    )


# ---------------------------------------------------------------- the steps


def test_floor_points_are_removed():
    x, y, z = L.back_project(frame(), P)
    lat, h, fwd = L.to_floor(x, y, z, 0.9, 0.0)
    seen = z > 0
    assert seen.sum() > 10_000  # the floor fills the lower half of the view
    assert not (L.above_floor(h, fwd, P) & seen).any()
    assert L.detect_people(frame(), P) == []


def test_a_box_shaped_child_gives_her_chest_at_the_known_position():
    (body,) = L.detect_people(frame(child(x=0.4, z=3.0, top=1.2)), P)
    # axis: the near face's median depth 3.0 m + surface_to_axis 0.13 m (a box's middle is
    # 0.15 m behind it); chest 0.72 x 1.2 m = 0.864 m high, 0.036 m under the camera
    assert body["position"] == pytest.approx([0.4, 0.864 - 0.9, 3.13], abs=0.02)
    assert body["chest_state"] == "tracked"
    assert body["top_m"] == pytest.approx(1.2, abs=0.02)
    assert body["pixel"] == pytest.approx(L.project(body["position"], P))


def test_two_children_0_3_m_apart_are_two_bodies():
    bodies = L.detect_people(frame(child(x=-0.3), child(x=0.3)), P)  # gap 0.3 m
    assert sorted(round(b["position"][0], 1) for b in bodies) == [-0.3, 0.3]


def test_a_box_of_a_childs_width_but_0_6_m_high_is_no_one():
    assert L.detect_people(frame(child(x=0.0, top=0.6, width=0.4)), P) == []
    assert L.detect_people(frame(child(x=0.0, top=1.2, width=1.0)), P) == []  # too wide
    assert L.detect_people(frame(child(x=0.0, top=2.0)), P) == []  # taller than a child


def test_a_child_behind_a_sofa_with_head_and_shoulders_seen_is_an_inferred_body():
    sofa = (-0.8, 0.8, 2.4, 2.9, 0.6)
    (body,) = L.detect_people(frame(sofa, child(x=0.0, z=3.0, top=1.2)), P)
    assert body["chest_state"] == "inferred"
    assert body["low_m"] > P["lower_body_m"]  # the sofa hides her below ~0.55 m
    assert body["position"] == pytest.approx([0.0, 0.864 - 0.9, 3.13], abs=0.02)


def test_noise_and_dead_pixels_move_the_chest_little():
    (body,) = L.detect_people(frame(child(x=-0.5, z=4.0), noise=0.0015, invalid=0.01), P)
    assert body["position"] == pytest.approx([-0.5, 0.864 - 0.9, 4.13], abs=0.04)


def test_largest_gap_and_width():
    assert L.largest_gap(np.array([0.1, 0.2, 0.9, 1.0])) == pytest.approx(0.7)
    lat = np.linspace(-0.15, 0.15, 101)
    fwd = np.full_like(lat, 3.0)
    assert L.across_width(lat, fwd, (0.0, 3.0)) == pytest.approx(0.27, abs=0.01)


# ---------------------------------------------------------------- the tracker


def test_tracker_births_after_n_hits_and_deaths_after_m_misses():
    p = {**P, "birth_hits": 2, "death_misses": 3}
    tr = L.Tracker(p)
    assert tr.step([(0.0, 2.0)], 0.0) == [None]  # first sight: not yet reported
    assert tr.step([(0.0, 2.0)], 0.1) == [1]
    for k in range(3):  # three misses: still alive
        assert tr.step([], 0.2 + 0.1 * k) == []
    assert tr.step([(0.0, 2.0)], 0.5) == [1]
    for k in range(4):  # four: gone
        tr.step([], 0.6 + 0.1 * k)
    assert tr.step([(0.0, 2.0)], 1.0) == [None]
    assert tr.step([(0.0, 2.0)], 1.1) == [2]  # a new id, never a reused one


def test_tracker_gates_and_keeps_ids_of_two_crossing_paths_apart():
    tr = L.Tracker(P)
    ids = None
    for k in range(20):  # two children 0.6 m apart walking side by side at 0.5 m/s
        x = 0.05 * k
        got = tr.step([(x, 2.0), (x, 2.6)], 0.1 * k)
        if k >= 1:
            ids = ids or got
            assert got == ids
    assert tr.step([(5.0, 5.0)], 2.0) == [None]  # far from both: a new track, not theirs


def test_ids_are_stable_over_a_walk_in_depth_frames():
    people = L.Logic()
    seen = []
    for k in range(30):  # she walks 3 cm a frame across the view; a decoy stands still
        depth = frame(child(x=-1.0 + 0.03 * k, z=3.0), child(x=1.2, z=3.5))
        bodies = people.step({"kinect/depth": {"image": depth}}, 0.1 * k)["kinect/bodies"]
        seen.append([(b["id"], round(b["position"][0], 1)) for b in bodies["bodies"]])
    assert seen[0] == []  # births after two hits
    walker = {i for row in seen[1:] for i, x in row if x < 1.1}
    decoy = {i for row in seen[1:] for i, x in row if x >= 1.1}
    assert len(walker) == 1 and len(decoy) == 1 and walker != decoy
    assert all(len(row) == 2 for row in seen[1:])


def test_a_turning_head_does_not_move_people_in_the_tracking_frame():
    pose = L.camera_pose({"x": 1.0, "y": 2.0, "yaw": 0.5}, {"angle": 0.3}, 0.0)
    # a child 2 m straight ahead of a camera turned 0.8 rad from the odometry frame's x
    xy = L.to_track_frame((0.0, 2.0), pose)
    assert xy == pytest.approx((1.0 + 2 * math.cos(0.8), 2.0 + 2 * math.sin(0.8)))
    # and 1 m to the camera's right is 1 m along -left
    xy = L.to_track_frame((1.0, 0.0), pose)
    assert xy == pytest.approx((1.0 + math.sin(0.8), 2.0 - math.cos(0.8)))


# ---------------------------------------------------------------- on the referee's frames


def test_detections_on_rendered_referee_frames_match_the_referees_bodies():
    scenario = load_scenario(SCENARIOS / "uniform-scatter-left.toml")
    profile = load_profile(scenario.robot_profile)
    world, rng = World(scenario, profile, 3), np.random.default_rng(3)
    tracker, people = sensors.BodyTracker(profile), L.Logic()
    score = ClearMot()
    for k in range(25):  # the head pans 0.6 rad left and back: people move in the view
        truth = {b["id"]: b["position"] for b in tracker.frame(world)}
        x, y, yaw, v, w = world.odometry()
        inputs = {
            "kinect/depth": {"image": sensors.render_depth(world, rng)},
            "state/odometry": {"x": x, "y": y, "yaw": yaw, "v": v, "w": w},
            "state/turntable": {"angle": world.head, "rate": world.head_rate},
        }
        bodies = people.step(inputs, world.t)["kinect/bodies"]["bodies"]
        score.add(truth, {b["id"]: b["position"] for b in bodies})
        world.step(0.0, 0.0, 0.6 * math.sin(k / 4.0), math.radians(60.0), 0.1)
    s = score.summary()
    assert s["truth_bodies"] >= 60  # the three children in view most frames
    assert s["false_positives"] == 0 and s["id_switches"] == 0
    assert s["misses"] <= 3 + s["truth_bodies"] // 20  # the births, and a few at the edge
    assert s["motp_median_m"] <= 0.05


# ---------------------------------------------------------------- CLEAR-MOT and wiring


def test_clear_mot_counts_misses_false_positives_and_switches_by_hand():
    score = ClearMot()
    score.add({"a": (0, 0, 2)}, {1: (0.1, 0, 2)})  # match, error 0.1
    score.add({"a": (0, 0, 2)}, {1: (0.0, 0, 2), 2: (3, 0, 3)})  # match 0, one false positive
    score.add({"a": (0, 0, 2), "b": (1, 0, 2)}, {2: (0, 0, 2.2)})  # a -> 2: a switch; b missed
    s = score.summary()
    assert (s["truth_bodies"], s["misses"], s["false_positives"], s["id_switches"]) == (4, 1, 1, 1)
    assert s["mota"] == pytest.approx(1 - 3 / 4)
    assert s["motp_median_m"] == pytest.approx(0.1)


def test_a_kept_match_wins_over_a_nearer_newcomer():
    pairs = match_frame({"a": (0, 0, 2)}, {1: (0.3, 0, 2), 2: (0.1, 0, 2)}, {"a": 1})
    assert pairs["a"][0] == 1


def test_person_near_names_the_nearest_chest_within_the_limit():
    chests = {"child": (0.0, -0.1, 3.0), "decoy": (0.7, -0.1, 3.0)}
    assert person_near((0.1, -0.1, 3.1), chests) == "child"
    assert person_near((0.6, -0.1, 3.0), chests) == "decoy"
    assert person_near((2.0, -0.1, 3.0), chests) is None


def test_the_people_service_is_optional_and_out_of_the_default_graph():
    topo = load_topology()
    assert topo.services["people"].only_with == "--bodies depth"
    assert "people" not in mermaid(topo)
    assert services_for("referee") == tuple(s for s in services_for("depth") if s != "people")


def test_the_referee_runs_with_bodies_from_depth_in_place_of_its_own():
    from services.common import bus
    from services.referee import runner
    from services.referee.engine import Engine
    from services.referee.local import services_up

    scenario = load_scenario(SCENARIOS / "uniform-clear.toml")
    with services_up(False, names=services_for("depth")) as (session, _):
        published = []
        sub = session.declare_subscriber(
            bus.key("carmi", "kinect/bodies"), lambda s: published.append(s.payload.to_bytes())
        )
        engine = Engine(session, bodies="depth")
        engine.wait_ready(scenario)
        run = runner.run_scenario(engine, scenario, runner.RunOptions(trials=1, alternate=False))
        engine.close()
        sub.undeclare()
    trial = run.result["trials"][0]
    assert trial["outcome"] == "success"
    assert trial["lock"]["frames"] > 20
    assert trial["lock"]["correct"] >= 0.95 * trial["lock"]["frames"]
    assert trial["lock"]["wrong"] == 0
    # every kinect/bodies came from the people service, none from the referee
    from services.common import codec

    senders = {codec.decode(b, "kinect.bodies")["header"]["sender"] for b in published}
    assert senders == {"people"}


def test_an_odometry_or_head_angle_no_sensor_can_measure_is_refused_and_counted():
    # a yaw and a head angle of 1e308 summed to inf: math.cos raised (the hostile-input fuzz)
    logic = L.Logic()
    odo = {"x": 1.5, "y": 3.5, "yaw": 1e308, "v": 0.0, "w": 0.0}
    head = {"angle": 1e308, "rate": 0.0}
    kept = logic.plausible_pose(odo, head)
    assert kept == (None, None) and logic.counters["refused_input"] == 2
    # then tracked in the camera's own frame, as without odometry
    assert L.camera_pose(*kept, 0.0) == (0.0, 0.0, math.pi / 2)
    good = {"x": 1.5, "y": 3.5, "yaw": 0.5, "v": 0.0, "w": 0.0}
    assert logic.plausible_pose(good, {"angle": 0.2, "rate": 0.0})[0] is good
    assert logic.counters["refused_input"] == 2
