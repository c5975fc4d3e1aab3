"""airmt: LED blobs -> vest cluster -> centroid (eq 1-3), strays, ROI, the frame's own size."""

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest

from services.airmt.logic import (
    Logic,
    blob_filter,
    blob_radius,
    cluster_radius,
    find_components,
    largest_cluster,
    link_groups,
    marker_centroid,
    midpoint_origin,
    reject_outliers,
    roi_box,
    to_midpoint_frame,
)

VEST = [(300, 200), (322, 200), (344, 200), (300, 222), (322, 222), (344, 222)]


def frame(spots=(), radius=3, level=255):
    """A dark 640 x 480 frame with discs centred on pixel indices (so at continuous +0.5)."""
    image = np.full((480, 640), 10, dtype=np.uint8)
    for x, y in spots:
        cv2.circle(image, (x, y), radius, level, -1)
    return image


def marker(image, **params):
    return Logic(params).step({"airmt/frame": {"image": image}}, 0.0)["airmt/marker"]


def test_midpoint_origin_is_half_the_view():
    assert midpoint_origin(640, 480).tolist() == [320.0, 240.0]


def test_to_midpoint_frame_moves_corners_to_minus_and_plus_half():
    points = to_midpoint_frame([[0, 0], [640, 480], [320, 240]], midpoint_origin(640, 480))
    assert points.tolist() == [[-320.0, -240.0], [320.0, 240.0], [0.0, 0.0]]


def test_marker_centroid_is_the_mean_and_none_without_points():
    assert marker_centroid([[1.0, 2.0], [3.0, 6.0]]).tolist() == [2.0, 4.0]
    assert marker_centroid(np.zeros((0, 2))) is None


def test_blob_filter_refuses_big_streaky_and_dim_blobs():
    stats = np.array(
        [
            [0, 0, 4, 4, 12],  # a round LED: fill 0.75, aspect 1
            [0, 0, 30, 30, 800],  # a sun patch: too big
            [0, 0, 12, 1, 12],  # a streak: aspect 12
            [0, 0, 4, 4, 12],  # an LED-sized blob too dim
        ]
    )
    ok = blob_filter(stats, [255, 255, 255, 150], 2, 400, 0.35, 3.0, 200)
    assert ok.tolist() == [True, False, False, False]


def test_blob_radius_and_cluster_radius():
    assert blob_radius(np.pi * 4.0) == pytest.approx(2.0)
    assert cluster_radius([2.0, 3.0, 4.0], 15.0, 30.0) == 45.0
    assert cluster_radius([1.0], 15.0, 30.0) == 30.0


def test_link_groups_is_single_linkage():
    labels = link_groups([[0, 0], [10, 0], [20, 0], [100, 0]], 12.0)
    assert labels[0] == labels[1] == labels[2] != labels[3]


def test_largest_cluster_tie_goes_to_the_group_nearest_prefer():
    centres = [[0, 0], [5, 0], [200, 0], [205, 0]]
    assert largest_cluster(centres, 10.0).tolist() == [0, 1]
    assert largest_cluster(centres, 10.0, prefer=np.array([190.0, 0.0])).tolist() == [2, 3]


def test_reject_outliers_by_median_distance():
    # median centre (2, 2); gaps 2.83, 2, 2, 0, 67.9; limit max(20, 3 * 2) = 20
    keep = reject_outliers([[0, 0], [2, 0], [0, 2], [2, 2], [50, 50]], 3.0, 20.0)
    assert keep.tolist() == [True, True, True, True, False]


def test_no_blob_gives_an_invisible_marker():
    m = marker(frame())
    assert m["visible"] is False and m["centroid"] is None
    assert (m["count"], m["rejected"], m["blobs"], m["points"]) == (0, 0, [], [])
    assert (m["width"], m["height"]) == (640, 480)


def test_one_blob_is_its_own_centroid():
    m = marker(frame([(100, 50)]), min_blobs=1)
    # disc centred on pixel index (100, 50) -> continuous (100.5, 50.5) -> minus (320, 240)
    assert m["blobs"] == [[100.5, 50.5]]
    assert m["centroid"] == [-219.5, -189.5]
    assert m["count"] == 1 and m["visible"] is True


def test_one_lone_blob_is_refused_by_default():
    m = marker(frame([(100, 50)]))  # min_blobs = 2: a lone spot is more often a stray
    assert m["visible"] is False and m["count"] == 0 and m["rejected"] == 1


def test_vest_centroid_is_the_mean_of_its_blobs():
    m = marker(frame(VEST))
    # mean of x (300, 322, 344) = 322, of y (200, 222) = 211; +0.5; minus (320, 240)
    assert m["centroid"] == pytest.approx([2.5, -28.5])
    assert m["count"] == 6 and m["rejected"] == 0


def test_a_stray_reflection_does_not_pull_the_centroid():
    m = marker(frame([*VEST, (600, 40)]))
    assert m["centroid"] == pytest.approx([2.5, -28.5])
    assert m["count"] == 6 and m["rejected"] == 1


def test_sun_patch_and_dim_spot_are_rejected():
    image = frame(VEST)
    image[400:440, 50:120] = 255  # a sun patch on the floor: 2800 px
    cv2.circle(image, (500, 300), 3, 170, -1)  # dim reflection above threshold
    m = marker(image, min_peak=200)
    assert m["centroid"] == pytest.approx([2.5, -28.5])
    assert m["rejected"] == 2


