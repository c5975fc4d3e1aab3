"""The ultrasonic service's shell: on the bus alone, or fronting the sensor board.

Without a port it is the plain ServiceShell around the ultrasonic Logic (`ultrasonic/raw` +
`state/turntable` from the bus). With a port (`--port DEV`, or `port` in the [serial] table
of config.toml) it reads the board through SerialBridge: the same Logic runs on the board's
ranges and head angle, the board's HEAD and ODOM go out as `state/turntable` and
`state/odometry`, and `cmd/drive` / `cmd/turntable` go to the board. The keys are the
topology's `board_inputs` / `board_outputs` of the ultrasonic service.

Lock-step (the referee with a board in the loop): the referee steps the board's clock, then
publishes the tick marker (`board_inputs[0]`, stamped k); on it the shell reads what the
board said during that step and publishes its outputs stamped k. After it has written the
tick-k commands to the board it says so on `ultrasonic/board/sent` ({"tick": k}, MessagePack):
the referee steps the board again only then, so a run does not depend on thread timing.

Real time (the robot): the board is polled every `poll_s` and its frames go out as they come,
stamped with the wall clock; commands go to the board as they arrive. Never a stale range:
without fresh RANGES (board gone, reset, silent) no `ultrasonic/ranges` is published.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import select
import sys
import threading
import time
import tomllib
from pathlib import Path

import msgpack
import serial

from services.common import launch
from services.common.bus import key
from services.common.files import read_toml
from services.common.launch import params_file
from services.common.runtime import ServiceShell
from services.common.topology import Topology, load_topology
from services.ultrasonic.logic import Logic
from services.ultrasonic.serial_bridge import SerialBridge, open_pyserial

log = logging.getLogger("carmi.ultrasonic")
CONFIG = Path(__file__).with_name("config.toml")
SENT_TOPIC = "ultrasonic/board/sent"  # lock-step acknowledgement, outside the topology's keys


def serial_settings(args: argparse.Namespace | None = None, path: Path = CONFIG) -> dict:
    """The shipped [serial] table, then the --config file's, then --port / --baud."""
    settings = dict(tomllib.loads(path.read_text()).get("serial", {}))
    config = getattr(args, "config", None)
    if config:
        settings.update(read_toml(config).get("serial", {}))
    for name in ("port", "baud"):
        value = getattr(args, name, None) if args is not None else None
        if value:
            settings[name] = value
    return settings


def board_topology(topology: Topology, name: str = "ultrasonic") -> Topology:
    """The topology as the board-fronting service sees it: its board keys in and out."""
    spec = topology.services[name]
    if not spec.board_inputs:
        raise ValueError(f"topology: service {name} declares no board_inputs")
    board_spec = dataclasses.replace(spec, inputs=spec.board_inputs[:1], outputs=spec.board_outputs)
    return dataclasses.replace(topology, services={**topology.services, name: board_spec})


def drain(bridge: SerialBridge, wait_s: float = 0.0) -> list:
    """Every frame waiting on the line now (the first read may wait up to wait_s)."""
    out = bridge.poll(wait_s)
    while msgs := bridge.poll(0.0):
        out += msgs
    return out


def board_outputs(bridge: SerialBridge, logic: Logic, msgs: list, t: float) -> dict:
    """Bus bodies for one read of the board: the board's latest frames, the Logic on them.

    Head and odometry fall back on the last frame while the board is connected; ranges
    only when fresh (SerialBridge ages them), never stale ones.
    """
    fresh = bridge.bus_outputs(msgs)
    turntable = fresh.get("state/turntable") or bridge.turntable_body()
    odometry = fresh.get("state/odometry") or bridge.odometry_body()
    raw = bridge.ranges_body()
    out = logic.step({"ultrasonic/raw": raw, "state/turntable": turntable}, t)
    if turntable is not None:
        out["state/turntable"] = turntable
    if odometry is not None:
        out["state/odometry"] = odometry
    return out


