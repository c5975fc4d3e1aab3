"""carmi monitor: message -> Rerun conversions by hand, then a real run saved to an .rrd."""

import os
import re
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import rerun as rr
import zenoh

from services.common import bus, codec
from services.common.vectors import samples
from services.ops import monitor
from services.statemachine import tables

REPO = Path(__file__).resolve().parents[1]
RERUN = Path(sys.executable).with_name("rerun")
TICK_NS = 100_000_000


# ---------------------------------------------------------------- pure conversions


def test_midpoint_centroid_back_to_pixels():
    # eq 2 with O = (320, 240): p' = (0, -38) is pixel (320, 202)
    assert monitor.midpoint_to_pixel([0.0, -38.0], 640, 480) == [320.0, 202.0]


def test_stamp_from_header_or_from_truth_time():
    assert monitor.stamp_of("cmd/drive", {"header": {"stamp_ns": 700_000_000}}) == 700_000_000
    assert monitor.stamp_of("referee/truth", {"t": 0.3}) == 300_000_000
    assert monitor.stamp_of("x", {}) is None


def test_state_index_and_verdict_code():
    assert monitor.state_index("pathfinding", monitor.BASE_STATES) == 3.0
    assert monitor.state_index("locked", monitor.HEAD_STATES) == 1.0
    assert monitor.state_index("dancing", monitor.BASE_STATES) == -1.0
    assert [monitor.VERDICT_CODE[v] for v in ("left", "right", None)] == [1.0, -1.0, 0.0]


def test_verdict_becomes_four_bar_charts_and_three_plots():
    views = dict(monitor.view_verdict(samples()["decider.verdict"]))
    assert sorted(p for p, a in views.items() if isinstance(a, rr.BarChart)) == [
        "decider/depth",
        "decider/perimeter",
        "decider/target",
        "decider/total",
    ]
    assert {p for p, a in views.items() if isinstance(a, rr.Scalars)} == {
        "plots/decider/L",
        "plots/decider/R",
        "plots/decider/verdict",
    }


def test_marker_without_centroid_clears_it():
    body = {**samples()["airmt.marker"], "visible": False, "centroid": None, "blobs": []}
    views = dict(monitor.view_marker(body))
    assert isinstance(views["camera/ir/centroid"], rr.Clear)


def test_state_lists_each_transition():
    views = monitor.view_state(samples()["statemachine.state"])
    lines = [p for p, a in views if p == "statemachine/transitions"]
    assert len(lines) == 1


def test_box_corners_by_hand():
    # a 2 m x 1 m box centred at (1, 0)
    flat = monitor.box_corners((1.0, 0.0), (2.0, 1.0), 0.0)
    assert np.allclose(flat, [[0.0, -0.5], [2.0, -0.5], [2.0, 0.5], [0.0, 0.5]])
    # turned a quarter left: its length now runs along y
    turned = monitor.box_corners((1.0, 0.0), (2.0, 1.0), np.pi / 2)
    assert np.allclose(turned, [[1.5, -1.0], [1.5, 1.0], [0.5, 1.0], [0.5, -1.0]])


def test_circle_and_closed_strip():
    assert np.allclose(
        monitor.circle_points((0.0, 0.0), 1.0, 4), [[1, 0], [0, 1], [-1, 0], [0, -1]]
    )
    strip = monitor.closed_strip([[0, 0], [1, 0], [1, 1]])
    assert strip.tolist() == [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 0, 0]]


def test_room_of_a_shipped_scenario():
    from services.referee.scenario import load_scenario

    path = REPO / "services" / "referee" / "scenarios" / "uniform-scatter-left.toml"
    scenario = load_scenario(path)
    views = dict(monitor.room_views(scenario))
    assert isinstance(views["world/room/walls"], rr.LineStrips3D)
    assert ("world/room/obstacles" in views) == bool(scenario.obstacles)
    outlines = [monitor.obstacle_outline(o) for o in scenario.obstacles]
    assert all(np.array_equal(o[0], o[-1]) for o in outlines)  # each outline is closed


def test_a_bad_message_is_dropped_and_counted():
    recording = rr.RecordingStream("carmi-test")  # no sink: logs go nowhere
    watcher = monitor.Monitor(recording, "carmi")
    assert watcher.handle("carmi/carmi/cmd/drive", b"\xc1garbage") is False
    assert watcher.handle("carmi/carmi/not/watched", b"") is False
    good = codec.encode("cmd.drive", {"v": 0.25, "w": -0.1}, stamp_ns=0, tick=0, seq=0, sender="t")
    assert watcher.handle("carmi/carmi/cmd/drive", good) is True
    assert (watcher.logged, watcher.dropped) == (1, 1)


