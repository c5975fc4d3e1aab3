"""Supervision of the service processes off systemd: what `Restart=on-failure` does on the robot.

A child that exits with a failure (a non-zero status, or killed by a signal) is started
again after a backoff: 0.1 s, doubling at each failure in a row up to 5 s, back to 0.1 s
once it has stayed up 30 s. A child that exits with status 0 stopped on purpose (its
`--max-ticks`, a SIGTERM it was sent) and is left down, as systemd leaves it. Every start,
exit and restart is one log line. `stop()` sends SIGTERM to each child by its pid, waits,
and kills what is still there: no child outlives the supervisor. Children are started with
`--parent-pid` by their callers, so they also stop if the supervisor itself is killed.
"""

from __future__ import annotations

import logging
import signal
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

log = logging.getLogger("carmi.supervise")
FIRST_BACKOFF_S = 0.1
MAX_BACKOFF_S = 5.0
STEADY_S = 30.0  # up this long: the next failure restarts after FIRST_BACKOFF_S again
POLL_S = 0.02


def next_backoff(previous_s: float | None, up_s: float) -> float:
    """The wait before restarting a child that failed after `up_s` seconds up."""
    if previous_s is None or up_s >= STEADY_S:
        return FIRST_BACKOFF_S
    return min(2.0 * previous_s, MAX_BACKOFF_S)


@dataclass
class Child:
    name: str
    argv: list[str]
    env: dict | None = None
    proc: subprocess.Popen | None = None
    started: float = 0.0
    backoff_s: float | None = None
    restart_at: float | None = None  # a restart is due then (None: running or left down)
    restarts: int = 0
    exits: list[tuple[float, int]] = field(default_factory=list)  # (monotonic, status)

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None and self.proc.poll() is None else None


class Supervisor:
    """Starts children and restarts the ones that fail, on a thread of its own."""

    def __init__(self, on_event: Callable[[str, str, dict], None] | None = None):
        self.children: dict[str, Child] = {}
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._on_event = on_event
        self._thread = threading.Thread(target=self._watch, name="carmi-supervisor", daemon=True)
        self._thread.start()

    def add(self, name: str, argv: list[str], env: dict | None = None) -> Child:
        child = Child(name, list(argv), env)
        with self._lock:
            self.children[name] = child
            self._start(child)
        return child

    def pid(self, name: str) -> int | None:
        with self._lock:
            return self.children[name].pid

    def restart_now(self, name: str) -> None:
        """Start a child that is down at once (a fault injector bringing it back)."""
        with self._lock:
            child = self.children[name]
            if child.pid is None:
                self._start(child)

    def _start(self, child: Child) -> None:
        child.proc = subprocess.Popen(child.argv, env=child.env)
        child.started, child.restart_at = time.monotonic(), None
        log.info("supervisor: %s started (pid %d)", child.name, child.proc.pid)
        self._event("start", child, {"pid": child.proc.pid})

    def _event(self, what: str, child: Child, extra: dict) -> None:
        if self._on_event is not None:
            self._on_event(what, child.name, extra)

    def _watch(self) -> None:
        while not self._stopping.wait(POLL_S):
            with self._lock:
                now = time.monotonic()
                for child in self.children.values():
                    self._check(child, now)

    def _check(self, child: Child, now: float) -> None:
        if child.restart_at is not None:
            if now >= child.restart_at:
                child.restarts += 1
                self._start(child)
            return
        if child.proc is None or child.proc.poll() is None:
            return
        status = child.proc.returncode
        child.exits.append((now, status))
        up_s = now - child.started
        if status == 0:
            log.info("supervisor: %s exited cleanly after %.1f s: left down", child.name, up_s)
            self._event("exit", child, {"status": status})
            child.proc = None
            return
        child.backoff_s = next_backoff(child.backoff_s, up_s)
        child.restart_at = now + child.backoff_s
        log.warning(
            "supervisor: %s failed (%s) after %.1f s up: restart in %.1f s",
            child.name,
            describe_status(status),
            up_s,
            child.backoff_s,
        )
        self._event("exit", child, {"status": status, "restart_in_s": child.backoff_s})

    def stop(self, timeout_s: float = 10.0) -> dict[str, int]:
        """SIGTERM every child (by pid), wait, SIGKILL the ones that hang; their statuses."""
        self._stopping.set()
        self._thread.join(5.0)
        with self._lock:
            running = [c for c in self.children.values() if c.proc is not None]
            for child in running:
                if child.proc.poll() is None:
                    child.proc.send_signal(signal.SIGCONT)  # a stopped child cannot take TERM
                    child.proc.send_signal(signal.SIGTERM)
            codes = {}
            deadline = time.monotonic() + timeout_s
            for child in running:
                try:
                    codes[child.name] = child.proc.wait(max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    log.warning("supervisor: %s did not stop: killed", child.name)
                    child.proc.kill()
                    codes[child.name] = child.proc.wait()
            return codes


def describe_status(status: int) -> str:
    if status < 0:
        try:
            return f"signal {signal.Signals(-status).name}"
        except ValueError:
            return f"signal {-status}"
    return f"status {status}"
