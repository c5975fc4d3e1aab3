"""The IR camera source: device names, V4L2 controls, file pacing, and a recorded video of
the referee's IR frames played through the source (its own process) into airmt."""

import math
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from services.airmt.logic import Logic as Airmt
from services.common import bus
from services.common.launch import free_ports
from services.common.params import load_params
from services.common.runtime import ServiceShell
from services.common.source import SourceShell, SourceUnavailable
from services.ircam import logic as L
from services.ircam.service import CaptureSource, apply_controls
from services.referee import sensors
from services.referee.profile import load_profile
from services.referee.world import World
from services.tools.bench.render import bench_scenario
from tests.busutil import Collector, loopback_pair, wait_until

# FFV1 is lossless and the OpenCV wheel's FFmpeg writes it (checked: a random grey frame
# written with isColor=False decodes to three equal channels holding the same values).
FOURCC = "FFV1"


def test_device_names():
    assert L.parse_device("0") == 0 and L.parse_device(" 2 ") == 2
    assert L.parse_device("/dev/carmi-ircam") == "/dev/carmi-ircam"
    assert L.source_kind(0) == "v4l2" and L.source_kind("/dev/video4") == "v4l2"
    assert L.source_kind("rtsp://cam/ir") == "stream"
    assert L.source_kind("run.mkv") == "file"
    assert L.device_node(3) == "/dev/video3"


def test_a_missing_device_or_file_is_named_before_opencv_is_asked(tmp_path):
    assert "no V4L2 device /dev/carmi-nothing" in L.missing_reason("/dev/carmi-nothing", "v4l2")
    assert "no such file" in L.missing_reason(str(tmp_path / "x.mkv"), "file")
    assert L.missing_reason("rtsp://127.0.0.1/ir", "stream") is None
    p = {**load_params("ircam"), "device": str(tmp_path / "gone.mkv")}
    with pytest.raises(SourceUnavailable, match="gone.mkv"):
        CaptureSource(p)


def test_requested_controls_leave_unset_ones_alone():
    p = {**load_params("ircam"), "exposure": 50, "gain": 0, "fps": 60}
    got = {name: value for name, _, value in L.requested_controls(p)}
    # shipped: auto exposure manual; width/height 0 = the device's own size
    assert got == {"fps": 60.0, "auto_exposure": 1.0, "exposure": 50.0, "gain": 0.0}


def test_control_outcome_reads_back():
    assert L.control_outcome("exposure", 50, True, 50.0) is None
    assert L.control_outcome("exposure", 500, True, 498.0) is None  # the device's own steps
    refused = L.control_outcome("gain", 4, False, -1.0)
    assert "no such control" in refused and "gain" in refused
    ignored = L.control_outcome("exposure", 50, True, 156.0)
    assert "reads back 156" in ignored


class FakeCapture:
    """A V4L2 capture with an exposure and auto exposure, no gain, rounding fps to 30."""

    def __init__(self):
        self.props = {cv2.CAP_PROP_AUTO_EXPOSURE: 3.0, cv2.CAP_PROP_EXPOSURE: 156.0}

    def set(self, prop, value):
        if prop == cv2.CAP_PROP_FPS:
            self.props[prop] = 30.0
            return True
        if prop in self.props:
            self.props[prop] = float(value)
            return True
        return False

    def get(self, prop):
        return self.props.get(prop, -1.0)


def test_controls_are_set_in_order_and_each_refusal_logged_once(caplog):
    p = {**load_params("ircam"), "exposure": 20, "gain": 2, "fps": 60}
    cap = FakeCapture()
    with caplog.at_level("WARNING", logger="carmi.ircam"):
        readback = apply_controls(cap, p, "v4l2 /dev/x")
    assert readback == {"fps": 30.0, "auto_exposure": 1.0, "exposure": 20.0, "gain": -1.0}
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2, lines
    assert "fps: asked 60, the device reads back 30" in lines[0]
    assert "gain: the device has no such control" in lines[1]


def test_to_grey():
    grey = np.arange(12, dtype=np.uint8).reshape(3, 4)
    assert np.array_equal(L.to_grey(grey, 8), grey)
    bgr = np.repeat(grey[:, :, None], 3, axis=2)
    assert np.array_equal(L.to_grey(bgr, 8), grey)  # equal channels give the grey back
    y16 = (grey.astype(np.uint16) << 8) + 255
    assert np.array_equal(L.to_grey(y16, 8), grey)
    assert L.to_grey(None, 8) is None
    assert L.to_grey(np.zeros((3, 4), np.float32), 8) is None
    assert L.to_grey(np.zeros((3, 4, 2), np.uint8), 8) is None


def test_logic_drops_and_counts_what_is_no_image():
    logic = L.Logic()
    assert logic.step({"frame": None}, 0.0) == {} and logic.dropped == 1
    out = logic.step({"frame": np.zeros((240, 320), np.uint8)}, 0.0)
    assert out["airmt/frame"]["image"].shape == (240, 320)


def test_playback_rate():
    p = load_params("ircam")
    assert L.playback_fps(p, 25.0) == 25.0
    assert L.playback_fps({**p, "file_fps": 10}, 25.0) == 10.0
    assert L.playback_fps({**p, "fast": True}, 25.0) == 0.0
    assert L.playback_fps(p, float("nan")) == 0.0
    assert L.frame_due(100.0, 5, 20.0) == pytest.approx(100.25)


# ---------------------------------------------------------------- recorded referee frames