# ---------------------------------------------------------------- a real run


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def quiet_rerun_env(tmp_path: Path) -> dict:
    """The rerun CLI with its config in tmp_path and analytics disabled there."""
    env = {**os.environ, "XDG_CONFIG_HOME": str(tmp_path / "cfg")}
    env["XDG_DATA_HOME"] = str(tmp_path / "data")
    subprocess.run([RERUN, "analytics", "disable"], env=env, capture_output=True, timeout=60)
    return env


def depth_image(tick: int) -> np.ndarray:
    """424 x 512 mm, a wall at 1500 mm plus 10 mm per tick: easy to find in the dump."""
    return np.full((424, 512), 1500 + 10 * tick, dtype=np.uint16)


def verdict(tick: int) -> dict:
    cells = np.array([-0.25, -0.5, -1.0, -0.0625])
    target = np.array([0.25, 1.0, 0.25, 0.125])
    total = cells * 1.5 + target
    return {
        "depth": cells,
        "perimeter": cells * 0.5,
        "target": target,
        "total": total,
        "left": 0.375 + tick,  # any exact binary fraction, distinct per tick
        "right": -1.5,
        "verdict": "left",
        "target_cell": 1,
        "mode": "paper",
        "plan": None,
        "path": np.zeros((0, 2)),
    }


def messages(tick: int) -> list[tuple[str, bytes]]:
    """One message of each kind the monitor draws, stamped for this tick."""
    base = samples()
    bodies = {
        "kinect/depth": ("kinect.depth", {"image": depth_image(tick)}),
        "airmt/frame": ("airmt.frame", {"image": np.zeros((480, 640), np.uint8)}),
        "airmt/marker": ("airmt.marker", base["airmt.marker"]),
        "locker/subject": ("locker.subject", base["locker.subject"]),
        "decider/verdict": ("decider.verdict", verdict(tick)),
        "statemachine/state": ("statemachine.state", base["statemachine.state"]),
        "state/odometry": ("state.odometry", base["state.odometry"]),
        "cmd/drive": ("cmd.drive", base["cmd.drive"]),
    }
    out = []
    for seq, (topic, (schema, body)) in enumerate(bodies.items()):
        stamp = tick * TICK_NS
        payload = codec.encode(schema, body, stamp_ns=stamp, tick=tick, seq=seq, sender="test")
        out.append((topic, payload))
    truth = {
        "t": tick * 0.1,
        "tick": tick,
        "robot": {"x": 0.1 * tick, "y": 0.0, "yaw": 0.0, "head": 0.0, "v": 1.0, "w": 0.0},
        "persons": [{"id": "p1", "role": "subject", "x": 3.0, "y": 1.0, "yaw": 0.0}],
    }
    out.append(("referee/truth", msgpack.packb(truth)))
    return out


def start_monitor(rrd: Path, endpoint: str) -> subprocess.Popen:
    argv = [sys.executable, "-m", "services.ops.monitor", "--mode", "peer"]
    argv += ["--listen", endpoint, "--cfg", "connect/endpoints:[]", "--save", str(rrd), "--raw"]
    argv += ["--duration", "60"]  # a bound only: the test stops it with SIGINT
    argv += ["--scenario", str(REPO / "services/referee/scenarios/uniform-scatter-left.toml")]
    proc = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, text=True)
    ready, _, _ = select.select([proc.stdout], [], [], 30)
    line = proc.stdout.readline()
    assert ready and "watching carmi/carmi/" in line and "kinect/depth," in line
    return proc


def publish_ticks(endpoint: str, ticks: int) -> None:
    conf = bus.build_config(mode="peer", connect=[endpoint], cfg=["listen/endpoints:[]"])
    with bus.open_session(conf) as session:
        put_when_watched(session, range(ticks))
        wait_logged(session, ticks * len(messages(0)))


