"""sd_notify: datagrams on a real AF_UNIX socket, the watchdog interval by hand."""

import socket

import pytest

from services.common import sdnotify


@pytest.fixture
def notify_socket(tmp_path):
    path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(2.0)
    yield sock, {"NOTIFY_SOCKET": str(path)}
    sock.close()


def test_ready_watchdog_stopping_reach_the_socket(notify_socket):
    sock, env = notify_socket
    assert sdnotify.ready(env)
    assert sdnotify.watchdog_ping(env)
    assert sdnotify.stopping(env)
    assert [sock.recv(64) for _ in range(3)] == [b"READY=1", b"WATCHDOG=1", b"STOPPING=1"]


def test_abstract_socket_address():
    assert sdnotify.socket_address("@carmi/notify") == b"\0carmi/notify"
    assert sdnotify.socket_address("/run/systemd/notify") == "/run/systemd/notify"
    assert sdnotify.socket_address("") is None
    assert sdnotify.socket_address("vsock:2:1") is None


def test_abstract_socket_roundtrip():
    name = "carmi-test-notify-abstract"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(b"\0" + name.encode())
    sock.settimeout(2.0)
    try:
        assert sdnotify.ready({"NOTIFY_SOCKET": "@" + name})
        assert sock.recv(64) == b"READY=1"
    finally:
        sock.close()


def test_without_systemd_nothing_is_sent():
    assert sdnotify.ready({}) is False
    assert sdnotify.Watchdog(env={}).maybe_ping() is False


def test_watchdog_interval_is_half_the_period():
    # WatchdogSec=5 -> WATCHDOG_USEC=5000000 -> ping every 2.5 s
    assert sdnotify.watchdog_interval_s({"WATCHDOG_USEC": "5000000"}, pid=1) == 2.5
    assert sdnotify.watchdog_interval_s({"WATCHDOG_USEC": "5000000", "WATCHDOG_PID": "7"}, 7) == 2.5


def test_watchdog_for_another_process_is_ignored():
    assert (
        sdnotify.watchdog_interval_s({"WATCHDOG_USEC": "5000000", "WATCHDOG_PID": "7"}, 8) is None
    )
    assert sdnotify.watchdog_interval_s({"WATCHDOG_USEC": "0"}, 1) is None
    assert sdnotify.watchdog_interval_s({}, 1) is None


def test_watchdog_pings_once_per_interval(notify_socket):
    sock, env = notify_socket
    now = [100.0]
    dog = sdnotify.Watchdog(env={**env, "WATCHDOG_USEC": "2000000"}, pid=1, clock=lambda: now[0])
    assert dog.interval_s == 1.0
    sent = []
    for t in (100.0, 100.5, 100.99, 101.0, 101.2, 102.0):
        now[0] = t
        sent.append(dog.maybe_ping())
    assert sent == [True, False, False, True, False, True]
    assert [sock.recv(64) for _ in range(3)] == [b"WATCHDOG=1"] * 3
