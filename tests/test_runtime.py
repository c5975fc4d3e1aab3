"""The service shell: joins, drops and counts bad messages, reset, status, liveliness."""

import time

import msgpack
import pytest

from services.common import bus, codec
from services.common.runtime import ServiceShell, Throttle
from services.common.topology import parse_topology
from tests.busutil import Collector, loopback_pair, wait_subscribers, wait_until

TOPOLOGY = parse_topology(
    """
[keys]
"a/in" = "cmd.drive"
"b/in" = "state.turntable"
"x/out" = "cmd.turntable"
[service.adder]
inputs = ["a/in", "b/in"]
outputs = ["x/out"]
stale_s = 0.5
"""
)


class Adder:
    """Test logic: out.angle = a.v + b.angle; counts resets."""

    def __init__(self):
        self.resets = []

    def reset(self, seed=0, overrides=None):
        self.resets.append((seed, overrides))

    def step(self, inputs, t):
        a, b = inputs["a/in"], inputs["b/in"]
        if a is None or b is None:
            return {"x/out": {"angle": -1.0, "rate": t}}
        return {"x/out": {"angle": a["v"] + b["angle"], "rate": t}}


@pytest.fixture
def sessions():
    a, b = loopback_pair()
    yield a, b
    b.close()
    a.close()


def put(session, topic, schema, body, tick):
    session.put(
        bus.key("carmi", topic),
        codec.encode(
            schema,
            body,
            stamp_ns=max(tick, 0) * 100_000_000,
            tick=tick,
            seq=max(tick, 0),
            sender="test",
        ),
    )


def test_lockstep_join_waits_for_every_input_of_a_tick(sessions):
    svc_session, test_session = sessions
    logic = Adder()
    shell = ServiceShell(svc_session, "adder", logic, topology=TOPOLOGY)
    out = Collector(test_session, "carmi/carmi/x/out", "cmd.turntable")
    assert wait_subscribers(test_session, "carmi/carmi/a/in")
    assert wait_subscribers(test_session, "carmi/carmi/b/in")
    put(test_session, "a/in", "cmd.drive", {"v": 0.25, "w": 0.0}, tick=0)
    put(test_session, "a/in", "cmd.drive", {"v": 0.5, "w": 0.0}, tick=1)
    put(test_session, "b/in", "state.turntable", {"angle": 0.5, "rate": 0.0}, tick=1)
    put(test_session, "b/in", "state.turntable", {"angle": 0.25, "rate": 0.0}, tick=0)
    got = sorted((m["header"]["tick"], m["angle"], m["rate"]) for m in (out.get(), out.get()))
    assert got == [(0, 0.5, 0.0), (1, 1.0, 0.1)]
    shell.close()


def test_malformed_payload_is_dropped_counted_and_service_keeps_working(sessions, caplog):
    svc_session, test_session = sessions
    shell = ServiceShell(svc_session, "adder", Adder(), topology=TOPOLOGY)
    out = Collector(test_session, "carmi/carmi/x/out", "cmd.turntable")
    assert wait_subscribers(test_session, "carmi/carmi/a/in")
    assert wait_subscribers(test_session, "carmi/carmi/b/in")
    test_session.put("carmi/carmi/a/in", b"\xc1garbage")
    put(test_session, "a/in", "cmd.drive", {"v": "fast", "w": 0.0}, tick=0)
    put(test_session, "b/in", "cmd.drive", {"v": 0.5, "w": 0.0}, tick=0)  # wrong schema
    assert wait_until(lambda: sum(shell.dropped.values()) == 3)
    assert shell.dropped == {"a/in": 2, "b/in": 1}
    lines = [r.getMessage() for r in caplog.records if "dropped" in r.getMessage()]
    assert len(lines) == 3
    assert any("carmi/carmi/a/in" in line and "field v: expected number" in line for line in lines)
    put(test_session, "a/in", "cmd.drive", {"v": 0.5, "w": 0.0}, tick=2)
    put(test_session, "b/in", "state.turntable", {"angle": 1.0, "rate": 0.0}, tick=2)
    assert out.get()["angle"] == 1.5
    status = msgpack.unpackb(
        test_session.get("carmi/carmi/adder/status").recv().ok.payload.to_bytes()
    )
    assert status["dropped"] == {"a/in": 2, "b/in": 1} and status["steps"] == 1
    assert status["published"] == {"x/out": 2}  # what the referee asks when a tick is late
    shell.close()


