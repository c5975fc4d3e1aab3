"""The preview node: what is due when, what it encodes, and that it never holds up a
lock-step run (it is not among the services the referee waits for)."""

import cv2
import numpy as np
import pytest

from services.common import codec
from services.common.topology import SERVICE_ORDER, load_topology
from services.preview import logic
from services.preview.logic import Logic


def frame(image) -> dict:
    return {"image": image}


def ir_image() -> np.ndarray:
    image = np.zeros((480, 640), np.uint8)
    image[200:210, 300:310] = 255  # one LED
    return image


def depth_image() -> np.ndarray:
    depth = np.tile(np.linspace(500, 4000, 512).astype(np.uint16), (424, 1))
    depth[:10] = 0  # no return
    return depth


def test_due_once_a_whole_period_passed_or_time_went_back():
    assert logic.due(0.0, None, 5.0)
    assert not logic.due(0.1, 0.0, 5.0)
    assert logic.due(0.2, 0.0, 5.0)
    assert logic.due(0.2 - 1e-9, 0.0, 5.0)  # a stamp rounded to the nanosecond
    assert logic.due(0.05, 3.0, 5.0)  # a new trial
    assert logic.due(0.01, 0.0, 0.0)  # rate 0: every frame


def test_at_10_hz_ticks_and_5_hz_previews_every_other_tick_has_one():
    node = Logic()
    inputs = {"airmt/frame": frame(ir_image()), "kinect/depth": frame(depth_image())}
    sent = [sorted(node.step(inputs, k * 0.1)) for k in range(6)]
    both = ["preview/depth", "preview/ir"]
    assert sent == [both, [], both, [], both, []]


def test_the_ir_preview_is_a_jpeg_of_the_frame():
    out = Logic().step({"airmt/frame": frame(ir_image())}, 0.0)
    msg = out["preview/ir"]
    assert (msg["format"], msg["encoding"], msg["width"], msg["height"]) == (
        "jpeg",
        "mono8",
        640,
        480,
    )
    back = cv2.imdecode(np.frombuffer(msg["data"], np.uint8), cv2.IMREAD_UNCHANGED)
    assert back.shape == (480, 640) and back[205, 305] > 200 and back[0, 0] < 20
    assert len(msg["data"]) < 640 * 480 / 20  # the point of it


def test_a_png_depth_preview_is_the_millimetres_exactly():
    node = Logic({"depth_format": "png"})
    msg = node.step({"kinect/depth": frame(depth_image())}, 0.0)["preview/depth"]
    assert (msg["format"], msg["encoding"]) == ("png", "mono16")
    back = cv2.imdecode(np.frombuffer(msg["data"], np.uint8), cv2.IMREAD_UNCHANGED)
    assert back.dtype == np.uint16 and (back == depth_image()).all()


def test_the_jpeg_depth_preview_is_colour_mapped_with_no_return_black():
    colours = logic.depth_colours(np.array([[0, 4500, 9000]], np.uint16), 4500)
    assert colours.shape == (1, 3, 3) and colours[0, 0].tolist() == [0, 0, 0]
    assert colours[0, 1].tolist() == colours[0, 2].tolist()  # beyond the far end: clipped
    msg = Logic().step({"kinect/depth": frame(depth_image())}, 0.0)["preview/depth"]
    assert (msg["format"], msg["encoding"], msg["depth_max_mm"]) == ("jpeg", "bgr8", 4500.0)


def test_previews_fit_their_schema_on_both_keys():
    out = Logic().step({"airmt/frame": frame(ir_image()), "kinect/depth": frame(depth_image())}, 0)
    for topic, body in out.items():
        schema = load_topology().schema_of(topic)
        payload = codec.encode(schema, body, stamp_ns=0, tick=0, seq=0, sender="preview")
        assert codec.decode(payload, schema)["data"] == body["data"]


def test_an_unknown_depth_format_is_refused():
    with pytest.raises(ValueError, match="depth_format 'gif'"):
        Logic({"depth_format": "gif"})


def test_the_preview_node_is_wired_but_no_lock_step_run_waits_for_it():
    topology = load_topology()
    spec = topology.services["preview"]
    assert spec.inputs == ("airmt/frame", "kinect/depth")
    assert spec.outputs == ("preview/ir", "preview/depth")
    assert "preview" not in SERVICE_ORDER
    for topic in spec.outputs:
        assert topology.subscribers_of(topic) == []  # no service and not the referee


def test_a_referee_trial_with_the_preview_node_running_is_the_same_trial():
    from services.referee import runner
    from services.referee.engine import Engine
    from services.referee.local import services_up
    from services.referee.scenario import load_scenario
    from tests.test_e2e import SCENARIOS, trajectory

    scenario = load_scenario(SCENARIOS / "empty.toml")
    runs = []
    for names in (SERVICE_ORDER, (*SERVICE_ORDER, "preview")):
        with services_up(False, names=names) as (session, _):
            engine = Engine(session)
            engine.wait_ready(scenario)
            options = runner.RunOptions(trials=1, alternate=False)
            runs.append(runner.run_scenario(engine, scenario, options))
            engine.close()
    assert runs[1].result["trials"][0]["outcome"] == "success"
    assert trajectory(runs[0]) == trajectory(runs[1])


def test_bench_monitor_counts_the_previews_for_a_default_monitor_and_frames_for_raw():
    from services.tools.bench.monitor import bench_monitor

    out = bench_monitor(n=30)
    default, raw = out["monitor_default"]["per_key_bytes_per_s"], out["monitor_raw"]
    assert {"preview/ir", "preview/depth"} <= set(default)
    assert not {"airmt/frame", "kinect/depth"} & set(default)
    assert {"airmt/frame", "kinect/depth"} <= set(raw["per_key_bytes_per_s"])
    assert raw["bytes_per_s"] > out["monitor_default"]["bytes_per_s"] > 0
    assert out["record_default_keys"]["messages"] > 0 and out["frames_published"] == 30


def test_an_empty_frame_gives_no_preview_and_is_counted():
    """The fuzz's cv2.error: OpenCV's encoders refuse a 0 x 0 image."""
    logic = Logic()
    empty = {"airmt/frame": {"image": np.zeros((0, 0), np.uint8)}, "kinect/depth": None}
    assert logic.step(empty, 0.0) == {}
    assert logic.counters == {"empty_frame": 1}
    frame = {"airmt/frame": {"image": np.zeros((4, 4), np.uint8)}, "kinect/depth": None}
    assert logic.step(frame, 0.0)["preview/ir"]["width"] == 4  # still due: none went out