def referee_ir_frames(n: int, seed: int = 3) -> list[np.ndarray]:
    """n IR frames of the bench room (three people ahead), the head sweeping +-12 deg."""
    world = World(bench_scenario(obstacles=10, seed=seed), load_profile(), seed)
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n):
        world.head, world.t = math.radians(12.0) * math.sin(0.5 * i), 0.1 * i
        frames.append(sensors.render_ir(world, rng))
    return frames


def write_video(path, frames, fps: float) -> None:
    h, w = frames[0].shape
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*FOURCC), fps, (w, h), False)
    assert writer.isOpened(), f"OpenCV cannot write {FOURCC}"
    for f in frames:
        writer.write(f)
    writer.release()


def direct_markers(frames) -> list[dict]:
    logic = Airmt({"roi": False})  # each frame on its own, as the chain's airmt below
    return [logic.step({"airmt/frame": {"image": f}}, 0.0)["airmt/marker"] for f in frames]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    frames = referee_ir_frames(16)
    path = tmp_path_factory.mktemp("ircam") / "referee-ir.mkv"
    write_video(path, frames, 20.0)
    return path, frames


def test_the_file_plays_at_its_own_rate_once(recording):
    path, frames = recording
    now = [0.0]
    slept = []

    def sleep(s):
        slept.append(s)
        now[0] += s

    source = CaptureSource(
        {**load_params("ircam"), "device": str(path)}, clock=lambda: now[0], sleep=sleep
    )
    assert source.kind == "file" and source.fps == 20.0
    got = [source.read() for _ in range(len(frames))]
    assert source.read() is None and source.finished
    assert sum(slept) == pytest.approx((len(frames) - 1) / 20.0)
    assert all(np.array_equal(L.to_grey(g, 8), f) for g, f in zip(got, frames, strict=True))
    source.close()


def test_a_looping_file_starts_again(recording):
    path, frames = recording
    p = {**load_params("ircam"), "device": str(path), "loop": True, "fast": True}
    source = CaptureSource(p)
    got = [source.read() for _ in range(len(frames) + 2)]
    assert source.loops == 1 and not source.finished
    assert np.array_equal(L.to_grey(got[-1], 8), frames[1])
    source.close()


def test_a_frame_of_another_size_goes_out_at_its_own_size(tmp_path):
    frames = [np.full((120, 160), 10 * i, np.uint8) for i in range(3)]
    write_video(tmp_path / "small.mkv", frames, 30.0)
    p = {**load_params("ircam"), "device": str(tmp_path / "small.mkv"), "fast": True}
    a, b = loopback_pair()
    markers = Collector(b, bus.key("carmi", "airmt/marker"), "airmt.marker")
    airmt = ServiceShell(b, "airmt", Airmt(), realtime=True)
    time.sleep(0.5)  # the routes between the two sessions
    shell = SourceShell(a, "ircam", L.Logic(p), CaptureSource(p))
    try:
        assert shell.done.wait(10.0) and shell.exit_code == 0
        m = markers.get(5.0)
        assert (m["width"], m["height"]) == (160, 120)
    finally:
        shell.close()
        airmt.close()
        markers.close()
        b.close()
        a.close()


def test_referee_frames_through_the_ir_source_process_give_the_same_markers(recording, tmp_path):
    """The video's frames, played by `python -m services.ircam` (its own process) into an
    airmt shell over the bus, give each frame the marker airmt finds on it directly."""
    path, frames = recording
    expected = direct_markers(frames)
    assert all(m["visible"] for m in expected)
    known = {f.tobytes(): i for i, f in enumerate(frames)}
    config = tmp_path / "ircam.toml"
    config.write_text(f'[params]\ndevice = "{path}"\nloop = true\n')
    (port,) = free_ports(1)
    argv = [sys.executable, "-m", "services.ircam", "--config", str(config)]
    argv += ["--listen", f"tcp/127.0.0.1:{port}", "--cfg", "connect/endpoints:[]"]
    source = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True)
    try:
        session = bus.open_session(connect=[f"tcp/127.0.0.1:{port}"], cfg=["listen/endpoints:[]"])
        seen_frames = Collector(session, bus.key("carmi", "airmt/frame"), "airmt.frame")
        markers = Collector(session, bus.key("carmi", "airmt/marker"), "airmt.marker")
        airmt = ServiceShell(session, "airmt", Airmt({"roi": False}), realtime=True)
        index_of_stamp, got = {}, {}

        def drain() -> bool:
            while not seen_frames.items.empty():
                f = seen_frames.get()
                index_of_stamp[f["header"]["stamp_ns"]] = known.get(f["image"].tobytes())
            while not markers.items.empty():
                m = markers.get()
                index = index_of_stamp.get(m["header"]["stamp_ns"])
                if index is not None:
                    got.setdefault(index, m)
            return len(got) == len(frames)

        try:
            assert wait_until(drain, timeout=40.0), f"markers for frames {sorted(got)}"
        finally:
            airmt.close()
            markers.close()
            seen_frames.close()
            session.close()
        assert None not in index_of_stamp.values(), "a played frame differs from the recording"
        for i, m in got.items():
            assert (m["width"], m["height"]) == (640, 480)
            assert m["count"] == expected[i]["count"], i
            gap = np.subtract(m["centroid"], expected[i]["centroid"])
            assert float(np.hypot(*gap)) <= 0.5, (i, m["centroid"], expected[i]["centroid"])
    finally:
        source.terminate()
        _, err = source.communicate(timeout=15)
    assert source.returncode == 0, err
