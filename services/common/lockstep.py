"""Waiting for a lock-step tick's answers: the referee's engine and `carmi replay` share it.

Each answer topic's samples are decoded against their schema (a bad one is dropped with one
log line) and filed under the tick their header carries. `wait` returns a tick's answers
once every topic asked for has one, or None when the time is up (the caller says who is
late: the referee asks the services' status, the replay names the keys).
"""

import logging
import threading
import time

import msgpack

from services.common import codec
from services.common.bus import key

log = logging.getLogger("carmi")


class TickAnswers:
    """Answers by tick and topic, as they arrive on the subscribers it declares."""

    def __init__(self, session, robot: str, topics, schema_of, who: str):
        self.topics = tuple(topics)
        self.who = who  # who drops a bad message, for the log line
        self.answers: dict[int, dict] = {}
        self.arrivals: dict[int, dict[str, int]] = {}  # tick -> topic -> perf_counter_ns
        self.seen: dict[str, int] = {}  # topic -> newest tick
        self.dropped = 0
        self._cond = threading.Condition()
        self._subs = [
            session.declare_subscriber(key(robot, t), self._receiver(t, schema_of(t)))
            for t in self.topics
        ]

    def _receiver(self, topic: str, schema: str):
        def on_sample(sample):
            try:
                msg = codec.decode(sample.payload.to_bytes(), schema)
            except codec.MessageError as e:
                self.dropped += 1
                log.warning("%s: dropped %s: field %s: %s", self.who, topic, e.field, e.reason)
                return
            self.file(topic, msg)

        return on_sample

    def file(self, topic: str, msg: dict) -> None:
        arrived_ns = time.perf_counter_ns()
        tick = msg["header"]["tick"]
        with self._cond:
            self.answers.setdefault(tick, {})[topic] = msg
            self.arrivals.setdefault(tick, {})[topic] = arrived_ns
            self.seen[topic] = max(self.seen.get(topic, -1), tick)
            self._cond.notify_all()

    def wait(self, tick: int, timeout: float, topics=None) -> dict | None:
        """Tick's answers (topic -> message) once all of `topics` (default: every answer
        topic) came, removed from the board; None after `timeout` seconds."""
        wanted = set(self.topics if topics is None else topics)
        deadline = time.monotonic() + timeout
        with self._cond:
            while not wanted <= self.answers.get(tick, {}).keys():
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            self.arrivals.pop(tick - 1, None)  # kept one tick for the pipeline benchmark
            return self.answers.pop(tick)

    def missing(self, tick: int, topics=None) -> list[str]:
        """The topics (of `topics`, default all) that have no answer for `tick` yet."""
        with self._cond:
            have = self.answers.get(tick, {})
            return [t for t in (self.topics if topics is None else topics) if t not in have]

    def forget_before(self, tick: int) -> None:
        """Drop answers older than `tick` (a replay loop that never asked for them)."""
        with self._cond:
            for old in [k for k in self.answers if k < tick]:
                del self.answers[old]
            for old in [k for k in self.arrivals if k < tick - 1]:
                del self.arrivals[old]

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self._subs = []


def reset_request(seed: int, trial: int, overrides: dict | None = None) -> bytes:
    """The payload of a `<service>/reset` query: a new trial with this seed."""
    return msgpack.packb({"seed": seed, "trial": trial, "overrides": overrides or {}})


def reset_services(session, robot: str, seed: int, trial: int, overrides, timeout: float) -> set:
    """Ask every service to start a new trial; the names of those that said ok."""
    replies = session.get(
        key(robot, "*/reset"), payload=reset_request(seed, trial, overrides), timeout=timeout
    )
    answered = set()
    for reply in replies:
        if reply.ok is not None and msgpack.unpackb(reply.ok.payload.to_bytes()).get("ok"):
            answered.add(str(reply.ok.key_expr).split("/")[-2])
    return answered
