"""The service runtime: the thin shell every service's pure logic runs in.

The shell subscribes to the service's inputs (from the topology), decodes and checks each
message (a bad one is dropped with one log line and counted per key), joins the inputs,
calls `Logic.step`, and publishes the outputs with a header. Two joins:

- lock-step: the logic runs when it holds every input stamped with the same tick; the
  outputs carry that tick and stamp, so a run is the same whatever the process layout;
- real time: the logic runs on each new message of the first input, with the newest of
  the others; an input older than the service's `stale_s` is handed over as None.

Messages are handled on zenoh-python's callback threads under one lock; resets (a
queryable waits for them) and the board's polls go through a queue to a worker thread.

In real time a service with `clock_hz` in the topology (the state machine) also steps on
its own clock when its first input went silent: stale inputs are handed over as None, so
the logic gives explicit stop commands instead of nothing. Lock-step never uses a clock.

A logic that raises keeps working: the step's changes are undone when the logic has
`snapshot()`/`restore()`, the exception is counted by type (`faults` in the status) and
logged the first time and then at most once per `FAULT_LOG_S` per type.

Each instance declares a liveliness token `carmi/<robot>/<service>/alive`, a queryable
`.../reset` (new trial: seed and overrides), and `.../status` (counters).
"""

import logging
import queue
import threading
import time
from collections import defaultdict

import msgpack
import zenoh

from services.common import codec
from services.common.bus import key
from services.common.heap import settle_heap
from services.common.topology import ServiceSpec, Topology, load_topology

log = logging.getLogger("carmi")
_STOP = object()
FAULT_LOG_S = 10.0  # s, after the first, one log line per exception type per this long
DROP_LOG_S = 10.0  # s, the same for dropped (malformed) messages per key and field


class Throttle:
    """Counts events per kind; says when one should be logged: the first, then at most
    once per `every_s` (with how many came since the last line)."""

    def __init__(self, every_s: float, clock=time.monotonic):
        self.every_s, self.clock = every_s, clock
        self.counts: dict[str, int] = defaultdict(int)
        self._logged: dict[str, tuple[float, int]] = {}

    def count(self, kind: str) -> int | None:
        """Count one; the number not yet logged when this one should be logged, else None."""
        self.counts[kind] += 1
        now, n = self.clock(), self.counts[kind]
        last = self._logged.get(kind)
        if last is not None and now - last[0] < self.every_s:
            return None
        self._logged[kind] = (now, n)
        return n - (last[1] if last else 0)


class Outbox:
    """The publishers of one sender: each message gets its header and the next sequence number."""

    def __init__(self, session, robot: str, topics, topology: Topology, sender: str):
        self.topology, self.sender, self.seq = topology, sender, 0
        self.publishers = {t: session.declare_publisher(key(robot, t)) for t in topics}
        # a put from a service's thread may race close(): once closed, a put is dropped
        # (zenoh raised "Undeclared publisher" at the teardown of a real-time run)
        self._lock = threading.Lock()
        self._closed = False

    def put(self, topic: str, body: dict, *, stamp_ns: int, tick: int) -> None:
        schema = self.topology.schema_of(topic)
        with self._lock:
            if self._closed:
                return
            payload = codec.encode(
                schema, body, stamp_ns=stamp_ns, tick=tick, seq=self.seq, sender=self.sender
            )
            self.seq += 1
            self.publishers[topic].put(payload)

    def matched(self) -> dict[str, bool]:
        """Which topics have a subscriber right now (none once closed)."""
        with self._lock:
            if self._closed:
                return dict.fromkeys(self.publishers, False)
            return {t: pub.matching_status.matching for t, pub in self.publishers.items()}

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            for pub in self.publishers.values():
                pub.undeclare()


