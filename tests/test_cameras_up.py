"""`carmi up --sources`: the robot's camera sources start instead of the referee, and the
pipeline runs free on them; simulation runs never start a source."""

import argparse
import subprocess
import sys

import numpy as np

from services.common import bus
from services.common.launch import free_ports
from services.common.topology import (
    ALL_SERVICES,
    ROBOT_SERVICES,
    SERVICE_ORDER,
    SOURCES,
    load_topology,
)
from services.ops import up as up_cli
from tests.busutil import Collector, wait_until
from tests.test_ircam import referee_ir_frames, write_video


def test_the_topology_marks_the_sources_and_lock_step_runs_leave_them_out():
    topology = load_topology()
    assert topology.sources() == list(SOURCES)
    assert not set(SOURCES) & set(SERVICE_ORDER)  # what the referee starts and resets
    assert not set(SOURCES) & set(ALL_SERVICES)
    for name in SOURCES:
        assert topology.services[name].inputs == ()
    # the sources publish what the referee publishes in simulation
    referee = set(topology.services["referee"].outputs)
    assert {t for s in SOURCES for t in topology.services[s].outputs} <= referee


def test_up_starts_the_referee_or_the_sources_never_both():
    assert "referee" in up_cli.up_names(False)
    assert not set(SOURCES) & set(up_cli.up_names(False))
    robot = up_cli.up_names(True)
    assert set(SOURCES) <= set(robot) and "referee" not in robot


def test_up_processes_sources_passes_realtime_and_the_config_dir(tmp_path, monkeypatch):
    (tmp_path / "ircam.toml").write_text("[params]\n")
    seen = {}

    class Stopped:
        def wait(self, timeout=None):
            return True

    def spawn(names, ports, robot, extra=(), extra_for=None, sched=None):
        seen.update(names=names, extra=list(extra), extra_for=extra_for)
        return []

    monkeypatch.setattr(up_cli, "spawn_processes", spawn)
    monkeypatch.setattr(up_cli, "install_stop_handlers", Stopped)
    args = argparse.Namespace(
        realtime=False,
        log_level="WARNING", processes=True, sources=True, config_dir=str(tmp_path),
        robot="carmi", sched=None,
    )  # fmt: skip
    assert up_cli.up_command(args) == 0
    assert seen["names"] == list(ROBOT_SERVICES) and seen["extra"] == ["--realtime"]
    assert seen["extra_for"] == {"ircam": ["--config", str(tmp_path / "ircam.toml")]}


def test_carmi_up_sources_runs_the_pipeline_on_recorded_camera_frames(tmp_path):
    write_video(tmp_path / "ir.mkv", referee_ir_frames(8), 20.0)
    depth = tmp_path / "depth"
    depth.mkdir()
    np.save(depth / "stack.npy", np.full((3, 424, 512), 2000, dtype=np.uint16))
    (tmp_path / "ircam.toml").write_text(
        f'[params]\ndevice = "{tmp_path / "ir.mkv"}"\nloop = true\n'
    )
    (tmp_path / "depthcam.toml").write_text(
        f'[params]\ndriver = "replay"\nreplay_path = "{depth}"\nloop = true\n'
    )
    (port,) = free_ports(1)
    argv = [sys.executable, "-m", "services.cli", "up", "--sources", "--config-dir", str(tmp_path)]
    argv += ["--listen", f"tcp/127.0.0.1:{port}", "--cfg", "connect/endpoints:[]"]
    up = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True)
    try:
        with bus.open_session(
            connect=[f"tcp/127.0.0.1:{port}"], cfg=["listen/endpoints:[]"]
        ) as session:
            markers = Collector(session, bus.key("carmi", "airmt/marker"), "airmt.marker")
            arrays = Collector(
                session, bus.key("carmi", "kinect/depth_array"), "kinect.depth_array"
            )

            def alive() -> set[str]:
                replies = session.liveliness().get("carmi/carmi/*/alive")
                return {str(r.ok.key_expr).split("/")[-2] for r in replies if r.ok}

            assert wait_until(lambda: alive() >= set(ROBOT_SERVICES), timeout=60), alive()
            assert "referee" not in alive()
            marker = markers.get(20.0)
            assert marker["visible"] and marker["header"]["tick"] == -1
            array = arrays.get(20.0)
            assert np.allclose(array["means_m"], 2.0)
            markers.close()
            arrays.close()
    finally:
        up.terminate()
        _, err = up.communicate(timeout=30)
    assert up.returncode == 0, err[-2000:]