class BoardShell(ServiceShell):
    """ServiceShell whose inputs are the board on a serial line (see the module doc)."""

    def __init__(
        self,
        session,
        bridge: SerialBridge,
        logic: Logic,
        *,
        poll_s: float = 0.02,
        topology: Topology | None = None,
        **kw,
    ):
        # Set before the base class starts the worker thread, which may use them at once.
        self.bridge, self.poll_s = bridge, poll_s
        self._sim_t = 0.0
        self._commands: dict[int, dict] = {}  # tick -> commands held until all are in
        self.sent_ticks = 0
        topology = board_topology(topology or load_topology())
        super().__init__(session, "ultrasonic", logic, topology=topology, **kw)
        self._board_inputs = topology.services["ultrasonic"].board_inputs
        self._subscribers += [
            session.declare_subscriber(key(self.robot, t), self._receiver(t))
            for t in self._board_inputs[1:]
        ]
        self._sent = session.declare_publisher(key(self.robot, SENT_TOPIC))
        self._stop_poll = threading.Event()
        self._poller = None
        if self.realtime:
            self._poller = threading.Thread(target=self._tick_poll, daemon=True)
            self._poller.start()

    def sim_clock(self) -> float:
        """The clock the bridge ages ranges by in lock-step: the last marker's stamp."""
        return self._sim_t

    # ---- lock-step
    def _join_tick(self, topic: str, msg: dict) -> None:
        if topic in self._board_inputs[1:]:
            self._command(topic, msg)
            return
        self._sim_t = msg["header"]["stamp_ns"] / 1e9
        super()._join_tick(topic, msg)

    def _step(self, inputs: dict, stamp_ns: int, tick: int) -> None:
        try:
            outputs = board_outputs(self.bridge, self.logic, drain(self.bridge), stamp_ns / 1e9)
        except Exception:
            log.exception("ultrasonic: board read failed at tick %s", tick)
            return
        self.steps += 1
        for topic in self.spec.outputs:
            if topic in outputs:
                self.publish(topic, outputs[topic], stamp_ns=stamp_ns, tick=tick)

    def _command(self, topic: str, msg: dict) -> None:
        """Real time: to the board at once. Lock-step: once every command of the tick is in,
        all of them in the topology's order (the order bytes reach the MCU shifts its timing)."""
        tick = msg["header"]["tick"]
        if tick < 0:
            self._send(topic, msg)
            return
        held = self._commands.setdefault(tick, {})
        held[topic] = msg
        if len(held) < len(self._board_inputs) - 1:
            return
        del self._commands[tick]
        for old in [k for k in self._commands if k < tick - self.join_window]:
            del self._commands[old]
        for name in self._board_inputs[1:]:
            self._send(name, held[name])
        self.sent_ticks += 1
        self._sent.put(msgpack.packb({"tick": tick}))

    def _send(self, topic: str, msg: dict) -> None:
        body = {k: v for k, v in msg.items() if k != "header"}
        if not self.bridge.handle_command(topic, body):
            log.warning("ultrasonic: %s not sent: board not connected", topic)

    def _reset(self, request: dict) -> None:
        super()._reset(request)
        drain(self.bridge)  # the last trial's frames
        self.bridge.odometry.pose = (0.0, 0.0, 0.0)  # the odometry frame is the start pose
        self.bridge.odometry.rebase()
        # The board restarts with each trial; so do our frame numbers, else the seq byte
        # (so the COBS length, so the MCU's timing) would differ from one trial to the next.
        self.bridge.restart_sequence()
        self._commands.clear()

    # ---- real time
    def _tick_poll(self) -> None:
        while not self._stop_poll.wait(self.poll_s):
            self._queue.put(("__board__", None, time.monotonic()))

    def _take_newest(self, topic: str, msg, arrived: float) -> None:
        if topic in self._board_inputs[1:]:
            self._command(topic, msg)
        elif topic == "__board__":
            self._publish_now()

    def _publish_now(self) -> None:
        msgs = drain(self.bridge)
        if not msgs:
            return
        stamp_ns = time.time_ns()
        outputs = board_outputs(self.bridge, self.logic, msgs, stamp_ns / 1e9)
        fresh = self.bridge.bus_outputs(msgs)
        self.steps += 1
        for topic in self.spec.outputs:
            # the perimeter only with new ranges; head and odometry with new frames
            new = "ultrasonic/raw" if topic == "ultrasonic/ranges" else topic
            if topic in outputs and new in fresh:
                self.publish(topic, outputs[topic], stamp_ns=stamp_ns, tick=-1)

    # ---- status, closing
    def status(self) -> dict:
        status = super().status()
        status["board"] = board_status(self.bridge, self.sent_ticks)
        return status

    def close(self) -> None:
        self._stop_poll.set()
        if self._poller is not None:
            self._poller.join(2.0)
        super().close()
        self._sent.undeclare()
        self.bridge.close()