class ServiceShell:
    """Runs one Logic on a Zenoh session until closed or `max_ticks` steps were made."""

    def __init__(
        self,
        session: zenoh.Session,
        name: str,
        logic,
        *,
        robot: str = "carmi",
        realtime: bool = False,
        max_ticks: int | None = None,
        topology: Topology | None = None,
        instance: str | None = None,
    ):
        self.topology = topology or load_topology()
        self.spec: ServiceSpec = self.topology.services[name]
        self.session, self.name, self.logic, self.robot = session, name, logic, robot
        self.realtime, self.max_ticks = realtime, max_ticks
        self.sender = instance or name
        self._drops = Throttle(DROP_LOG_S)
        self.dropped: dict[str, int] = defaultdict(int)  # key -> malformed messages dropped
        self.received: dict[str, int] = defaultdict(int)
        self._faults = Throttle(FAULT_LOG_S)
        self.faults = self._faults.counts  # exception type -> steps that raised
        self.steps = 0
        self.clock_steps = 0  # of them, steps on the service's own clock (real time)
        self._last_step = time.monotonic()
        self._anchor = (0.0, time.monotonic())  # (stamp s, arrival) of the newest input
        self.last_tick: dict[str, int] = {}  # output topic -> newest tick published
        self.join_window = 64  # ticks kept waiting for a late input
        self.done = threading.Event()
        self._closing = threading.Event()
        self._queue: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self._pending: dict[int, dict] = {}
        self._latest: dict[str, tuple[dict, float]] = {}
        self._outbox = Outbox(session, robot, self.spec.outputs, self.topology, self.sender)
        self._subscribers = [
            session.declare_subscriber(key(robot, t), self._receiver(t)) for t in self.spec.inputs
        ]
        self._queryables = [
            session.declare_queryable(key(robot, f"{name}/reset"), self._on_reset),
            session.declare_queryable(key(robot, f"{name}/status"), self._on_status),
        ]
        self._token = session.liveliness().declare_token(key(robot, f"{name}/alive"))
        self._worker = threading.Thread(target=self._work, name=f"carmi-{name}", daemon=True)
        self._worker.start()
        self._clock = None
        if realtime:
            settle_heap()  # the logic's tables built: no full collection mid-run
        if realtime and self.spec.clock_hz > 0:
            self._clock = threading.Thread(target=self._run_clock, name=f"carmi-{name}-clock")
            self._clock.daemon = True
            self._clock.start()

    # ------------------------------------------------------------ receiving

    def _receiver(self, topic: str):
        schema = self.topology.schema_of(topic)
        key_expr = key(self.robot, topic)

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                msg = codec.decode(sample.payload.to_bytes(), schema)
            except codec.MessageError as e:
                self.dropped[topic] += 1
                # a line for the first of each (key, field), then one per DROP_LOG_S: a flood
                # of bad messages must not become a flood of lines
                unlogged = self._drops.count(f"{key_expr} {e.field}")
                if unlogged is not None:
                    log.warning(
                        "%s: dropped %s: field %s: %s (%d such since the last line)",
                        *(self.name, key_expr, e.field, e.reason, unlogged),
                    )
                return
            self.received[topic] += 1
            # Handled on the thread zenoh-python delivered the sample on, not handed to the
            # worker: one thread wake-up less per message. Measured on the locker fed two
            # inputs at 500 Hz from another process: 0.63 -> 0.52 ms CPU per tick, hop
            # p50 0.98 -> 0.88 ms. The lock keeps one step at a time.
            with self._lock:
                self._handle(topic, msg, time.monotonic())

        return on_sample

    def _on_reset(self, query: zenoh.Query) -> None:
        request = msgpack.unpackb(query.payload.to_bytes()) if query.payload else {}
        finished = threading.Event()
        self._queue.put(("__reset__", request, finished))
        finished.wait(30.0)
        reply = {"ok": finished.is_set(), "service": self.name}
        query.reply(key(self.robot, f"{self.name}/reset"), msgpack.packb(reply))

    def _on_status(self, query: zenoh.Query) -> None:
        query.reply(key(self.robot, f"{self.name}/status"), msgpack.packb(self.status()))

    def status(self) -> dict:
        return {
            "service": self.name,
            "sender": self.sender,
            "steps": self.steps,
            "clock_steps": self.clock_steps,
            "received": dict(self.received),
            "dropped": dict(self.dropped),
            "faults": dict(self.faults),
            "logic": dict(getattr(self.logic, "counters", {})),
            "matched": self._outbox.matched(),
            "published": dict(self.last_tick),
        }

    # ------------------------------------------------------------ working

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            topic, msg, extra = item
            with self._lock:
                if topic == "__reset__":
                    self._reset(msg)
                    extra.set()
                else:
                    self._handle(topic, msg, extra)

    def _handle(self, topic: str, msg: dict, arrived: float) -> None:
        """One input message (the caller holds the lock)."""
        if self.realtime:
            self._take_newest(topic, msg, arrived)
        else:
            self._join_tick(topic, msg)
        if self.max_ticks is not None and self.steps >= self.max_ticks:
            self.done.set()

    def _reset(self, request: dict) -> None:
        self._pending.clear()
        self._latest.clear()
        overrides = (request.get("overrides") or {}).get(self.name)
        self.logic.reset(seed=int(request.get("seed", 0)), overrides=overrides)
        if self.realtime:
            settle_heap()

    def _join_tick(self, topic: str, msg: dict) -> None:
        tick = msg["header"]["tick"]
        inputs = self._pending.setdefault(tick, {})
        inputs[topic] = msg
        if len(inputs) < len(self.spec.inputs):
            return
        # Keys are delivered on separate threads, so ticks may complete out of order;
        # each completes once, and a tick far behind the newest can no longer complete.
        del self._pending[tick]
        for old in [k for k in self._pending if k < tick - self.join_window]:
            del self._pending[old]
        self._step(inputs, msg["header"]["stamp_ns"], tick)

    def _take_newest(self, topic: str, msg: dict, arrived: float) -> None:
        self._latest[topic] = (msg, arrived)
        self._anchor = (msg["header"]["stamp_ns"] / 1e9, arrived)
        if topic != self.spec.inputs[0]:
            return
        self._step(self._fresh_inputs(time.monotonic()), msg["header"]["stamp_ns"], -1)

    def _fresh_inputs(self, now: float) -> dict:
        inputs = {
            t: (m if now - at <= self.spec.stale_s else None) for t, (m, at) in self._latest.items()
        }
        for t in self.spec.inputs:
            inputs.setdefault(t, None)
        return inputs

    def _run_clock(self) -> None:
        """Real time: step when no step came for one clock period (the first input silent).

        The time handed to the logic runs on from the newest input's stamp, so the logic's
        own timers (e.g. its acceleration steps) see the time that really passed.
        """
        period = 1.0 / self.spec.clock_hz
        while not self._closing.wait(period / 4):
            with self._lock:
                now = time.monotonic()
                if now - self._last_step < period:
                    continue
                stamp_s, arrived = self._anchor
                self.clock_steps += 1
                try:
                    self._step(self._fresh_inputs(now), int((stamp_s + now - arrived) * 1e9), -1)
                except zenoh.ZError:  # the session was closed under a shell not yet closed
                    return

    def _step(self, inputs: dict, stamp_ns: int, tick: int) -> None:
        self._last_step = time.monotonic()
        saved = self.logic.snapshot() if hasattr(self.logic, "snapshot") else None
        try:
            outputs = self.logic.step(inputs, stamp_ns / 1e9)
        except Exception as e:
            if saved is not None:
                self.logic.restore(saved)  # no half-made step left behind
            self.fault(e, tick)
            return
        self.steps += 1
        for topic in self.spec.outputs:
            if topic in outputs:
                self.publish(topic, outputs[topic], stamp_ns=stamp_ns, tick=tick)

    def fault(self, error: Exception, tick: int) -> None:
        kind = type(error).__name__
        unlogged = self._faults.count(kind)
        if unlogged is not None:
            log.error(
                "%s: logic raised %s at tick %s (%d of this type since the last line)",
                *(self.name, kind, tick, unlogged),
                exc_info=error,
            )

    def publish(self, topic: str, body: dict, *, stamp_ns: int, tick: int) -> None:
        self._outbox.put(topic, body, stamp_ns=stamp_ns, tick=tick)
        self.last_tick[topic] = max(tick, self.last_tick.get(topic, tick))

    # ------------------------------------------------------------ closing

    def close(self) -> None:
        self._closing.set()  # stops the clock
        if self._clock is not None:
            self._clock.join(5.0)
        self._queue.put(_STOP)
        self._worker.join(5.0)
        for entity in (*self._subscribers, *self._queryables):
            entity.undeclare()
        # a sample delivered just before its subscriber went may still be publishing on
        # zenoh's thread: undeclaring a publisher under it raised "Already borrowed"
        with self._lock:
            self._outbox.close()
        self._token.undeclare()
