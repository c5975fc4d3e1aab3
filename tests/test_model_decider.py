"""decider: target (eq 18-19), force sum (eq 20), side sums (eq 21), verdict (eq 22)."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from services.decider.logic import (
    Logic,
    force_sum,
    side_of_cell,
    side_tendencies,
    target_attraction,
    target_distance,
    verdict,
)
from services.kinect.logic import Logic as Kinect
from services.tools.bench.stages import room_scene
from services.ultrasonic.logic import Logic as Ultrasonic


def subject(cell):
    return {"locked": cell is not None, "cell": cell}


def arrays(depth, perimeter, cell):
    return {
        "kinect/depth_array": None if depth is None else {"repulsion": np.asarray(depth, float)},
        "ultrasonic/ranges": None
        if perimeter is None
        else {"repulsion": np.asarray(perimeter, float)},
        "locker/subject": subject(cell),
    }


WEIGHTS = {"mode": "paper", "cells": 4, "w_d": 10.0, "w_r": 1.0, "w_p": 5.0, "c_t": 1.0, "c_p": 1.0}


def decide(depth, perimeter, cell, **params):
    return Logic({**WEIGHTS, **params}).step(arrays(depth, perimeter, cell), 0.0)["decider/verdict"]


def test_target_distance_eq18():
    assert target_distance(5, 2).tolist() == [3.0, 2.0, 1.0, 2.0, 3.0]


def test_target_attraction_eq19_target_cell_holds_1():
    assert target_attraction(5, 2).tolist() == pytest.approx([1 / 9, 1 / 4, 1, 1 / 4, 1 / 9])
    assert target_attraction(3, None).tolist() == [0.0, 0.0, 0.0]


def test_target_at_the_first_and_last_cell():
    first, last = target_attraction(4, 0), target_attraction(4, 3)
    assert first.tolist() == pytest.approx([1, 1 / 4, 1 / 9, 1 / 16])
    assert last.tolist() == pytest.approx([1 / 16, 1 / 9, 1 / 4, 1])
    assert decide([0] * 4, [0] * 4, 0)["verdict"] == "left"
    assert decide([0] * 4, [0] * 4, 3)["verdict"] == "right"


def test_force_sum_eq20():
    total = force_sum([-1.0, 0.0], [0.0, -0.5], [0.0, 1.0], 2.0, 3.0, 4.0, 0.5)
    # 0.5 * (2 * -1) = -1; 0.5 * (3 * -0.5 + 4 * 1) = 1.25
    assert total.tolist() == [-1.0, 1.25]


def test_side_tendencies_eq21_even_and_odd():
    assert side_tendencies([1.0, 2.0, 3.0, 4.0]) == (3.0, 7.0)
    assert side_tendencies([1.0] * 5) == (3.0, 2.0)  # i < 2.5 -> cells 0, 1, 2


def test_verdict_eq22_with_the_papers_logged_sums():
    assert verdict(-126.899, -110.434, 300, 512) == "right"  # uniform, scatter left
    assert verdict(-109.2, -112.2, 300, 512) == "left"  # uniform, scatter right
    assert verdict(-133.5, -113.4, 300, 512) == "right"  # non-uniform, scatter left
    # the paper reports "right" for -109.1 vs -109.4: eq 22 says left (recorded contradiction)
    assert verdict(-109.1, -109.4, 300, 512) == "left"
    # and "left" for -155.8 vs -108.2 (non-uniform, scatter right): eq 22 says right
    assert verdict(-155.8, -108.2, 300, 512) == "right"


def test_a_tie_goes_to_the_side_holding_the_target_then_left():
    assert verdict(-5.0, -5.0, 300, 512) == "right"
    assert verdict(-5.0, -5.0, 10, 512) == "left"
    assert verdict(-5.0, -5.0, None, 512) == "left"
    assert side_of_cell(255, 512) == "left" and side_of_cell(256, 512) == "right"
    # the halves meet at p = 255.5 (a target dead ahead): no side holds it, so left
    assert side_of_cell(255.5, 512) is None and verdict(-5.0, -5.0, 255.5, 512) == "left"
    assert side_of_cell(255.4, 512) == "left" and side_of_cell(255.6, 512) == "right"
    # a symmetric field with the target on cell 2 of 4 (the right half): tie broken right
    out = decide([-1, 0, 0, -1], [0, 0, 0, 0], 2, w_p=0.0)
    assert out["left"] == out["right"] == -10.0 and out["verdict"] == "right"


def test_paper_mode_body_fields():
    out = decide([-0.5, -0.5, -0.1, -0.1], [0, -1, 0, 0], 1)
    # T = 10 D' + 1 R' + 5 P'; P' = [1/4, 1, 1/4, 1/9]
    expected = [-5.0 + 1.25, -5.0 - 1 + 5, -1.0 + 1.25, -1.0 + 5 / 9]
    assert out["total"].tolist() == pytest.approx(expected)
    assert out["left"] == pytest.approx(expected[0] + expected[1])
    assert out["verdict"] == "right" and out["target_cell"] == 1 and out["mode"] == "paper"
    assert out["depth"].tolist() == [-0.5, -0.5, -0.1, -0.1]


def test_no_subject_no_verdict_and_zero_target():
    out = decide([-1, 0, 0, 0], [0, 0, 0, 0], None)
    assert out["verdict"] is None and out["target_cell"] is None
    assert out["target"].tolist() == [0.0] * 4
    assert (out["left"], out["right"]) == (-10.0, 0.0)


def test_missing_inputs_count_as_zero_and_a_wrong_size_is_refused():
    out = decide(None, None, 3)
    assert out["depth"].tolist() == [0.0] * 4 and out["verdict"] == "right"
    with pytest.raises(ValueError):
        decide([0.0] * 5, [0.0] * 4, 1)


def test_modes_force_or_restrict_the_verdict():
    depth = [-1.0, -1.0, 0.0, 0.0]  # the left is cluttered: paper says right
    assert decide(depth, [0] * 4, 0)["verdict"] == "right"
    assert decide(depth, [0] * 4, 0, mode="always-left")["verdict"] == "left"
    assert decide(depth, [0] * 4, 3, mode="always-right")["verdict"] == "right"
    target_only = decide(depth, [0] * 4, 0, mode="target-only")
    assert target_only["verdict"] == "left" and target_only["mode"] == "target-only"
    logic = Logic(WEIGHTS)
    logic.reset(overrides={"mode": "always-left"})
    assert logic.step(arrays(depth, [0] * 4, 3), 0.0)["decider/verdict"]["verdict"] == "left"
    assert decide(depth, [0] * 4, None, mode="always-left")["verdict"] is None
    with pytest.raises(ValueError):
        Logic({"mode": "coin"})


def reference_sums(clutter, seed=3):
    depth = Kinect().step(
        {"kinect/depth": {"image": room_scene(np.random.default_rng(seed), clutter)}}, 0
    )
    ring = [600, 0, 3250, 2200, 1700, 2200, 3250, 0]  # the block 0.6 m ahead of the ring
    if clutter == "left":
        ring[1] = 1350  # the nearest scatter box, seen by the front-left sensor
    if clutter == "right":
        ring[7] = 1350
    raw = {"ultrasonic/raw": {"ranges_mm": ring}, "state/turntable": {"angle": 0.0}}
    inputs = {
        "kinect/depth_array": depth["kinect/depth_array"],
        "ultrasonic/ranges": Ultrasonic().step(raw, 0)["ultrasonic/ranges"],
        "locker/subject": subject(256),  # straight ahead
    }
    return Logic().step(inputs, 0)["decider/verdict"]


@pytest.mark.parametrize("clutter", ["left", "right"])
def test_reference_room_sums(clutter):
    # The synthetic room's far returns are not the referee's (its size is checked on the
    # referee's own frames in test_referee_scenes); here the sign: clutter repels.
    out = reference_sums(clutter)
    away = {"left": "right", "right": "left"}[clutter]
    assert out[clutter] < out[away] and out["verdict"] == away


@pytest.mark.parametrize(
    ("name", "expected"), [("uniform-scatter-left", "right"), ("uniform-scatter-right", "left")]
)
def test_referee_scenes(name, expected):
    """The whole model on the referee's frames at the moment pathfinding starts."""
    sensors = pytest.importorskip("services.referee.sensors")
    from services.airmt.logic import Logic as Airmt
    from services.locker.logic import Logic as Locker
    from services.referee.profile import load_profile
    from services.referee.scenario import parse_scenario
    from services.referee.world import World

    path = Path(__file__).parents[1] / f"services/referee/scenarios/{name}.toml"
    scenario = dataclasses.replace(
        parse_scenario(path.read_text(), str(path)), robot_pose=(1.95, 3.5, 0.0)
    )
    profile = load_profile()
    world, rng = World(scenario, profile, seed=0), np.random.default_rng(0)
    depth = {"image": sensors.render_depth(world, rng)}
    raw = {"ranges_mm": sensors.render_ultrasonic(world, rng)}
    marker = Airmt().step({"airmt/frame": {"image": sensors.render_ir(world, rng)}}, 0)
    bodies = {"bodies": sensors.BodyTracker(profile).frame(world)}
    inputs = {
        "kinect/depth_array": Kinect().step({"kinect/depth": depth}, 0)["kinect/depth_array"],
        "ultrasonic/ranges": Ultrasonic().step(
            {"ultrasonic/raw": raw, "state/turntable": {"angle": 0.0}}, 0
        )["ultrasonic/ranges"],
        "locker/subject": Locker().step(
            {"airmt/marker": marker["airmt/marker"], "kinect/bodies": bodies}, 0
        )["locker/subject"],
    }
    assert inputs["locker/subject"]["how"] == "marker"
    out = Logic().step(inputs, 0)["decider/verdict"]
    assert out["verdict"] == expected
    for side in ("left", "right"):
        assert -165.0 <= out[side] <= -95.0