def test_a_stray_linked_to_the_vest_is_refused_by_its_neighbour_gap():
    # 4 LEDs 22 px apart (nearest gaps 22) and a stray 60 px off the grid, within the link radius
    vest = [(300, 200), (322, 200), (300, 222), (322, 222)]
    m = marker(frame([*vest, (382, 211)]), cluster_k=60.0, outlier_k=100.0)
    assert m["count"] == 4 and m["centroid"] == pytest.approx([311.5 - 320, 211.5 - 240])
    m = marker(frame([*vest, (382, 211)]), cluster_k=60.0, outlier_k=100.0, neighbour_k=0)
    assert m["count"] == 5


def test_a_small_stray_among_big_leds_is_refused_by_its_size():
    vest = [(300, 200), (352, 200), (300, 296), (352, 296)]
    image = frame(vest, radius=4)
    cv2.circle(image, (380, 250), 1, 255, -1)  # area 5 vs about 50
    m = Logic({"neighbour_k": 0}).step({"airmt/frame": {"image": image}}, 0.0)["airmt/marker"]
    assert m["count"] == 4 and m["rejected"] == 1


def test_roi_is_used_then_falls_back_to_the_full_frame():
    logic = Logic()
    step = lambda image: logic.step({"airmt/frame": {"image": image}}, 0.0)["airmt/marker"]  # noqa: E731
    first = step(frame([*VEST, (600, 40)]))
    assert first["rejected"] == 1  # full frame: the stray was seen and refused
    second = step(frame([*VEST, (600, 40)]))
    assert second["rejected"] == 0  # ROI around the vest: the stray is outside it
    moved = [(x - 250, y + 200) for x, y in VEST]
    third = step(frame(moved))
    assert third["count"] == 6  # nothing in the ROI -> full frame found the vest again
    assert third["centroid"] == pytest.approx([2.5 - 250, -28.5 + 200])


def test_the_referees_vest_is_found_within_half_a_pixel():
    referee = pytest.importorskip("services.referee.sensors")
    from services.referee.profile import load_profile
    from services.referee.scenario import parse_scenario
    from services.referee.world import World

    path = Path(__file__).parents[1] / "services/referee/scenarios/empty.toml"
    scenario = parse_scenario(path.read_text(), str(path))
    for x in (1.5, 3.5, 5.5):  # the subject 5, 3 and 1 m away
        world = World(dataclasses.replace(scenario, robot_pose=(x, 3.5, 0.0)), load_profile(), 0)
        image = referee.render_ir(world, np.random.default_rng(0))
        truth = np.mean([s[:2] for s in referee.ir_spots(world)], axis=0) - [320, 240]
        m = marker(image)
        assert m["count"] == 4 and np.linalg.norm(np.array(m["centroid"]) - truth) < 0.5


def component_key(found):
    stats, centres = found
    return sorted(zip(stats[:, 4].tolist(), centres.round(6).tolist(), strict=True))


def test_coarse_labelling_finds_the_same_components_as_the_whole_frame():
    rng = np.random.default_rng(5)
    for _ in range(20):
        image = rng.integers(0, 60, (480, 640), dtype=np.uint8)
        for _ in range(int(rng.integers(0, 15))):
            centre = (int(rng.integers(0, 640)), int(rng.integers(0, 480)))
            cv2.circle(image, centre, int(rng.integers(0, 9)), 255, -1)
        whole, coarse = find_components(image, 80, 0), find_components(image, 80, 8)
        assert component_key(whole) == component_key(coarse)
        assert np.array_equal(np.sort(whole[0], axis=0), np.sort(coarse[0], axis=0))


def test_roi_box_is_clipped_to_the_image():
    assert roi_box([10.0, 470.0], [64.0, 64.0], 640, 480) == (0, 406, 74, 480)


def test_missing_frame_publishes_nothing():
    assert Logic().step({"airmt/frame": None}, 0.0) == {}


def test_the_image_size_is_the_frames_own():
    image = np.zeros((240, 320), dtype=np.uint8)
    for u, v in ((150, 100), (172, 100)):
        image[v - 2 : v + 3, u - 2 : u + 3] = 255
    m = Logic().step({"airmt/frame": {"image": image}}, 0.0)["airmt/marker"]
    assert (m["width"], m["height"]) == (320, 240)
    # centres 150.5 and 172.5 (continuous pixels), origin (160, 120)
    assert m["centroid"] == pytest.approx([161.5 - 160.0, 100.5 - 120.0])


def test_logic_runs_opencv_on_the_threads_its_config_names():
    before = cv2.getNumThreads()
    try:
        Logic().reset(0, {"cv_threads": 2})
        assert cv2.getNumThreads() == 2
        Logic().reset()
        assert cv2.getNumThreads() == 1  # config.toml's default
    finally:
        cv2.setNumThreads(before)


def test_an_empty_frame_and_an_roi_off_a_smaller_frame_give_no_marker_not_an_opencv_error():
    """The fuzz's cv2.error: a 0 x 0 frame, and an ROI (round the last vest, at x ~ 320) that
    lies wholly off the next, smaller frame."""
    logic = Logic()
    assert logic.step({"airmt/frame": {"image": frame(VEST)}}, 0.0)["airmt/marker"]["visible"]
    for image in (np.zeros((24, 32), np.uint8), np.zeros((0, 0), np.uint8)):
        got = logic.step({"airmt/frame": {"image": image}}, 0.1)["airmt/marker"]
        assert (got["visible"], got["count"], got["width"]) == (False, 0, image.shape[1])
    empty = find_components(np.zeros((0, 0), np.uint8), 80, 8)
    assert empty[0].shape == (0, 5) and empty[1].shape == (0, 2)
