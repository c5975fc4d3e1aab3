"""The deploy router config, run as `python -m services.ops.router`, enforces its ACL."""

import signal
import socket
import subprocess
import sys
import threading
import time

import msgpack
import pytest
import zenoh

from services.common import sdnotify
from services.common.bus import build_config
from services.ops import router as router_module
from services.ops.acl_probe import (
    MONITOR,
    REPO,
    ROUTER_CONFIG,
    SERVICES,
    client,
    free_port,
    router_argv,
    start_router,
    stop,
    write_dictionary,
)
from services.ops.zconfig import credentials as credentials_for
from services.ops.zconfig import listen_endpoints

SETTLE_S = 0.5  # declarations crossing the router
MATCH_S = 5.0  # the most to wait for a subscriber to be seen by the publisher
ARRIVE_S = 2.0  # the most to wait for a put to arrive (a refused one never does)
DRIVE = "carmi/carmi/cmd/drive"


@pytest.fixture(scope="module")
def router(tmp_path_factory):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_router(ROUTER_CONFIG, endpoint, write_dictionary(tmp_path_factory.mktemp("r")))
    yield endpoint
    assert stop(proc) == 0


def deliveries(endpoint, publisher, subscriber, key, payload=b"x", cfg=()) -> list:
    """Subscribe as one user, put as another: the (key, payload) pairs that arrived."""
    got = []

    def keep(sample):
        got.append((str(sample.key_expr), bytes(sample.payload.to_bytes())))

    with (
        client(endpoint, *subscriber, cfg=cfg) as sub,
        client(endpoint, *publisher, cfg=cfg) as pub,
    ):
        sub.declare_subscriber(key, keep)
        publisher = pub.declare_publisher(key)
        # on a loaded machine declarations cross the router late: wait for them, bounded
        until(lambda: publisher.matching_status.matching, MATCH_S)
        time.sleep(SETTLE_S)
        publisher.put(payload)
        until(lambda: got, ARRIVE_S)
        publisher.undeclare()
    return got


def until(condition, limit_s: float) -> None:
    deadline = time.monotonic() + limit_s
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.02)


def test_listen_endpoints_of_a_file_and_of_the_default():
    assert listen_endpoints(build_config(ROUTER_CONFIG)) == ["tcp/127.0.0.1:7447"]
    assert listen_endpoints(zenoh.Config(), "router") == ["tcp/[::]:7447"]


def test_services_command_reaches_services(router):
    # The positive control for the next test: the same put, by the services, arrives.
    assert deliveries(router, SERVICES, SERVICES, DRIVE) == [(DRIVE, b"x")]


def test_monitor_put_on_cmd_never_reaches_a_subscriber(router):
    assert deliveries(router, MONITOR, SERVICES, DRIVE) == []
    assert deliveries(router, MONITOR, MONITOR, "carmi/carmi/kinect/depth") == []


def test_services_traffic_flows_to_a_monitor(router):
    body = msgpack.packb({"v": 0.25, "w": -0.5})
    key = "carmi/carmi/statemachine/state"
    assert deliveries(router, SERVICES, MONITOR, key, body) == [(key, body)]


def test_monitor_sees_nothing_outside_carmi(router):
    assert deliveries(router, SERVICES, MONITOR, "other/robot/x") == []


@pytest.mark.parametrize(
    "user, password", [("monitor", "wrong"), ("intruder", MONITOR[1]), ("services", "")]
)
def test_wrong_credentials_are_refused(router, user, password):
    with pytest.raises(zenoh.ZError):
        client(router, user, password).close()


