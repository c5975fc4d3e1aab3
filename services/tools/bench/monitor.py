"""`carmi bench monitor`: what a monitor over Wi-Fi pulls, and what `carmi record` writes.

The robot's side runs in this process: referee-like sensor messages at 30 Hz (rendered
from a scenario's world as the referee renders them, a second of motion rendered before
and cycled) into every service in free-running mode, the preview node among them. On a
second Zenoh session, linked to the first over loopback TCP as a monitor is through the
robot's router, a default monitor's subscriptions (previews) and a `--raw` one's count the
payload bytes they receive, and `carmi record`'s recorder writes the default key set (every
key of the topology) to a temporary file. Prints one JSON object (docs/recording.md).
"""

import os
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from services.common import bus
from services.common.launch import free_ports, start_shell
from services.common.runtime import Outbox
from services.common.topology import ROBOT_EXTRAS, SERVICE_ORDER, load_topology
from services.ops import monitor
from services.ops.bag import BusRecorder
from services.referee import sensors
from services.referee.engine import sensor_stream
from services.referee.profile import load_profile
from services.referee.scenario import load_scenario
from services.referee.world import World

SCENARIO = Path(__file__).resolve().parents[2] / "referee" / "scenarios" / "uniform-clear.toml"
CAMERA_HZ = 30.0
GOAL_MBIT_S = 10.0
WARMUP_S = 1.0


def referee_like_frames(count: int, hz: float, seed: int = 1) -> list[list[tuple[str, dict]]]:
    """`count` instants of every sensor message, the robot driving a slow arc."""
    scenario = load_scenario(SCENARIO)
    profile = load_profile(scenario.robot_profile)
    world, rng = World(scenario, profile, seed), np.random.default_rng(seed)
    tracker = sensors.BodyTracker(profile)
    frames = []
    for _ in range(count):
        bodies = tracker.frame(world)
        frames.append(list(sensor_stream(world, rng, bodies, int(world.t * 1e9))))
        world.step(0.3, 0.1, 0.0, 0.0, 1.0 / hz)
    return frames


class ByteCounter:
    """Payload bytes and messages per key on the subscriptions it declares."""

    def __init__(self, session, robot: str, topics):
        self.bytes: dict[str, int] = defaultdict(int)
        self.counting = False
        self.subs = [session.declare_subscriber(bus.key(robot, t), self._on(t)) for t in topics]

    def _on(self, topic: str):
        def on_sample(sample) -> None:
            if self.counting:
                self.bytes[topic] += len(sample.payload)

        return on_sample

    def report(self, seconds: float) -> dict:
        total = sum(self.bytes.values())
        return {
            "bytes_per_s": round(total / seconds),
            "mbit_per_s": round(total * 8 / seconds / 1e6, 3),
            "per_key_bytes_per_s": {k: round(v / seconds) for k, v in sorted(self.bytes.items())},
        }

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


def publish_for(outbox: Outbox, frames, seconds: float, hz: float, on_start=None) -> int:
    """Every sensor message of a frame each 1/hz s, for `seconds`; frames published."""
    start, sent = time.monotonic(), 0
    while time.monotonic() - start < seconds:
        stamp = time.monotonic_ns()
        for topic, body in frames[sent % len(frames)]:
            outbox.put(topic, body, stamp_ns=stamp, tick=-1)
        sent += 1
        delay = start + sent / hz - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    return sent


def bench_monitor(n: int = 300, robot: str = "carmi") -> dict:
    """n camera frames at 30 Hz (default 300: 10 s) counted after a 1 s warm-up."""
    topology = load_topology()
    frames = referee_like_frames(int(CAMERA_HZ), CAMERA_HZ)
    seconds = n / CAMERA_HZ
    (port,) = free_ports(1)
    robot_side = bus.open_session(listen=[f"tcp/127.0.0.1:{port}"], cfg=["connect/endpoints:[]"])
    remote = bus.open_session(connect=[f"tcp/127.0.0.1:{port}"], cfg=["listen/endpoints:[]"])
    names = (*SERVICE_ORDER, *ROBOT_EXTRAS)
    shells = [start_shell(robot_side, name, None, robot=robot, realtime=True) for name in names]
    outbox = Outbox(robot_side, robot, topology.services["referee"].outputs, topology, "referee")
    default = ByteCounter(remote, robot, monitor.watched_topics(raw=False))
    raw = ByteCounter(remote, robot, monitor.watched_topics(raw=True))
    fd, path = tempfile.mkstemp(suffix=".mcap")
    os.close(fd)
    try:
        with open(path, "wb") as stream:
            publish_for(outbox, frames, WARMUP_S, CAMERA_HZ)
            default.counting = raw.counting = True
            recorder = BusRecorder(remote, robot, stream, dict(topology.keys))
            started = time.monotonic()
            sent = publish_for(outbox, frames, seconds, CAMERA_HZ)
            time.sleep(0.2)  # the last frame's answers
            default.counting = raw.counting = False
            stats = recorder.close()
            elapsed = time.monotonic() - started
        size = os.path.getsize(path)
    finally:
        os.unlink(path)
        for thing in (default, raw, outbox, *shells):
            thing.close()
        remote.close()
        robot_side.close()
    preview = shells[len(SERVICE_ORDER)].logic.p
    default_report = default.report(elapsed)
    return {
        "camera_hz": CAMERA_HZ,
        "frames_published": sent,
        "published_hz": round(sent / elapsed, 2),
        "seconds": round(elapsed, 2),
        "preview": {k: preview[k] for k in ("rate_hz", "ir_quality", "depth_format")},
        "goal_mbit_per_s": GOAL_MBIT_S,
        "monitor_default": default_report,
        "monitor_raw": raw.report(elapsed),
        "meets_goal": default_report["mbit_per_s"] <= GOAL_MBIT_S,
        "record_default_keys": {
            "keys": len(topology.keys),
            "messages": sum(stats.written.values()),
            "payload_bytes_per_min": round(stats.bytes / elapsed * 60),
            "file_bytes_per_min": round(size / elapsed * 60),
            "file_mb_per_min": round(size / elapsed * 60 / 1e6, 1),
        },
    }
