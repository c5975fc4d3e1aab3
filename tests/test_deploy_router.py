"""The deploy router config, run as `python -m services.deploy.router`, enforces its ACL."""

import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import pytest
import zenoh

from services.common.bus import build_config
from services.deploy.zconfig import credentials, listen_endpoints

REPO = Path(__file__).resolve().parents[1]
ROUTER_CONFIG = REPO / "deploy" / "zenoh" / "router.json5"
SERVICES_PW = "svc-test-pw"
MONITOR_PW = "mon-test-pw"
SETTLE_S = 0.5  # declarations crossing the router
DRIVE = "carmi/carmi/cmd/drive"


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_for_line(proc: subprocess.Popen, timeout_s: float) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    if not ready:
        raise TimeoutError("router did not report ready")
    return proc.stdout.readline()


def start_router(config: Path, endpoint: str, dictionary: Path, extra=()) -> subprocess.Popen:
    dict_cfg = f'transport/auth/usrpwd/dictionary_file:"{dictionary}"'
    argv = [sys.executable, "-m", "services.deploy.router", "--config", str(config)]
    argv += ["--listen", endpoint, "--cfg", dict_cfg, *extra]
    proc = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, text=True)
    line = wait_for_line(proc, 20)
    assert "listening on " + endpoint in line, line
    return proc


def stop(proc: subprocess.Popen, signum=signal.SIGINT) -> int:
    proc.send_signal(signum)
    try:
        return proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()


def write_dictionary(tmp_path: Path) -> Path:
    path = tmp_path / "credentials.txt"
    path.write_text(f"services:{SERVICES_PW}\nmonitor:{MONITOR_PW}\n")
    return path


@pytest.fixture(scope="module")
def router(tmp_path_factory):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_router(ROUTER_CONFIG, endpoint, write_dictionary(tmp_path_factory.mktemp("r")))
    yield endpoint
    assert stop(proc) == 0


def client(endpoint: str, user: str, password: str) -> zenoh.Session:
    cfg = (*credentials(user, password), "connect/timeout_ms:1000")
    return zenoh.open(build_config(mode="client", connect=[endpoint], cfg=cfg))


def deliveries(endpoint, publisher, subscriber, key, payload=b"x") -> list[tuple[str, bytes]]:
    """Subscribe as one user, put as another, return what the subscriber got."""
    got = []
    with client(endpoint, *subscriber) as sub_session, client(endpoint, *publisher) as pub:
        sub_session.declare_subscriber(
            key, lambda s: got.append((str(s.key_expr), bytes(s.payload.to_bytes())))
        )
        time.sleep(SETTLE_S)
        pub.put(key, payload)
        time.sleep(SETTLE_S)
    return got


SERVICES = ("services", SERVICES_PW)
MONITOR = ("monitor", MONITOR_PW)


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
    "user, password", [("monitor", "wrong"), ("intruder", MONITOR_PW), ("services", "")]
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
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    argv = [sys.executable, "-m", "services.deploy.router", "--config", str(ROUTER_CONFIG)]
    argv += ["--listen", endpoint]
    argv += ["--cfg", f'transport/auth/usrpwd/dictionary_file:"{write_dictionary(tmp_path)}"']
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


def test_a_thread_can_run_the_router_in_process(tmp_path):
    from services.deploy import router as router_module

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = [f'transport/auth/usrpwd/dictionary_file:"{write_dictionary(tmp_path)}"']
    config = router_module.build_config(str(ROUTER_CONFIG), [endpoint], cfg)
    assert config.get_json("mode") == '"router"'
    assert config.get_json("scouting/multicast/enabled") == "false"
    stop_event = threading.Event()
    thread = threading.Thread(
        target=router_module.serve, args=(config, stop_event, router_module.sdnotify.Watchdog({}))
    )
    thread.start()
    try:
        time.sleep(SETTLE_S)
        assert deliveries(endpoint, SERVICES, MONITOR, "carmi/carmi/airmt/marker") != []
    finally:
        stop_event.set()
        thread.join(10)
    assert not thread.is_alive()
