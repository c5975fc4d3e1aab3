"""A real service process in the robot's shape: a client of the router, logged in as `services`.

The kinect service is started as systemd would start it (free-running, its session from a
config in /etc/carmi's form), and the ACL is checked against what the runtime really
declares: liveliness tokens, reset and status queryables, subscribers and publishers.
"""

import subprocess
import sys
import time

import msgpack
import numpy as np
import pytest

from services.common import bus, codec
from services.ops.acl_probe import (
    MONITOR,
    REPO,
    ROUTER_CONFIG,
    SERVICES,
    client,
    free_port,
    start_router,
    stop,
    write_dictionary,
)

ZENOH_JSON5 = REPO / "deploy" / "zenoh" / "zenoh.json5"


def wait_alive(session, name: str, timeout_s: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        replies = session.liveliness().get(bus.key("carmi", f"{name}/alive"), timeout=1.0)
        if any(r.ok for r in replies):
            return True
        time.sleep(0.1)
    return False


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    """The router and the kinect service, connected as on the robot."""
    tmp = tmp_path_factory.mktemp("robot")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start_router(ROUTER_CONFIG, endpoint, write_dictionary(tmp))
    # deploy/zenoh/zenoh.json5 with the test password in place of install.sh's
    session_config = tmp / "zenoh.json5"
    session_config.write_text(ZENOH_JSON5.read_text().replace("CHANGE-ME", SERVICES[1]))
    argv = [sys.executable, "-m", "services.kinect", "--zenoh-config", str(session_config)]
    argv += ["--connect", endpoint, "--robot", "carmi", "--realtime", "--log-level", "WARNING"]
    service = subprocess.Popen(argv, cwd=REPO)
    try:
        with client(endpoint, *SERVICES) as probe:
            assert wait_alive(probe, "kinect"), "kinect did not come up through the router"
        yield endpoint
    finally:
        assert stop(service, timeout_s=15) == 0
        assert stop(router) == 0


def depth_frame(mm: int, tick: int = -1) -> bytes:
    image = np.full((424, 512), mm, dtype=np.uint16)
    return codec.encode(
        "kinect.depth", {"image": image}, stamp_ns=0, tick=tick, seq=0, sender="test"
    )


def test_services_reset_and_status_queries_are_answered(robot):
    with client(robot, *SERVICES) as session:
        request = msgpack.packb({"seed": 1, "trial": 0, "overrides": {}})
        reset = [r.ok for r in session.get(bus.key("carmi", "kinect/reset"), payload=request)]
        status = [r.ok for r in session.get(bus.key("carmi", "kinect/status"))]
    assert msgpack.unpackb(reset[0].payload.to_bytes()) == {"ok": True, "service": "kinect"}
    assert msgpack.unpackb(status[0].payload.to_bytes())["service"] == "kinect"


def test_a_monitor_cannot_reset_a_service(robot):
    with client(robot, *MONITOR) as session:
        replies = list(session.get(bus.key("carmi", "kinect/reset"), timeout=1.0))
    assert [r for r in replies if r.ok] == []


def test_depth_in_depth_array_out_to_a_monitor(robot):
    got = []
    with client(robot, *MONITOR) as watcher, client(robot, *SERVICES) as camera:
        key = bus.key("carmi", "kinect/depth_array")
        watcher.declare_subscriber(key, lambda s: got.append(codec.decode(s.payload.to_bytes())))
        time.sleep(0.5)
        deadline = time.monotonic() + 10
        while not got and time.monotonic() < deadline:
            camera.put(bus.key("carmi", "kinect/depth"), depth_frame(2000))
            time.sleep(0.2)
    assert got, "no depth array reached the monitor"
    # eq 13: a wall at 2000 mm everywhere -> 2.0 m in each cell;
    # eq 14: D' = -d_min^2 / 2.0^2 = -0.25 / 4 = -0.0625
    assert np.allclose(got[0]["means_m"], 2.0)
    assert np.allclose(got[0]["repulsion"], -0.0625)
