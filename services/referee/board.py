"""The sensor board in the loop: the referee feeds an emulated board and the world obeys its pins.

`--board simavr` runs the Arduino sketch in simavr (firmware/harness/simavr_board.py),
`--board micropython` the MicroPython board under the real MicroPython interpreter (node,
firmware/harness/micropython_board.py). Either sits behind a pty of the referee's, so the
ultrasonic service (services/ultrasonic/service.py) opens it like the robot's
/dev/carmi-board, in this process or in its own; the referee moves the bytes around each
step (a read of a tty waits for what the kernel is still handing over: nothing is late).

Per tick k (BoardEngine, on top of Engine's lock-step):
1. wait until the ultrasonic service has written the tick k-1 commands to the board
   (`ultrasonic/board/sent`), so they enter the board at the start of this step;
2. the world's true ultrasonic ranges (the same noisy render as `--board sim`) and the
   encoder ticks the wheels turned during tick k-1 go to the board; the board's MCU clock
   runs one tick (lock-step);
3. the camera topics and the marker `ultrasonic/raw` go out stamped k; `state/turntable`
   and `state/odometry` now come from the board, through the ultrasonic service;
4. after the services' answers for k the world moves for one tick under the board's motor
   duty and servo angle at the end of step k: commands of tick k-1, so the board path has
   one tick more command latency than `--board sim`, as the hardware has.
Each trial starts on a reset board (simavr: a new harness, its clock at 0) with one boot
tick, so a trial is the same for a seed whatever ran before it.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import sys
import threading
import time
import tty
from pathlib import Path

import msgpack
import numpy as np

from services.common import bus
from services.referee import sensors
from services.referee.engine import SENSOR_TOPICS, Engine, TrialError
from services.referee.profile import load_profile
from services.referee.world import World
from services.ultrasonic.serial_bridge import body_speed
from services.ultrasonic.service import SENT_TOPIC, serial_settings

ROOT = Path(__file__).resolve().parents[2]
HARNESS_DIR = ROOT / "firmware" / "harness"
BOARDS = ("simavr", "micropython")
BOARD_TOPICS = tuple(t for t in SENSOR_TOPICS if t not in ("state/turntable", "state/odometry"))
MAX_WHEEL_MM_S = 1000.0  # duty 255 (the firmware's default max_wheel_mm_s)
SERVO_CENTRE_US, SERVO_DEG_PER_US = 1500.0, 0.170  # 1500 us +- 1000 us for +- 170 deg
FLUSH_US = 5_000  # a step long enough for the last commands to reach the old MCU


# ---------------------------------------------------------------- board arithmetic


def servo_angle(servo_us: float) -> float:
    """Head angle (rad, + left) of a servo pulse; no pulse yet (0) is the centre."""
    if servo_us <= 0:
        return 0.0
    return math.radians((servo_us - SERVO_CENTRE_US) * SERVO_DEG_PER_US)


def wheel_mm_s(duty: int, forward: int, max_mm_s: float = MAX_WHEEL_MM_S) -> float:
    """Wheel speed of a PWM duty (0..255) and direction pin (1 = forward)."""
    return duty / 255.0 * max_mm_s * (1.0 if forward else -1.0)


def pins_drive(pins: dict, track_m: float, max_mm_s: float = MAX_WHEEL_MM_S):
    """Body (v m/s, w rad/s) the motor pins drive."""
    left = wheel_mm_s(pins["left_duty"], pins["left_dir"], max_mm_s)
    right = wheel_mm_s(pins["right_duty"], pins["right_dir"], max_mm_s)
    return body_speed(left, right, track_m)


def wheel_travel_m(v: float, w: float, dt: float, track_m: float) -> tuple[float, float]:
    """Left and right wheel travel (m) over dt at body speed v, turn rate w."""
    half = w * track_m / 2.0
    return (v - half) * dt, (v + half) * dt


class EncoderFeed:
    """Wheel travel -> whole encoder ticks, the fractions carried (no drift over a run)."""

    def __init__(self, track_m: float, ticks_per_m: float):
        self.track_m, self.ticks_per_m = track_m, ticks_per_m
        self.carry = [0.0, 0.0]
        self.pending = [0, 0]

    def add(self, v: float, w: float, dt: float) -> None:
        for i, travel in enumerate(wheel_travel_m(v, w, dt, self.track_m)):
            exact = abs(travel) * self.ticks_per_m + self.carry[i]
            whole = int(exact)
            self.carry[i] = exact - whole
            self.pending[i] += whole

    def take(self) -> tuple[int, int]:
        """The ticks since the last take (pulses carry no sign: the board adds it)."""
        out = tuple(self.pending)
        self.pending = [0, 0]
        return out


# ---------------------------------------------------------------- the emulated boards


class PtyLine:
    """A raw pty: the ultrasonic service opens `port`; the referee pumps the other end."""

    def __init__(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # before anyone writes: no echo, no line editing
        os.set_blocking(self.master, False)
        self.port = os.ttyname(self.slave)
        self.lost = 0  # bytes the PC end had no room for

    def read(self) -> bytes:
        return read_all(self.master)

    def write(self, data: bytes) -> None:
        try:
            sent = os.write(self.master, data) if data else 0
        except BlockingIOError:
            sent = 0
        self.lost += len(data) - sent

    def close(self) -> None:
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


class PumpedBoard:
    """An in-memory MicroPython board behind a pty (bytes pumped around each step)."""

    def __init__(self, board):
        self.board, self.line = board, PtyLine()
        self.port = self.line.port

    def set_ranges(self, mm) -> None:
        self.board.set_ranges(mm)

    def pulse_encoders(self, left: int, right: int) -> None:
        self.board.pulse_encoders(left, right)

    def step(self, us: float) -> dict:
        self.board.serial.write(self.line.read())
        pins = self.board.step(us)
        self.line.write(self.board.serial.read(self.board.serial.in_waiting))
        return pins

    def reset(self) -> None:
        self.board.reset()

    def close(self) -> None:
        self.board.close()
        self.line.close()


def read_all(fd: int) -> bytes:
    """Everything waiting on a non-blocking tty fd. A read that finds nothing first waits
    for the bytes the kernel is still handing over (TIOCINQ does not see those)."""
    chunks = []
    while True:
        try:
            chunk = os.read(fd, 4096)
        except BlockingIOError:
            break
        if not chunk:
            break
        chunks.append(chunk)
    return b"".join(chunks)


class FreshSimavr:
    """The simavr harness behind the referee's own pty, a new harness at each reset.

    simavr's reset (X) keeps the harness's clock, whose 20 ms duty windows and pulse
    timing then fall differently against the MCU in each trial; a new process starts
    every trial at time 0 (3 ms here), so a trial does not depend on the ones before.
    """

    def __init__(self, start):
        self._start, self.line = start, PtyLine()
        self.port = self.line.port
        self._open()

    def _open(self) -> None:
        self.board = self._start()
        self.fd = os.open(self.board.pty, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd)

    def set_ranges(self, mm) -> None:
        self.board.set_ranges(mm)

    def pulse_encoders(self, left: int, right: int) -> None:
        self.board.pulse_encoders(left, right)

    def step(self, us: float) -> dict:
        os.write(self.fd, self.line.read())  # a few commands: the pty has room
        pins = self.board.step(us)
        self.line.write(read_all(self.fd))
        return pins

    def reset(self) -> None:
        self._close_board()
        self._open()

    def _close_board(self) -> None:
        with contextlib.suppress(OSError):
            os.close(self.fd)
        self.board.close()

    def close(self) -> None:
        self._close_board()
        self.line.close()


def _harness_modules():
    if str(HARNESS_DIR) not in sys.path:
        sys.path.insert(0, str(HARNESS_DIR))
    import micropython_board  # noqa: PLC0415 - firmware tooling, on its own path
    import simavr_board  # noqa: PLC0415

    return simavr_board, micropython_board


def board_missing(kind: str) -> str | None:
    """Why `kind` cannot run here (what to build or install), or None."""
    simavr_board, micropython_board = _harness_modules()
    if kind == "simavr":
        for path in (simavr_board.HARNESS, simavr_board.ELF):
            if not Path(path).exists():
                return f"{path} missing: make -f firmware/firmware.mk build harness"
        return None
    if kind == "micropython":
        if shutil.which("node") is None:
            return "node (Node.js >= 18) not found"
        modules = micropython_board.SERVER.parent / "node_modules"
        if not modules.exists():
            return f"{modules} missing: make -f firmware/firmware.mk mpy-test"
        return None
    return f"unknown board {kind!r} (one of {', '.join(BOARDS)})"


def open_board(kind: str):
    """A started emulated board with a `port` for SerialBridge (set_ranges, step, ...)."""
    why = board_missing(kind)
    if why:
        raise RuntimeError(f"board {kind}: {why}")
    simavr_board, micropython_board = _harness_modules()
    if kind == "simavr":
        return FreshSimavr(simavr_board.SimavrBoard)
    return PumpedBoard(micropython_board.NodeMicroPythonBoard())


# ---------------------------------------------------------------- the engine


class BoardEngine(Engine):
    """Engine whose world is driven through the board (see the module doc)."""

    def __init__(
        self,
        session,
        board,
        robot: str = "carmi",
        service_timeout_s: float = 10.0,
        bodies: str = "referee",
    ):
        super().__init__(session, robot, service_timeout_s, bodies=bodies)
        self.board = board
        serial = serial_settings()
        self.track_m = float(serial["track_m"])
        self.encoders = EncoderFeed(self.track_m, float(serial["ticks_per_m"]))
        self.pins: dict | None = None  # the board's pins at the end of its last step
        self._answered = -1  # newest tick whose commands the services sent
        self._sent = -1  # newest tick the ultrasonic service wrote to the board
        self._boot = True
        self._sent_cond = threading.Condition()
        self._sent_sub = session.declare_subscriber(bus.key(robot, SENT_TOPIC), self._on_sent)

    def _on_sent(self, sample) -> None:
        tick = msgpack.unpackb(sample.payload.to_bytes())["tick"]
        with self._sent_cond:
            self._sent = max(self._sent, tick)
            self._sent_cond.notify_all()

    def wait_sent(self, tick: int, timeout: float | None = None) -> bool:
        """True once the ultrasonic service said it wrote the commands of `tick`."""
        deadline = time.monotonic() + (timeout or self.timeout)
        with self._sent_cond:
            while self._sent < tick:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._sent_cond.wait(left)
        return True

    def wait_answers(self, tick: int, timeout: float | None = None) -> dict:
        answers = super().wait_answers(tick, timeout)
        self._answered = tick
        return answers

    def _step_board(self, us: float) -> dict:
        if self._answered > self._sent and not self.wait_sent(self._answered):
            raise TrialError(f"service ultrasonic did not send tick {self._answered} to the board")
        self.pins = self.board.step(us)
        return self.pins

    def reset_services(self, seed: int, trial: int, overrides: dict) -> None:
        """Reset the board too: last commands flushed into the old MCU, then a reset."""
        self._step_board(FLUSH_US)
        self.board.reset()
        self.encoders = EncoderFeed(self.encoders.track_m, self.encoders.ticks_per_m)
        self._boot = True
        super().reset_services(seed, trial, overrides)

    def sensor_stream(self, world, rng, bodies, stamp_ns: int):
        """Engine's stream in its order (same noise draws as --board sim), but the ranges feed
        the board, whose step comes before the marker; head and odometry come from the board."""
        for topic, body in super().sensor_stream(world, rng, bodies, stamp_ns):
            if topic == "ultrasonic/raw":
                body = dict(body, board_ms=self.step_tick(world, body["ranges_mm"]))
            if topic in BOARD_TOPICS:
                yield topic, body

    def step_tick(self, world, ranges_mm) -> int:
        """Feed the board this tick's ranges and last tick's wheel motion, run one tick of
        its clock (after a reset one more first); its clock in ms."""
        tick_us = world.profile["control"]["tick_s"] * 1e6
        self.board.set_ranges(ranges_mm)
        if self._boot:  # the board's first ranges come one ring cycle after its start
            self._step_board(tick_us)
            self._boot = False
        self.board.pulse_encoders(*self.encoders.take())
        return int(self._step_board(tick_us)["t_us"] // 1000)

    def publish_frames(self, frames: dict, tick: int, stamp_ns: int) -> None:
        for topic in BOARD_TOPICS:
            self._put(topic, frames[topic], tick, stamp_ns)

    def actuate(self, world, answers: dict | None, dt: float) -> None:
        """One tick under the board's pins (answers only tell which commands went out)."""
        v, w = pins_drive(self.pins, self.track_m)
        head_rate = math.radians(world.profile["head"]["max_rate_dps"])  # the servo is there
        world.step(v, w, servo_angle(self.pins["servo_us"]), head_rate, dt)
        self.encoders.add(world.v, world.w, dt)

    def drive_ticks(self, scenario, ticks: int, answer_timeout_s: float, seed: int = 0):
        """Run the world through the board for `ticks` ticks whatever the services answer
        (a missing answer is None: the board keeps its last commands, then its deadman
        stops it); yields (world, answers, pins) after each tick. For fault tests."""
        profile = load_profile(scenario.robot_profile)
        world, rng = World(scenario, profile, seed), np.random.default_rng(seed)
        tracker, dt = sensors.BodyTracker(profile), profile["control"]["tick_s"]
        self.reset_services(seed, 0, {})
        for _ in range(ticks):
            tick, self.tick = self.tick, self.tick + 1
            self._publish_sensors(world, rng, tracker.frame(world), tick, round(world.t * 1e9))
            try:
                answers = self.wait_answers(tick, answer_timeout_s)
            except TrialError:
                answers = None
            self.actuate(world, answers, dt)
            yield world, answers, self.pins

    def close(self) -> None:
        self._sent_sub.undeclare()
        super().close()
