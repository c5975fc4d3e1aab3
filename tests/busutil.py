"""Helpers for tests that need Zenoh: loopback-only sessions, waiting for messages."""

import queue
import threading
import time

import zenoh

from services.common import bus, codec
from services.common.launch import free_ports


def loopback_pair():
    """Two peer sessions linked on a fresh loopback port (no scouting)."""
    (port,) = free_ports(1)
    a = bus.open_session(listen=[f"tcp/127.0.0.1:{port}"], cfg=["connect/endpoints:[]"])
    b = bus.open_session(connect=[f"tcp/127.0.0.1:{port}"], cfg=["listen/endpoints:[]"])
    return a, b


class Collector:
    """Subscribes to a key and keeps decoded messages (or raw bytes with schema=None)."""

    def __init__(self, session: zenoh.Session, key_expr: str, schema: str | None = None):
        self.items: queue.Queue = queue.Queue()
        self.schema = schema
        self.sub = session.declare_subscriber(key_expr, self._on)

    def _on(self, sample):
        raw = sample.payload.to_bytes()
        self.items.put(codec.decode(raw, self.schema) if self.schema else raw)

    def get(self, timeout: float = 5.0):
        return self.items.get(timeout=timeout)

    def close(self):
        self.sub.undeclare()


def wait_until(predicate, timeout: float = 5.0, step: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return predicate()


def wait_subscribers(session, key_expr: str, timeout: float = 5.0) -> bool:
    """Wait until a publisher on key_expr sees a matching subscriber (routes are up)."""
    pub = session.declare_publisher(key_expr)
    ok = threading.Event()
    try:
        return wait_until(lambda: pub.matching_status.matching, timeout) or ok.is_set()
    finally:
        pub.undeclare()


def run_once(scenario, processes: bool = False):
    """One trial of the scenario, no alternate, on every service brought up for it (in this
    process or as processes): the referee's run and the services' exit codes."""
    from services.referee import runner
    from services.referee.engine import Engine
    from services.referee.local import services_up

    with services_up(processes) as (session, codes):
        engine = Engine(session)
        engine.wait_ready(scenario)
        run = runner.run_scenario(engine, scenario, runner.RunOptions(trials=1, alternate=False))
        engine.close()
    return run, codes