def test_router_exits_zero_on_sigterm(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_router(ROUTER_CONFIG, endpoint, write_dictionary(tmp_path))
    assert stop(proc, signal.SIGTERM) == 0


def test_router_tells_systemd_it_is_ready(tmp_path):
    notify = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(notify))
    sock.settimeout(10)
    argv = router_argv(ROUTER_CONFIG, f"tcp/127.0.0.1:{free_port()}", write_dictionary(tmp_path))
    env = {"NOTIFY_SOCKET": str(notify), "WATCHDOG_USEC": "400000", "PATH": "/usr/bin:/bin"}
    proc = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.DEVNULL, env=env)
    try:
        states = [sock.recv(64) for _ in range(3)]
    finally:
        code = stop(proc)
        sock.close()
    # READY first, then watchdog pings every 0.2 s (half of WATCHDOG_USEC).
    assert states == [b"READY=1", b"WATCHDOG=1", b"WATCHDOG=1"]
    assert code == 0


def test_the_router_runs_in_a_thread_too(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = [f'transport/auth/usrpwd/dictionary_file:"{write_dictionary(tmp_path)}"']
    config = router_module.build_config(str(ROUTER_CONFIG), [endpoint], cfg)
    assert config.get_json("mode") == '"router"'
    assert config.get_json("scouting/multicast/enabled") == "false"
    stop_event = threading.Event()
    thread = threading.Thread(
        target=router_module.serve, args=(config, stop_event, sdnotify.Watchdog({}))
    )
    thread.start()
    try:
        time.sleep(SETTLE_S)
        key = "carmi/carmi/airmt/marker"
        assert deliveries(endpoint, SERVICES, MONITOR, key) == [(key, b"x")]
    finally:
        stop_event.set()
        thread.join(10)
    assert not thread.is_alive()


def test_module_runs_as_a_script():
    done = subprocess.run(
        [sys.executable, "-m", "services.ops.router", "--help"], cwd=REPO, capture_output=True
    )
    assert done.returncode == 0 and b"--config" in done.stdout


def test_clients_carry_on_after_the_router_restarts(tmp_path):
    # systemd restarts a failed router; the services' sessions must not need a restart too.
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    dictionary = write_dictionary(tmp_path)
    proc = start_router(ROUTER_CONFIG, endpoint, dictionary)
    got = []
    with client(endpoint, *MONITOR) as watcher, client(endpoint, *SERVICES) as services:
        watcher.declare_subscriber("carmi/**", lambda s: got.append(s.payload.to_bytes()))
        assert stop(proc) == 0
        proc = start_router(ROUTER_CONFIG, endpoint, dictionary)
        deadline = time.monotonic() + 15
        while not got and time.monotonic() < deadline:
            services.put("carmi/carmi/cmd/drive", b"again")
            time.sleep(0.25)
    assert stop(proc) == 0
    assert got and got[0] == b"again"


@pytest.mark.parametrize(
    "name", ["router.json5", "router-tls.json5", "zenoh.json5", "monitor.json5"]
)
def test_every_deploy_config_parses_with_zenohs_strict_schema(name):
    # zenoh's config crate (shared by zenoh-python and zenohd) refuses unknown keys and values
    conf = zenoh.Config.from_file(str(REPO / "deploy" / "zenoh" / name))
    assert conf.get_json("scouting/multicast/enabled") == "false"
    assert conf.get_json("scouting/gossip/enabled") == "false"


def test_the_strict_schema_does_refuse_a_wrong_key(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text('{ mode: "router", acess_control: { enabled: true } }')
    with pytest.raises(zenoh.ZError):
        zenoh.Config.from_file(str(bad))


def test_why_the_services_are_clients_of_the_router(router):
    # With gossip off a router does not broker between two peers (it would for clients):
    # deploy/zenoh/zenoh.json5 makes the robot's services clients for this reason.
    def hears(mode: str) -> list:
        got = []
        cfg = (*credentials_for(*SERVICES), "connect/timeout_ms:1000")
        confs = [build_config(mode=mode, connect=[router], cfg=cfg) for _ in range(2)]
        with zenoh.open(confs[0]) as sub, zenoh.open(confs[1]) as pub:
            sub.declare_subscriber(DRIVE, lambda s: got.append(s.payload.to_bytes()))
            time.sleep(SETTLE_S)
            pub.put(DRIVE, b"x")
            time.sleep(SETTLE_S)
        return got

    assert hears("client") == [b"x"]
    assert hears("peer") == []
