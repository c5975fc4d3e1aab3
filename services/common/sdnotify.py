"""sd_notify(3) over NOTIFY_SOCKET with the standard library only.

systemd starts a Type=notify unit and waits for READY=1; with WatchdogSec it kills the
unit unless WATCHDOG=1 comes at least every WATCHDOG_USEC microseconds. Outside systemd
(no NOTIFY_SOCKET) every call is a no-op that returns False, so services need no switch.
"""

import os
import socket
import time


def socket_address(value: str | None) -> str | bytes | None:
    """The AF_UNIX address in NOTIFY_SOCKET: a path, or '@name' for the abstract namespace."""
    if not value:
        return None
    if value.startswith("@"):
        return b"\0" + value[1:].encode()
    if value.startswith("/"):
        return value
    return None  # vsock and other forms are not for a robot's services


def notify(state: str, env: dict | None = None) -> bool:
    """Send one state string (e.g. 'READY=1'); True if a socket took it."""
    env = os.environ if env is None else env
    address = socket_address(env.get("NOTIFY_SOCKET"))
    if address is None:
        return False
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
        sock.connect(address)
        sock.sendall(state.encode())
    return True


def ready(env: dict | None = None) -> bool:
    return notify("READY=1", env)


def stopping(env: dict | None = None) -> bool:
    return notify("STOPPING=1", env)


def watchdog_ping(env: dict | None = None) -> bool:
    return notify("WATCHDOG=1", env)


def watchdog_interval_s(env: dict, pid: int) -> float | None:
    """How often to ping: half the watchdog period, as sd_watchdog_enabled(3) advises.

    None when no watchdog is asked for, or when WATCHDOG_PID names another process.
    """
    usec = env.get("WATCHDOG_USEC")
    if not usec:
        return None
    owner = env.get("WATCHDOG_PID")
    if owner and int(owner) != pid:
        return None
    period_us = int(usec)
    if period_us <= 0:
        return None
    return period_us / 2e6


class Watchdog:
    """Pings the systemd watchdog at most once per interval; call `maybe_ping` from a loop."""

    def __init__(self, env: dict | None = None, pid: int | None = None, clock=time.monotonic):
        self.env = dict(os.environ if env is None else env)
        self.interval_s = watchdog_interval_s(self.env, os.getpid() if pid is None else pid)
        self.clock = clock
        self.last = None

    @property
    def enabled(self) -> bool:
        return self.interval_s is not None

    def due(self) -> bool:
        if not self.enabled:
            return False
        return self.last is None or self.clock() - self.last >= self.interval_s

    def maybe_ping(self) -> bool:
        """Ping if due; True if a ping was sent."""
        if not self.due():
            return False
        self.last = self.clock()
        return watchdog_ping(self.env)