def test_reset_query_reaches_logic_and_clears_pending(sessions):
    svc_session, test_session = sessions
    logic = Adder()
    shell = ServiceShell(svc_session, "adder", logic, topology=TOPOLOGY)
    assert wait_subscribers(test_session, "carmi/carmi/a/in")
    assert wait_subscribers(test_session, "carmi/carmi/b/in")
    put(test_session, "a/in", "cmd.drive", {"v": 0.5, "w": 0.0}, tick=5)
    assert wait_until(lambda: 5 in shell._pending)  # the put and the query travel apart
    request = {"seed": 12, "trial": 2, "overrides": {"adder": {"mode": "x"}}}
    reply = test_session.get("carmi/carmi/adder/reset", payload=msgpack.packb(request)).recv()
    assert msgpack.unpackb(reply.ok.payload.to_bytes())["ok"] is True
    assert logic.resets == [(12, {"mode": "x"})]
    assert shell._pending == {}
    shell.close()


def test_liveliness_token_is_declared(sessions):
    svc_session, test_session = sessions
    shell = ServiceShell(svc_session, "adder", Adder(), topology=TOPOLOGY)

    def alive():
        replies = test_session.liveliness().get("carmi/carmi/*/alive")
        return [str(r.ok.key_expr) for r in replies] == ["carmi/carmi/adder/alive"]

    assert wait_until(alive)
    shell.close()


def test_realtime_mode_hands_stale_inputs_as_none(sessions):
    svc_session, test_session = sessions
    shell = ServiceShell(svc_session, "adder", Adder(), topology=TOPOLOGY, realtime=True)
    out = Collector(test_session, "carmi/carmi/x/out", "cmd.turntable")
    assert wait_subscribers(test_session, "carmi/carmi/a/in")
    assert wait_subscribers(test_session, "carmi/carmi/b/in")
    put(test_session, "b/in", "state.turntable", {"angle": 0.5, "rate": 0.0}, tick=-1)
    assert wait_until(lambda: shell.received["b/in"] == 1)
    put(test_session, "a/in", "cmd.drive", {"v": 0.5, "w": 0.0}, tick=-1)
    assert out.get()["angle"] == 1.0
    time.sleep(0.6)  # older than stale_s = 0.5
    put(test_session, "a/in", "cmd.drive", {"v": 0.5, "w": 0.0}, tick=-1)
    assert out.get()["angle"] == -1.0
    shell.close()


class Fragile(Adder):
    """Adder with a running total that raises half way through a step when a.v < 0."""

    def __init__(self):
        super().__init__()
        self.total = 0.0

    def snapshot(self):
        return self.total

    def restore(self, saved):
        self.total = saved

    def step(self, inputs, t):
        self.total += inputs["a/in"]["v"]  # changed before it raises: must be undone
        if inputs["a/in"]["v"] < 0:
            raise ZeroDivisionError("hostile")
        return {"x/out": {"angle": self.total, "rate": 0.0}}


