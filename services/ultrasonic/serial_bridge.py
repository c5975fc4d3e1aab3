"""PC side of the sensor board's serial line: frames in, commands out, bus bodies made.

No Zenoh here: the ultrasonic service's shell calls `poll` and publishes what the
`*_body` methods return (`ultrasonic/raw`, `state/turntable`, `state/odometry`), and
turns `cmd/drive` / `cmd/turntable` into `send_drive` / `send_turntable`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable

import serial

from services.ultrasonic import protocol as p

LOG = logging.getLogger("carmi.ultrasonic.serial")
I16 = (-32768, 32767)


def clip_i16(x: float) -> int:
    return int(max(I16[0], min(I16[1], round(x))))


def wheel_speeds_mm_s(v: float, w: float, track_m: float) -> tuple[int, int]:
    """Differential drive: body v (m/s), w (rad/s, + = left) -> left, right wheel mm/s."""
    half = w * track_m / 2.0
    return clip_i16((v - half) * 1000.0), clip_i16((v + half) * 1000.0)


def body_speed(left_mm_s: float, right_mm_s: float, track_m: float) -> tuple[float, float]:
    """Inverse of wheel_speeds_mm_s: wheel mm/s -> (v m/s, w rad/s)."""
    left, right = left_mm_s / 1000.0, right_mm_s / 1000.0
    return (left + right) / 2.0, (right - left) / track_m


def rad_to_cdeg(angle_rad: float) -> int:
    return clip_i16(math.degrees(angle_rad) * 100.0)


def cdeg_to_rad(cdeg: float) -> float:
    return math.radians(cdeg / 100.0)


def integrate_pose(
    pose: tuple[float, float, float], d_left_m: float, d_right_m: float, track_m: float
) -> tuple[float, float, float]:
    """Dead reckoning of one step as an arc of constant curvature (exact for such a step):
    the chord 2 (d / d_yaw) sin(d_yaw / 2) is taken at the mid-step heading."""
    x, y, yaw = pose
    d = (d_left_m + d_right_m) / 2.0
    d_yaw = (d_right_m - d_left_m) / track_m
    if abs(d_yaw) > 1e-9:
        d = 2.0 * (d / d_yaw) * math.sin(d_yaw / 2.0)
    mid = yaw + d_yaw / 2.0
    yaw = math.atan2(math.sin(yaw + d_yaw), math.cos(yaw + d_yaw))
    return x + d * math.cos(mid), y + d * math.sin(mid), yaw


def ranges_body(msg: p.Message) -> dict:
    """RANGES -> `ultrasonic/raw` body."""
    return {"ranges_mm": list(msg.fields["ranges_mm"]), "board_ms": msg.fields["board_ms"]}


def turntable_body(msg: p.Message) -> dict:
    """HEAD -> `state/turntable` body (measured angle and current rate, SI)."""
    return {
        "angle": cdeg_to_rad(msg.fields["angle_cdeg"]),
        "rate": cdeg_to_rad(msg.fields["rate_cdeg_s"]),
    }


class Odometry:
    """Integrates ODOM frames into the `state/odometry` body (odom frame starts at 0)."""

    def __init__(self, track_m: float, ticks_per_m: float):
        self.track_m = track_m
        self.ticks_per_m = ticks_per_m
        self.pose = (0.0, 0.0, 0.0)
        self._ticks: tuple[int, int] | None = None

    def rebase(self) -> None:
        """The board restarted (its tick counters are 0 again): keep the pose, new base."""
        self._ticks = None

    def update(self, msg: p.Message) -> dict:
        f = msg.fields
        ticks = (f["left_ticks"], f["right_ticks"])
        if self._ticks is not None:
            dl = (ticks[0] - self._ticks[0]) / self.ticks_per_m
            dr = (ticks[1] - self._ticks[1]) / self.ticks_per_m
            self.pose = integrate_pose(self.pose, dl, dr, self.track_m)
        self._ticks = ticks
        v, w = body_speed(f["left_mm_s"], f["right_mm_s"], self.track_m)
        x, y, yaw = self.pose
        return {"x": x, "y": y, "yaw": yaw, "v": v, "w": w}


def open_pyserial(port: str, baud: int):
    return serial.Serial(port, baud, timeout=0, write_timeout=0.2)


class SerialBridge:
    """The board on a serial port: decode, count drops, reconnect, detect resets.

    open_serial(port, baud) -> a pyserial-like object (read, write, in_waiting, timeout,
    close); tests pass a wrapper. Ranges are invalid (ranges_body() is None) from a
    disconnect or a board reset until the next RANGES frame, and when older than stale_s
    by `clock` (time.monotonic by default; in lock-step pass the sim clock). Blocking in
    poll and reconnect pacing always use wall time.
    """

    def __init__(
        self,
        port: str,
        baud: int = 115200,
        *,
        track_m: float = 0.30,
        ticks_per_m: float = 1000.0,
        stale_s: float = 0.5,
        reconnect_s: float = 0.5,
        max_speed_mps: float = 0.5,
        max_turn_radps: float = 1.5,
        open_serial: Callable = open_pyserial,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.port, self.baud = port, baud
        self.max_speed_mps, self.max_turn_radps = max_speed_mps, max_turn_radps
        self.refused = 0  # commands with a non-finite number: a STOP (drive) or a hold (head)
        self.track_m, self.stale_s, self.reconnect_s = track_m, stale_s, reconnect_s
        self._open_serial, self._clock = open_serial, clock
        self.decoder = p.Decoder("board_to_pc")
        self.odometry = Odometry(track_m, ticks_per_m)
        self.latest: dict[str, p.Message] = {}
        self.hello: dict | None = None
        self.resets = 0
        self.reconnects = 0
        self.seq_gaps = 0
        self.faults_seen = 0
        self._ser = None
        self._next_try = 0.0
        self._rx_seq: int | None = None
        self._tx_seq = 0
        self._ranges_at: float | None = None
        self._odom_body: dict | None = None

    # ---- connection ----
    @property
    def connected(self) -> bool:
        return self._ser is not None

    @property
    def dropped(self) -> dict[str, int]:
        return dict(self.decoder.dropped)

    def open(self) -> bool:
        """Open the port now (poll and send also open it lazily); True if open."""
        self._next_try = 0.0
        return self._connect()

    def _connect(self) -> bool:
        if self._ser is not None:
            return True
        now = time.monotonic()
        if now < self._next_try:
            return False
        self._next_try = now + self.reconnect_s
        try:
            self._ser = self._open_serial(self.port, self.baud)
        except (serial.SerialException, OSError) as err:
            LOG.debug("cannot open %s: %s", self.port, err)
            return False
        LOG.info("serial %s open at %d baud", self.port, self.baud)
        self.decoder.reset()
        return True

    def _lost(self, err: Exception) -> None:
        LOG.warning(
            "serial %s lost (%s): ranges invalid until the board speaks again", self.port, err
        )
        self.close()
        self.reconnects += 1

    def close(self) -> None:
        if self._ser is not None:
            try:
                self._ser.close()
            except (serial.SerialException, OSError):
                pass
        self._ser = None
        self._ranges_at = None
        self._rx_seq = None

    # ---- receiving ----
    def _read_some(self, wait_s: float) -> bytes:
        ser = self._ser
        n = ser.in_waiting
        if n:
            return ser.read(n)
        if wait_s <= 0:
            return b""
        ser.timeout = wait_s
        data = ser.read(1)
        ser.timeout = 0
        return data

    def poll(self, timeout: float = 0.0) -> list[p.Message]:
        """Messages received within `timeout` s (returns early once some arrived)."""
        deadline = time.monotonic() + timeout  # wall time: how long this call may block
        out: list[p.Message] = []
        while True:
            left = deadline - time.monotonic()
            if not self._connect():
                if left > 0:
                    time.sleep(min(left, self.reconnect_s))
                    continue
                return out
            try:
                data = self._read_some(0.0 if out else min(max(left, 0.0), 0.05))
            except (serial.SerialException, OSError) as err:
                self._lost(err)
                continue
            for msg in self.decoder.feed(data):
                self._take(msg)
                out.append(msg)
            if (out and not data) or (time.monotonic() >= deadline and not data):
                return out

    def _take(self, msg: p.Message) -> None:
        if msg.name == "HELLO":
            self._on_hello(msg)
        elif self._rx_seq is not None:
            self.seq_gaps += p.seq_gap(self._rx_seq, msg.seq)
        self._rx_seq = msg.seq
        self.latest[msg.name] = msg
        if msg.name == "RANGES":
            self._ranges_at = self._clock()
        elif msg.name == "ODOM":
            self._odom_body = self.odometry.update(msg)
        elif msg.name == "FAULT":
            self.faults_seen += 1
            LOG.warning(
                "board fault raised=%#x active=%#x", msg.fields["raised"], msg.fields["active"]
            )

    def _on_hello(self, msg: p.Message) -> None:
        if self.hello is not None:
            self.resets += 1
            LOG.warning(
                "board reset (HELLO again, reset_cause=%#x): ranges invalid until the next RANGES",
                msg.fields["reset_cause"],
            )
        else:
            LOG.info("board hello %s", msg.fields)
        self.hello = dict(msg.fields)
        self._ranges_at = None
        self.latest.pop("RANGES", None)
        self.latest.pop("HEAD", None)  # the head restarts at 0 with the board
        self.odometry.rebase()

    # ---- bus bodies ----
    @property
    def ranges_valid(self) -> bool:
        return self._ranges_at is not None and self._clock() - self._ranges_at <= self.stale_s

    def ranges_body(self) -> dict | None:
        """`ultrasonic/raw` body, or None when no fresh ranges (never stale ones)."""
        return ranges_body(self.latest["RANGES"]) if self.ranges_valid else None

    def turntable_body(self) -> dict | None:
        msg = self.latest.get("HEAD")
        return turntable_body(msg) if msg is not None and self.connected else None

    def odometry_body(self) -> dict | None:
        return self._odom_body if self.connected else None

    def bus_outputs(self, msgs: list[p.Message]) -> dict[str, dict]:
        """What to publish for the messages one poll returned: topic -> body."""
        out: dict[str, dict] = {}
        for msg in msgs:
            if msg.name == "RANGES" and self.ranges_valid:
                out["ultrasonic/raw"] = ranges_body(msg)
            elif msg.name == "HEAD":
                out["state/turntable"] = turntable_body(msg)
            elif msg.name == "ODOM" and self._odom_body is not None:
                out["state/odometry"] = dict(self._odom_body)
        return out

    def handle_command(self, topic: str, body: dict) -> bool:
        """`cmd/drive` {v, w} or `cmd/turntable` {angle, rate} to the board."""
        if topic == "cmd/drive":
            return self.send_drive(body["v"], body["w"])
        if topic == "cmd/turntable":
            return self.send_turntable(body["angle"], body["rate"])
        raise KeyError(f"not a board command: {topic}")

    # ---- commands ----
    def restart_sequence(self) -> None:
        """Number the next command frame 0 again (a new trial against a reset board)."""
        self._tx_seq = 0

    def _send(self, name: str, values: dict | None = None) -> bool:
        if not self._connect():
            return False
        frame = p.encode_frame(name, self._tx_seq, values)
        self._tx_seq = (self._tx_seq + 1) & 0xFF
        try:
            self._ser.write(frame)
        except (serial.SerialException, OSError) as err:
            self._lost(err)
            return False
        return True

    def send_wheels(self, left_mm_s: int, right_mm_s: int) -> bool:
        return self._send(
            "DRIVE", {"left_mm_s": clip_i16(left_mm_s), "right_mm_s": clip_i16(right_mm_s)}
        )

    def send_drive(self, v: float, w: float) -> bool:
        """`cmd/drive` body (v m/s, w rad/s); repeat it faster than the board's deadman.

        Within max_speed_mps / max_turn_radps; a non-finite v or w is refused: STOP.
        """
        if not (math.isfinite(v) and math.isfinite(w)):
            self._refuse("cmd/drive", v=v, w=w)
            return self.send_stop()
        v = min(max(v, -self.max_speed_mps), self.max_speed_mps)
        w = min(max(w, -self.max_turn_radps), self.max_turn_radps)
        return self.send_wheels(*wheel_speeds_mm_s(v, w, self.track_m))

    def send_turntable(self, angle_rad: float, rate_rad_s: float) -> bool:
        """A non-finite angle or rate is refused: the head holds (rate 0)."""
        if not (math.isfinite(angle_rad) and math.isfinite(rate_rad_s)):
            self._refuse("cmd/turntable", angle=angle_rad, rate=rate_rad_s)
            return self._send("TURNTABLE", {"target_cdeg": 0, "rate_cdeg_s": 0})
        rate = max(0, min(65535, round(math.degrees(abs(rate_rad_s)) * 100.0)))
        return self._send("TURNTABLE", {"target_cdeg": rad_to_cdeg(angle_rad), "rate_cdeg_s": rate})

    def _refuse(self, topic: str, **values: float) -> None:
        self.refused += 1
        if self.refused == 1 or self.refused % 100 == 0:
            LOG.warning("refused %s %s: not finite (%d refused)", topic, values, self.refused)

    def send_config(self, **fields: int) -> bool:
        """CONFIG; fields left out are sent as 0 (= keep the board's value)."""
        names = p.MESSAGES["CONFIG"].names
        unknown = set(fields) - set(names)
        if unknown:
            raise ValueError(f"unknown CONFIG fields {sorted(unknown)}")
        return self._send("CONFIG", {n: int(fields.get(n, 0)) for n in names})

    def send_stop(self) -> bool:
        return self._send("STOP")