def wait_logged(session, count: int, timeout_s: float = 30.0) -> None:
    """Until the monitor says it drew `count` messages: stopped earlier, a loaded machine
    lost the last tick still queued in it (CI, 2026-12-17)."""
    deadline = time.monotonic() + timeout_s
    while True:
        replies = list(session.get(bus.key("carmi", "monitor/status"), timeout=5.0))
        status = [msgpack.unpackb(r.ok.payload.to_bytes()) for r in replies if r.ok]
        # named like a service's status: readers of <robot>/*/status key replies by it
        assert all(st["service"] == "monitor" for st in status), status
        if status and status[0]["logged"] >= count:
            return
        assert time.monotonic() < deadline, f"the monitor drew {status} of {count} messages"
        time.sleep(0.1)


def put_when_watched(session, ticks, timeout_s: float = 30.0) -> None:
    """Every message of each tick, once the monitor's subscriptions reached a publisher of
    every topic: a fixed wait lost messages on a loaded machine (here and through the
    router)."""
    topics = {topic for topic, _ in messages(0)}
    # Block, not the default drop: a burst of 3 ticks (3.5 MB of images) on a loaded machine
    # filled the queue and lost 17 of 27 messages in the publisher (CI, 2026-12-17), before
    # the monitor under test saw them
    block = zenoh.CongestionControl.BLOCK
    pubs = {
        t: session.declare_publisher(bus.key("carmi", t), congestion_control=block)
        for t in sorted(topics)
    }
    deadline = time.monotonic() + timeout_s
    while not all(p.matching_status.matching for p in pubs.values()):
        assert time.monotonic() < deadline, "the monitor never subscribed"
        time.sleep(0.05)
    for tick in ticks:
        for topic, payload in messages(tick):
            pubs[topic].put(payload)
    time.sleep(0.5)
    for pub in pubs.values():
        pub.undeclare()


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("monitor")
    rrd = tmp / "run.rrd"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_monitor(rrd, endpoint)
    try:
        publish_ticks(endpoint, ticks=3)
    finally:
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=20)
        proc.stdout.close()
    assert code == 0
    env = quiet_rerun_env(tmp)
    return rrd, env


def rrd_print(rrd: Path, env: dict, *flags: str) -> str:
    done = subprocess.run(
        [RERUN, "rrd", "print", *flags, str(rrd)], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_rerun_verifies_the_recording(recording):
    rrd, env = recording
    done = subprocess.run([RERUN, "rrd", "verify", str(rrd)], env=env, capture_output=True)
    assert done.returncode == 0, done.stderr


def test_recording_holds_images_arrays_and_states(recording):
    summary = rrd_print(*recording)
    entities = set(re.findall(r" - (/\S+) - data columns: \[([^\]]*)\]", summary))
    by_path = {}
    for path, columns in entities:
        by_path.setdefault(path, set()).update(columns.replace(",", " ").split())
    assert "DepthImage:buffer" in by_path["/camera/depth/image"]
    assert "Image:buffer" in by_path["/camera/ir/image"]
    for name in ("depth", "perimeter", "target", "total"):
        assert "BarChart:values" in by_path[f"/decider/{name}"], name
    for plot in ("L", "R", "verdict"):
        assert "Scalars:scalars" in by_path[f"/plots/decider/{plot}"], plot
    assert "TextLog:text" in by_path["/statemachine/state"]
    assert "Points3D:positions" in by_path["/world/truth/persons"]
    assert "Points3D:positions" in by_path["/world/odometry/robot"]
    assert "Points2D:positions" in by_path["/camera/ir/centroid"]
    assert "LineStrips3D:strips" in by_path["/world/room/walls"]


def test_each_tick_is_on_the_stamp_timeline(recording):
    dump = rrd_print(*recording, "-vvv")
    # L = 0.375 + tick for ticks 0, 1, 2, each at its tick's stamp (PT0.1S = 100 ms)
    for value in ("[0.375]", "[1.375]", "[2.375]"):
        assert value in dump, value
    for stamp in ("PT0.1S", "PT0.2S"):
        assert stamp in dump, stamp


# ---------------------------------------------------------------- through the robot's router


def test_monitor_logs_in_through_the_router_and_records(tmp_path):
    from services.ops.acl_probe import (
        MONITOR,
        ROUTER_CONFIG,
        SERVICES,
        client,
        start_router,
        stop,
        write_dictionary,
    )
    from services.ops.zconfig import credentials

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start_router(ROUTER_CONFIG, endpoint, write_dictionary(tmp_path))
    rrd = tmp_path / "remote.rrd"
    argv = [sys.executable, "-m", "services.ops.monitor", "--mode", "client"]
    argv += ["--connect", endpoint, "--save", str(rrd), "--duration", "60", "--raw"]
    for item in credentials(*MONITOR):
        argv += ["--cfg", item]
    proc = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 30)
        assert ready and "watching" in proc.stdout.readline()
        with client(endpoint, *SERVICES) as services:
            put_when_watched(services, [4])
    finally:
        code = stop_monitor(proc)
        assert stop(router) == 0
    assert code == 0
    dump = rrd_print(rrd, quiet_rerun_env(tmp_path), "-vvv")
    assert "/decider/total" in dump and "[4.375]" in dump  # L of tick 4


