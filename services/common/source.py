"""The shell of a device source (a camera): no inputs, a reader thread, the common Outbox.

A source service (`source = true` in the topology) has nothing to join: a thread reads the
device (`source.read()` blocks until the next frame, or paces a file), hands each frame to
the service's pure Logic, and publishes the Logic's outputs stamped with the wall clock
(tick -1: sources are free-running; in lock-step the referee publishes these keys instead).

Like ServiceShell it declares `carmi/<robot>/<service>/alive`, `.../status` (counters and
the source's own) and `.../reset`. Its `done` is set when the source ends (a file played
to its end, or the device failed); `exit_code` then says which (0 ended, 1 failed), so
systemd restarts a failed camera and not a finished file.

A source that cannot be opened (no device, no SDK) raises SourceUnavailable with one line
naming what is missing; `source_main` logs that line and exits 2.
"""

from __future__ import annotations

import logging
import threading
import time

import msgpack
import zenoh

from services.common import bus, launch
from services.common.bus import key
from services.common.runtime import Outbox
from services.common.sched import apply_sched
from services.common.topology import Topology, load_topology

log = logging.getLogger("carmi")
EXIT_UNAVAILABLE = 2


class SourceUnavailable(RuntimeError):
    """The device or the SDK a source needs is not there (the message says what to do)."""


class SourceShell:
    """Runs `logic.step({"frame": frame}, t)` on each frame `source.read()` gives."""

    def __init__(
        self,
        session: zenoh.Session,
        name: str,
        logic,
        source,
        *,
        robot: str = "carmi",
        realtime: bool = True,
        max_ticks: int | None = None,
        topology: Topology | None = None,
        instance: str | None = None,
    ):
        self.topology = topology or load_topology()
        self.spec = self.topology.services[name]
        self.session, self.name, self.logic, self.source = session, name, logic, source
        self.robot, self.max_ticks, self.sender = robot, max_ticks, instance or name
        self.steps, self.frames, self.empty_reads, self.exit_code = 0, 0, 0, 0
        self.last_stamp_ns: dict[str, int] = {}
        self.done = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._outbox = Outbox(session, robot, self.spec.outputs, self.topology, self.sender)
        self._queryables = [
            session.declare_queryable(key(robot, f"{name}/reset"), self._on_reset),
            session.declare_queryable(key(robot, f"{name}/status"), self._on_status),
        ]
        self._token = session.liveliness().declare_token(key(robot, f"{name}/alive"))
        self._reader = threading.Thread(target=self._read_loop, name=f"carmi-{name}", daemon=True)
        self._reader.start()

    def _read_loop(self) -> None:
        try:
            while not self._stop.is_set():
                frame = self.source.read()
                if frame is None:
                    if self.source.finished:
                        log.info("%s: %s ended", self.name, self.source.describe())
                        break
                    self.empty_reads += 1
                    continue
                self.frames += 1
                self._publish(frame)
                if self.max_ticks is not None and self.steps >= self.max_ticks:
                    break
        except Exception as e:  # the device went away mid-run: let the supervisor restart us
            log.error("%s: %s failed: %s", self.name, self.source.describe(), e)
            self.exit_code = 1
        self.done.set()

    def _publish(self, frame) -> None:
        stamp_ns = time.time_ns()
        with self._lock:
            try:
                outputs = self.logic.step({"frame": frame}, stamp_ns / 1e9)
            except Exception:
                log.exception("%s: logic failed on frame %d", self.name, self.frames)
                return
            self.steps += 1
            for topic in self.spec.outputs:
                if topic in outputs:
                    self._outbox.put(topic, outputs[topic], stamp_ns=stamp_ns, tick=-1)
                    self.last_stamp_ns[topic] = stamp_ns

    def _on_reset(self, query: zenoh.Query) -> None:
        request = msgpack.unpackb(query.payload.to_bytes()) if query.payload else {}
        with self._lock:
            overrides = (request.get("overrides") or {}).get(self.name)
            self.logic.reset(seed=int(request.get("seed", 0)), overrides=overrides)
        reply = {"ok": True, "service": self.name}
        query.reply(key(self.robot, f"{self.name}/reset"), msgpack.packb(reply))

    def _on_status(self, query: zenoh.Query) -> None:
        query.reply(key(self.robot, f"{self.name}/status"), msgpack.packb(self.status()))

    def status(self) -> dict:
        return {
            "service": self.name,
            "sender": self.sender,
            "steps": self.steps,
            "frames": self.frames,
            "empty_reads": self.empty_reads,
            "matched": self._outbox.matched(),
            "published_stamp_ns": dict(self.last_stamp_ns),
            "source": self.source.status(),
        }

    def close(self) -> None:
        self._stop.set()
        self._reader.join(5.0)
        for q in self._queryables:
            q.undeclare()
        with self._lock:
            self._outbox.close()
        self._token.undeclare()
        self.source.close()


def source_main(name: str, argv: list[str] | None = None) -> int:
    """Entry point of a source process: like launch.service_main, but exit 2 when the device
    or SDK is missing and 1 when it failed while running (systemd restarts it)."""
    args = launch.service_parser(name).parse_args(argv)
    launch.configure_logging(args.log_level)
    stop = launch.install_stop_handlers()
    if args.sched is not None:
        apply_sched(args.sched)
    with bus.open_session(bus.config_from_args(args)) as session:
        try:
            shell = launch.start_shell(
                session, name, args, robot=args.robot, max_ticks=args.max_ticks
            )
        except SourceUnavailable as e:
            log.error("%s: %s", name, e)
            return EXIT_UNAVAILABLE
        log.info("%s: up, reading %s", name, shell.source.describe())
        launch.notify("READY=1")
        while not stop.is_set() and not shell.done.is_set():
            stop.wait(0.5)
            launch.notify("WATCHDOG=1")
            if launch.orphaned(args.parent_pid):
                log.warning("%s: launcher %d is gone: stopping", name, args.parent_pid)
                break
        launch.notify("STOPPING=1")
        shell.close()
    log.info("%s: stopped", name)
    return shell.exit_code