def board_status(bridge: SerialBridge, sent_ticks: int = 0) -> dict:
    """The serial line's counters: frames dropped by reason (ours and the board's own)."""
    heartbeat = bridge.latest.get("HEARTBEAT")
    dropped = bridge.dropped
    return {
        "port": bridge.port,
        "connected": bridge.connected,
        "dropped": dropped,
        "dropped_total": sum(dropped.values()),
        "seq_gaps": bridge.seq_gaps,
        "resets": bridge.resets,
        "reconnects": bridge.reconnects,
        "faults_seen": bridge.faults_seen,
        "refused_commands": bridge.refused,
        "ranges_valid": bridge.ranges_valid,
        "sent_ticks": sent_ticks,
        "board_heartbeat": dict(heartbeat.fields) if heartbeat is not None else None,
    }


class TtyReadFirst:
    """A pyserial port whose `in_waiting` first reads the tty itself.

    A read of a tty that finds nothing waits for the bytes the kernel is still moving to it
    (a pty hands them over in a worker), which TIOCINQ, behind `in_waiting`, does not see.
    In lock-step that makes 'all the board said during the step' exact. Writes wait for
    room on the line themselves (see write).
    """

    write_wait_s = 5.0

    def __init__(self, ser):
        self.ser, self.buf = ser, bytearray()

    def _pull(self) -> None:
        while True:
            try:
                chunk = os.read(self.ser.fd, 4096)
            except BlockingIOError:
                return
            if not chunk:
                return
            self.buf += chunk

    @property
    def in_waiting(self) -> int:
        self._pull()
        return len(self.buf)

    def read(self, n: int = 1) -> bytes:
        if not self.buf:
            return self.ser.read(n)  # pyserial's own wait (its timeout)
        out = bytes(self.buf[:n])
        del self.buf[:n]
        return out

    @property
    def timeout(self):
        return self.ser.timeout

    @timeout.setter
    def timeout(self, value) -> None:
        self.ser.timeout = value

    def write(self, data: bytes) -> int:
        """All of data, waiting while the line is full (at most write_wait_s).

        Not pyserial's write: with a write timeout it raises once that much wall time has
        passed, even after a complete write, so a thread held off the CPU for a moment
        would lose the port (and a lock-step run its determinism)."""
        view = memoryview(data)
        while view:
            try:
                view = view[os.write(self.ser.fd, view) :]
            except BlockingIOError:
                if not select.select([], [self.ser.fd], [], self.write_wait_s)[1]:
                    raise serial.SerialTimeoutException("line full: nobody reads") from None
        return len(data)

    def close(self) -> None:
        self.ser.close()


def open_read_first(port: str, baud: int) -> TtyReadFirst:
    return TtyReadFirst(open_pyserial(port, baud))


def make_bridge(settings: dict, open_serial=None, clock=None) -> SerialBridge:
    kw = {"open_serial": open_serial or open_pyserial}
    if clock is not None:
        kw["clock"] = clock
    return SerialBridge(
        settings["port"],
        int(settings.get("baud", 115200)),
        track_m=float(settings.get("track_m", 0.30)),
        ticks_per_m=float(settings.get("ticks_per_m", 1000.0)),
        stale_s=float(settings.get("stale_s", 0.5)),
        max_speed_mps=float(settings.get("max_speed_mps", 0.5)),
        max_turn_radps=float(settings.get("max_turn_radps", 1.5)),
        **kw,
    )


def make_shell(
    session, args: argparse.Namespace | None = None, *, port=None, open_serial=None, **kw
):
    """The service's shell; with a port (argument, --port, or config) the board-fronting one."""
    settings = serial_settings(args)
    if port:
        settings["port"] = port
    params = params_file(getattr(args, "config", None), "ultrasonic")
    if not settings.get("port"):
        return ServiceShell(session, "ultrasonic", Logic(params), **kw)
    holder: list[BoardShell] = []
    realtime = kw.get("realtime", False)
    clock = None if realtime else (lambda: holder[0].sim_clock() if holder else 0.0)
    bridge = make_bridge(settings, open_serial or (None if realtime else open_read_first), clock)
    bridge.open()  # before the first board step, so nothing the board says is lost
    shell = BoardShell(session, bridge, Logic(params), **kw)
    holder.append(shell)
    return shell


def add_args(parser: argparse.ArgumentParser) -> None:
    """The board options (launch.service_parser adds them to this service's parser)."""
    parser.add_argument("--port", help="sensor board serial device (default: config [serial])")
    parser.add_argument("--baud", type=int, help="serial baud rate (default: config [serial])")


def main(argv: list[str] | None = None) -> int:
    """`python -m services.ultrasonic.service [--port DEV]`, the same as `python -m
    services.ultrasonic`: launch.service_main takes this module's options and shell."""
    return launch.service_main("ultrasonic", argv)


if __name__ == "__main__":
    sys.exit(main())