def stop_monitor(proc: subprocess.Popen) -> int:
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()


def test_serve_binds_loopback_and_stops_its_server(tmp_path):
    port = free_port()
    argv = [sys.executable, "-m", "services.ops.monitor", "--mode", "peer"]
    argv += ["--cfg", "connect/endpoints:[]", "--listen", f"tcp/127.0.0.1:{free_port()}"]
    argv += ["--serve", "--port", str(port), "--duration", "60"]
    env = quiet_rerun_env(tmp_path)
    proc = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, text=True, env=env)
    try:
        lines = []
        while not any("watching" in line for line in lines):
            ready, _, _ = select.select([proc.stdout], [], [], 30)
            assert ready, lines
            lines.append(proc.stdout.readline())
        assert f"rerun+http://127.0.0.1:{port}/proxy" in "".join(lines)
        with socket.create_connection(("127.0.0.1", port), timeout=5):
            pass
    finally:
        code = stop_monitor(proc)
    assert code == 0
    with socket.socket() as sock:  # the server went with the monitor
        assert sock.connect_ex(("127.0.0.1", port)) != 0


def test_the_monitor_plots_every_state_of_the_loops():
    # the monitor keeps its own copy (it does not import the statemachine): kept in step here
    from services.statemachine import loops

    assert monitor.BASE_STATES == loops.BASE_STATES
    assert set(monitor.HEAD_STATES) == set(tables.states_of(loops.HEAD_TABLE))


def test_a_monitor_on_the_bus_does_not_upset_the_launchers_status_wait(tmp_path):
    # the monitor's status shares <robot>/*/status with the services' (a reply without
    # `service` made wait_connected raise KeyError)
    from services.referee.local import wait_connected

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_monitor(tmp_path / "wait.rrd", endpoint)
    try:
        conf = bus.build_config(mode="peer", connect=[endpoint], cfg=["listen/endpoints:[]"])
        with bus.open_session(conf) as session:
            assert wait_connected(session, "carmi", ["kinect"], timeout=1.0) == ["kinect"]
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
        proc.stdout.close()


def test_by_default_the_monitor_takes_the_previews_not_the_raw_frames():
    default, raw = monitor.watched_topics(), monitor.watched_topics(raw=True)
    assert {"preview/ir", "preview/depth"} <= set(default)
    assert not {"airmt/frame", "kinect/depth"} & set(default)
    assert {"airmt/frame", "kinect/depth"} <= set(raw)
    assert not {"preview/ir", "preview/depth"} & set(raw)
    assert set(default) - {"preview/ir", "preview/depth"} == set(raw) - {
        "airmt/frame",
        "kinect/depth",
    }


def test_previews_are_drawn_as_encoded_jpeg_or_as_depth_from_a_16_bit_png():
    import cv2

    depth = np.array([[0, 1000], [4500, 65535]], dtype=np.uint16)
    png = cv2.imencode(".png", depth)[1].tobytes()
    jpeg = cv2.imencode(".jpg", np.zeros((4, 4), np.uint8))[1].tobytes()
    ((path, image),) = monitor.view_preview_ir({"data": jpeg})
    assert path == "camera/ir/image" and isinstance(image, rr.EncodedImage)
    ((path, image),) = monitor.view_preview_depth({"encoding": "mono16", "data": png})
    assert path == "camera/depth/image" and isinstance(image, rr.DepthImage)
    assert (monitor.decode_png16(png) == depth).all()
    ((_, image),) = monitor.view_preview_depth({"encoding": "bgr8", "data": jpeg})
    assert isinstance(image, rr.EncodedImage)
    with pytest.raises(ValueError):
        monitor.decode_png16(jpeg)  # 8-bit: not the millimetres
