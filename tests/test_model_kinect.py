"""kinect: column means between trims (eq 13), repulsion (eq 14), cells, bodies."""

import math

import numpy as np
import pytest

from services.common.bodies import body_range, normalise_bodies
from services.common.params import load_params
from services.kinect.logic import (
    Logic,
    average_cells,
    depth_column_means,
    depth_repulsion,
    floor_trim_rows,
)


def test_column_means_leave_out_trims_and_invalid_pixels():
    depth = np.array(
        [
            [9000, 0, 9000],  # top trim
            [1000, 0, 1000],
            [2000, 0, 1000],
            [0, 0, 1000],
            [3000, 0, 1000],
            [9000, 0, 9000],  # bottom trim
        ],
        dtype=np.uint16,
    )
    means = depth_column_means(depth, 1, 1, 4.5)
    # column 0: (1000 + 2000 + 3000) / 3 mm; column 1: no valid pixel -> far limit
    assert means.tolist() == [2.0, 4.5, 1.0]


def test_depth_repulsion_is_minus_d_min_squared_over_d_squared():
    force = depth_repulsion(np.array([0.5, 1.0, 4.5, 0.3]), 0.5)
    assert force.tolist() == pytest.approx([-1.0, -0.25, -0.25 / 20.25, -1.0])


def test_average_cells_groups_neighbouring_columns():
    assert average_cells(np.array([1.0, 2.0, 3.0, 4.0]), 2).tolist() == [1.5, 3.5]
    assert average_cells(np.array([1.0, 2.0, 3.0, 4.0, 5.0]), 2).tolist() == [1.5, 4.0]
    assert average_cells(np.array([1.0, 2.0]), 2).tolist() == [1.0, 2.0]


def test_normalise_bodies_gives_offset_range_and_bearing():
    bodies = [
        {"id": 7, "pixel": [256.0, 212.0], "position": [3.0, 0.0, 4.0]},
        {"id": 8, "pixel": [0.0, 100.0], "position": [0.0, 0.0, 2.0]},
    ]
    out = normalise_bodies(bodies, 512, 424, math.radians(70.6))
    assert out[0]["offset"] == [0.0, 0.0] and out[0]["bearing"] == 0.0
    assert out[0]["range_m"] == 5.0 and out[0]["id"] == 7
    assert out[1]["offset"] == [-256.0, -112.0]
    assert out[1]["bearing"] == pytest.approx(math.radians(35.3))  # left edge: + hfov/2


def test_body_range_is_the_norm():
    assert body_range([1.0, 2.0, 2.0]) == 3.0


def test_logic_flat_wall_and_an_invalid_column():
    image = np.full((424, 512), 2000, dtype=np.uint16)
    image[:, 100] = 0
    out = Logic().step({"kinect/depth": {"image": image}}, 0.0)["kinect/depth_array"]
    assert out["means_m"].shape == (512,)
    assert out["means_m"][0] == 2.0 and out["means_m"][100] == 4.5
    assert out["repulsion"][0] == pytest.approx(-0.0625)
    assert out["repulsion"][100] == pytest.approx(-0.25 / 4.5**2)


def test_logic_with_fewer_cells_and_missing_input():
    image = np.full((424, 512), 1000, dtype=np.uint16)
    out = Logic({"cells": 256}).step({"kinect/depth": {"image": image}}, 0.0)
    assert out["kinect/depth_array"]["means_m"].shape == (256,)
    assert Logic().step({"kinect/depth": None}, 0.0) == {}


def test_trims_keep_a_hanging_shelf_out():
    image = np.full((424, 512), 3000, dtype=np.uint16)
    image[:40, 200:300] = 800  # a shelf in the 40 top rows only
    means = Logic().step({"kinect/depth": {"image": image}}, 0.0)["kinect/depth_array"]["means_m"]
    assert means[250] == 3.0
    means = Logic({"top_trim": 0}).step({"kinect/depth": {"image": image}}, 0.0)
    assert means["kinect/depth_array"]["means_m"][250] < 3.0


def test_floor_trim_rows_and_the_default_leaves_the_floor_out():
    # f_v = 212 / tan 30 = 367.2; floor at 4.5 m: v = 212 + 367.2 * 0.9 / 4.5 = 285.4
    rows = floor_trim_rows(424, math.radians(60.0), 0.9, 4.5)
    assert rows == 424 - 285
    assert load_params("kinect")["bottom_trim"] >= rows


def test_readings_past_the_far_limit_count_as_the_far_limit():
    # a child (4.0 m) before a wall (7.0 m) must read nearer than the bare wall, as it does
    # on a real Kinect v2; left out, the wall would leave the child's column at 4.0 and a
    # column holding a near low thing (1.5 m) and the wall at 1.5, nearer than the child
    img = np.zeros((4, 3), dtype=np.uint16)
    img[:, 0] = 7000  # the bare wall
    img[:, 1] = [7000, 4000, 4000, 7000]  # the child against it
    img[:, 2] = [7000, 7000, 7000, 1500]  # a low box top, the wall above it
    means = depth_column_means(img, 0, 0, far_m=4.5)
    assert means.tolist() == pytest.approx([4.5, 4.25, 3.75])
    assert means[1] < means[0]


def test_a_depth_image_of_another_size_is_refused_whole_naming_both():
    from services.common.frames import configured_depth_image

    p = {"height": 424, "width": 512}
    assert configured_depth_image({"image": np.zeros((424, 512), np.uint16)}, p).shape == (424, 512)
    with pytest.raises(ValueError, match=r"depth image \(2, 3\) where 424 x 512"):
        configured_depth_image({"image": np.zeros((2, 3), np.uint16)}, p)