def test_a_logic_that_raised_is_counted_undone_and_keeps_working(sessions, caplog):
    svc_session, test_session = sessions
    shell = ServiceShell(svc_session, "adder", Fragile(), topology=TOPOLOGY)
    out = Collector(test_session, "carmi/carmi/x/out", "cmd.turntable")
    assert wait_subscribers(test_session, "carmi/carmi/b/in")
    for tick, v in enumerate([0.5, -0.5, -0.5, -0.5, 0.25]):
        put(test_session, "a/in", "cmd.drive", {"v": v, "w": 0.0}, tick=tick)
        put(test_session, "b/in", "state.turntable", {"angle": 0.0, "rate": 0.0}, tick=tick)
    # 0.5, then 0.5 + 0.25: nothing of the -0.5 steps is left
    assert [out.get()["angle"], out.get()["angle"]] == [0.5, 0.75]
    status = msgpack.unpackb(
        test_session.get("carmi/carmi/adder/status").recv().ok.payload.to_bytes()
    )
    assert status["faults"] == {"ZeroDivisionError": 3} and status["steps"] == 2
    lines = [r for r in caplog.records if "logic raised" in r.getMessage()]
    assert len(lines) == 1  # the first; the next two within FAULT_LOG_S are only counted
    shell.close()


def test_throttle_logs_the_first_then_once_per_period():
    now = [0.0]
    throttle = Throttle(10.0, clock=lambda: now[0])
    said = []
    for t in [0.0, 1.0, 2.0, 10.5, 11.0, 30.0]:
        now[0] = t
        said.append(throttle.count("x"))
    assert said == [1, None, None, 3, None, 2] and throttle.counts["x"] == 6


CLOCKED = parse_topology(
    """
[keys]
"a/in" = "cmd.drive"
"b/in" = "state.turntable"
"x/out" = "cmd.turntable"
[service.adder]
inputs = ["a/in", "b/in"]
outputs = ["x/out"]
stale_s = 0.3
clock_hz = 20.0
"""
)


def test_realtime_clock_steps_a_silent_service_with_stale_inputs_as_none(sessions):
    svc_session, test_session = sessions
    shell = ServiceShell(svc_session, "adder", Adder(), topology=CLOCKED, realtime=True)
    out = Collector(test_session, "carmi/carmi/x/out", "cmd.turntable")
    assert wait_subscribers(test_session, "carmi/carmi/a/in")
    put(test_session, "b/in", "state.turntable", {"angle": 0.5, "rate": 0.0}, tick=-1)
    put(test_session, "a/in", "cmd.drive", {"v": 0.5, "w": 0.0}, tick=-1)
    while (first := out.get())["angle"] == -1.0:
        pass  # the clock's steps before a/in came: nothing fresh yet
    assert first["angle"] == 1.0
    # a/in goes silent: the clock steps on; within stale_s the newest inputs, then None
    deadline = time.monotonic() + 0.3 + 0.2
    while (msg := out.get())["angle"] != -1.0:
        assert time.monotonic() < deadline
        assert msg["angle"] == 1.0 and msg["rate"] > first["rate"]  # time runs on
    assert shell.clock_steps >= 3
    shell.close()


def test_lockstep_never_steps_on_the_clock(sessions):
    svc_session, test_session = sessions
    shell = ServiceShell(svc_session, "adder", Adder(), topology=CLOCKED)
    time.sleep(0.3)
    assert shell.steps == 0 and shell.clock_steps == 0 and shell._clock is None
    shell.close()


def test_a_put_racing_the_outbox_close_is_dropped_not_raised(sessions):
    # a publisher thread's last put after close undeclared its publisher raised
    # zenoh.ZError "Undeclared publisher" at the teardown of a real-time run
    from services.common.runtime import Outbox

    a, b = sessions
    got = Collector(b, bus.key("carmi", "x/out"))
    out = Outbox(a, "carmi", ["x/out"], TOPOLOGY, "adder")
    assert wait_subscribers(a, bus.key("carmi", "x/out"))
    out.put("x/out", {"angle": 1.0, "rate": 0.0}, stamp_ns=0, tick=0)
    assert wait_until(lambda: got.items.qsize() == 1)
    out.close()
    out.put("x/out", {"angle": 2.0, "rate": 0.0}, stamp_ns=0, tick=1)  # no raise
    out.close()  # twice: nothing left to undeclare
    time.sleep(0.2)
    assert got.items.qsize() == 1 and out.seq == 1
    got.close()
