"""bench stages: the printed structure (timings are read by people, never asserted)."""

import json
import math

import numpy as np

from services.airmt.logic import Logic as Airmt
from services.tools.bench.stages import bench_stages, main, synthetic_depth, synthetic_ir

STAGES = {
    "airmt.marker",
    "decider.plan",
    "decider.verdict",
    "kinect.bodies_from_depth",
    "kinect.depth_array",
    "locker.subject",
    "mapper.update",
    "mapper.update_turning",
    "ultrasonic.perimeter",
}


def test_bench_stages_structure():
    out = bench_stages(n=10, seed=1)
    assert set(out) == {"stages"} and set(out["stages"]) == STAGES
    for figures in out["stages"].values():
        assert set(figures) == {"median_ms", "p99_ms", "n"} and figures["n"] == 10
        assert 0 < figures["median_ms"] <= figures["p99_ms"]


def test_main_prints_json(capsys):
    assert main(["--n", "5"]) == 0
    assert set(json.loads(capsys.readouterr().out)["stages"]) == STAGES


def test_synthetic_depth_floor_and_box():
    rng = np.random.default_rng(0)
    image = synthetic_depth(rng, [(-0.5, 0.5, 1.5, 2.0, 1.2)], noise=0.0, invalid=0.0)
    assert image.shape == (424, 512) and image.dtype == np.uint16
    assert image[212, 256] == 1500  # the box face straight ahead
    f_v = 212 / math.tan(math.radians(30.0))
    assert image[423, 10] == round(1000 * 0.9 / ((423.5 - 212) / f_v))  # the floor: 1562 mm
    assert image[100, 10] == 0  # above the horizon nothing is in range


def test_synthetic_ir_vest_is_found_and_the_stray_refused():
    image = synthetic_ir(np.random.default_rng(0), centre=(330.0, 250.0))
    marker = Airmt().step({"airmt/frame": {"image": image}}, 0.0)["airmt/marker"]
    assert marker["count"] == 8 and marker["rejected"] == 1
    assert np.allclose(marker["centroid"], [10.0, 10.0], atol=0.5)
