"""`carmi record` and `carmi replay`: the Zenoh shells around services/ops/recording.py.

The recorder's subscribers only stamp each sample with its receive time and queue it; one
writer thread writes the file, so a slow disk never holds up Zenoh's threads. Stopping
(Ctrl-C, SIGTERM, --duration) writes what is queued, then MCAP's index and footer.

The replay publishes each message's payload unchanged. Free-running recordings go out on
their recorded timing, scaled by --rate. Lock-step recordings (every message carries a
tick) go out a tick at a time: tick k's messages, then a wait until the services answered
tick k (the keys recorded at tick k that are not replayed: what the services said then),
the way the referee's engine waits for its answers (services/common/lockstep.py).
"""

import logging
import queue
import threading
import time

from services.common import bus, codec
from services.common.lockstep import TickAnswers, reset_services
from services.common.topology import load_topology
from services.ops import recording

log = logging.getLogger("carmi.record")
_STOP = object()


class BusRecorder:
    """Records `topics` (topic -> schema) from a session into an MCAP stream until closed."""

    def __init__(self, session, robot: str, stream, topics: dict[str, str], **writer_options):
        self.robot = robot
        self.mcap = recording.McapRecorder(stream, topics, robot, **writer_options)
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._write, name="carmi-record", daemon=True)
        self._thread.start()
        self._subs = [
            session.declare_subscriber(bus.key(robot, t), self._receiver(t)) for t in topics
        ]

    def _receiver(self, topic: str):
        def on_sample(sample) -> None:
            self._queue.put((topic, sample.payload.to_bytes(), time.time_ns()))

        return on_sample

    def _write(self) -> None:
        while True:
            try:
                item = self._queue.get(timeout=self.mcap.flush_s / 4)
            except queue.Empty:
                self.mcap.tick()
                continue
            if item is _STOP:
                return
            topic, payload, log_time = item
            try:
                self.mcap.add(topic, payload, log_time)
            except codec.MessageError as e:
                self.mcap.stats.dropped[topic] = self.mcap.stats.dropped.get(topic, 0) + 1
                log.warning("record: dropped %s: field %s: %s", topic, e.field, e.reason)
            self.mcap.tick()

    @property
    def stats(self) -> recording.RecordStats:
        return self.mcap.stats

    def close(self) -> recording.RecordStats:
        """Stop listening, write everything received, finish the file."""
        for sub in self._subs:
            sub.undeclare()
        self._queue.put(_STOP)
        self._thread.join()
        self.mcap.finish()
        return self.mcap.stats


class ReplayError(RuntimeError):
    """A replay that could not go on (the services stopped answering)."""


class Replayer:
    """Publishes a recording's messages on a session (raw payloads, as recorded)."""

    def __init__(self, session, robot: str, source: recording.McapReplaySource, keys=None):
        self.session, self.robot, self.source = session, robot, source
        self.topology = load_topology()
        recorded = source.contents.topics
        self.keys = list(keys) if keys else default_replay_keys(recorded, self.topology)
        unknown = [k for k in self.keys if k not in recorded]
        if unknown:
            raise recording.RecordingError(source.path, f"no channel {unknown[0]!r} recorded")
        self.publishers = {t: session.declare_publisher(bus.key(robot, t)) for t in self.keys}
        self.published = 0

    def wait_matched(self, timeout_s: float = 2.0) -> bool:
        """Wait until every publisher has a subscriber (a put before a remote subscriber is
        known goes nowhere); False when some still has none after `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if all(p.matching_status.matching for p in self.publishers.values()):
                return True
            time.sleep(0.02)
        return False

    def run_timed(self, rate: float, stop) -> None:
        """Every message at its recorded time after the first, divided by `rate`."""
        start, first = time.monotonic(), None
        for msg in self.source.messages():
            if msg.topic not in self.publishers:
                continue
            first = msg.log_time if first is None else first
            delay = start + recording.due_at(msg.log_time, first, rate) - time.monotonic()
            if delay > 0 and stop.wait(delay):
                return
            if stop.is_set():
                return
            self.publishers[msg.topic].put(msg.payload)
            self.published += 1

    def run_lockstep(self, stop, timeout_s: float, wait_keys=None) -> int:
        """Tick by tick, each after the services answered the one before; ticks replayed."""
        publish = set(self.keys)
        if wait_keys:
            answer_keys = list(wait_keys)
        else:  # what the services answered then, or what the referee waits for
            recorded = set(self.source.contents.topics) - publish
            answer_keys = sorted(recorded) or list(self.topology.services["referee"].inputs)
        board = TickAnswers(
            self.session, self.robot, answer_keys, self.topology.schema_of, "replay"
        )
        ticks = 0
        try:
            for tick, messages in recording.group_ticks(self.source.messages()):
                if stop.is_set():
                    break
                out, wanted = recording.split_tick(messages, publish, tuple(answer_keys))
                if wait_keys:
                    wanted = answer_keys
                for msg in out:
                    self.publishers[msg.topic].put(msg.payload)
                    self.published += 1
                if out and board.wait(tick, timeout_s, wanted) is None:
                    late = ", ".join(board.missing(tick, wanted))
                    raise ReplayError(f"tick {tick}: no {late} within {timeout_s:g} s")
                board.forget_before(tick)
                ticks += 1
        finally:
            board.close()
        return ticks

    def close(self) -> None:
        for pub in self.publishers.values():
            pub.undeclare()


def default_replay_keys(recorded: dict[str, str], topology) -> list[str]:
    """The world's side of a recording: the keys the referee (the sensors) publishes, where
    any was recorded; else every recorded key."""
    sensors = [t for t in topology.services["referee"].outputs if t in recorded]
    return sensors or list(recorded)


def reset_for_replay(session, robot: str, seed: int, trial: int, keys, timeout: float) -> None:
    """Reset, as the referee does before a trial, every service that publishes `keys`."""
    topology = load_topology()
    # the referee and the cameras make sensor keys; an optional service (people) may not run
    sources = {"referee", *topology.sources()}
    optional = {n for n, spec in topology.services.items() if spec.only_with}
    wanted = {s for k in keys for s in topology.publishers_of(k) if s not in sources | optional}
    answered = reset_services(session, robot, seed, trial, {}, timeout)
    missing = sorted(wanted - answered)
    if missing:
        raise ReplayError(f"service {missing[0]} is not running (no reply to its reset)")
