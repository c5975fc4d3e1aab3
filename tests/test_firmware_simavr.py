"""The Arduino firmware under simavr (lock-step harness), spoken to by SerialBridge on a pty."""

import math
import random
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from services.ultrasonic import protocol as p
from services.ultrasonic.serial_bridge import SerialBridge, open_pyserial

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "firmware" / "harness"))
from simavr_board import SimavrBoard  # noqa: E402

MM_PER_US = 0.343 / 2  # echo: there and back at 343 m/s
TOL_MM = 2  # micros() ticks 4 us = 0.7 mm, plus one tick of latency each edge
DISTANCES = [1000, 0, 250, 3999, 500, 1500, 3000, 100]


def _missing_tool() -> str | None:
    for tool in ("avr-gcc", "make", "gcc", "pkg-config"):
        if shutil.which(tool) is None:
            return tool
    if not Path("/usr/share/arduino/Arduino.mk").exists():
        return "arduino-mk"
    if subprocess.run(["pkg-config", "--exists", "simavr"]).returncode != 0:
        return "libsimavr-dev"
    return None


pytestmark = pytest.mark.skipif(
    _missing_tool() is not None, reason=f"{_missing_tool()} not installed (firmware/apt.txt)"
)


@pytest.fixture(scope="module")
def built():
    mk = ["make", "-s", "-f", str(ROOT / "firmware/firmware.mk"), "build", "harness"]
    r = subprocess.run(mk, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.fixture
def board(built):
    b = SimavrBoard()
    yield b
    b.close()


@pytest.fixture
def bridge(board):
    br = SerialBridge(board.pty)
    assert br.open()  # before the MCU runs: pyserial flushes input on open
    yield br
    br.close()


def drain(bridge):
    out = []
    while True:
        got = bridge.poll(0.01)
        if not got:
            return out
        out += got


def run(board, bridge, ms, step_ms=20):
    msgs, state = [], None
    for _ in range(ms // step_ms):
        state = board.step(step_ms * 1000)
        msgs += drain(bridge)
    return msgs, state


def test_hello_then_ranges_match_distances(board, bridge):
    board.set_ranges(DISTANCES)
    msgs, state = run(board, bridge, 320)
    # Watchdog on (WDE, bit 3) with a 500 ms period (WDP2 | WDP0 of WDP3..0 = bits 5, 2..0)
    assert state["wdtcsr"] & 0x08 and state["wdtcsr"] & 0x27 == 0x05
    assert msgs[0].name == "HELLO"
    assert msgs[0].fields["board_kind"] == p.SPEC["board_kinds"]["arduino_mega"]
    assert msgs[0].fields["proto_version"] == p.SPEC["protocol_version"]
    ranges = [m for m in msgs if m.name == "RANGES"]
    assert len(ranges) == 3  # one ring cycle (4 slots of 25 ms) per 100 ms
    for m in ranges[1:]:  # the first cycle may have started before R was read
        for got, want in zip(m.fields["ranges_mm"], DISTANCES, strict=True):
            assert abs(got - want) <= TOL_MM, (m.fields, DISTANCES)
    assert bridge.ranges_body()["ranges_mm"] == ranges[-1].fields["ranges_mm"]
    assert sum(bridge.dropped.values()) == 0 and bridge.seq_gaps == 0


def test_out_of_range_reads_no_echo(board, bridge):
    board.set_ranges([4500, 20, 0, 0, 0, 0, 0, 0])  # max_range_mm is 4000
    msgs, _ = run(board, bridge, 220)
    last = [m for m in msgs if m.name == "RANGES"][-1].fields["ranges_mm"]
    assert last[0] == 0 and abs(last[1] - 20) <= TOL_MM and last[2:] == [0] * 6


def test_deadman_stops_motors_and_reports(board, bridge):
    run(board, bridge, 100)
    t0 = board.step(1000)["t_us"]
    bridge.send_wheels(500, -250)
    _, on = run(board, bridge, 60)
    # 500 of 1000 mm/s full scale -> duty 127; 250 -> 63, reversed
    assert (on["left_duty"], on["left_dir"], on["right_duty"], on["right_dir"]) == (127, 1, 63, 0)
    msgs, state = run(board, bridge, 160, step_ms=10)  # until ~230 ms after the DRIVE
    assert state["left_duty"] == 127 and not [m for m in msgs if m.name == "FAULT"]
    msgs, state = run(board, bridge, 80, step_ms=10)
    assert state["left_duty"] == 0 and state["right_duty"] == 0
    faults = [m for m in msgs if m.name == "FAULT"]
    assert len(faults) == 1 and faults[0].fields["raised"] == p.FAULT_BITS["deadman"]
    stopped = [
        e for k, e in board.events if k == "MOTOR_left" and e["duty"] == 0 and e["t_us"] > t0
    ]
    dt_ms = (stopped[0]["t_us"] - t0) / 1000
    assert 250 <= dt_ms <= 250 + 20 + 20, dt_ms  # deadman 250 ms, pin window 20 ms


def test_drive_kept_alive_by_repeats(board, bridge):
    run(board, bridge, 60)
    for _ in range(6):  # a DRIVE every 100 ms for 600 ms
        bridge.send_drive(0.3, 0.0)
        msgs, state = run(board, bridge, 100)
        assert state["left_duty"] == 76 and state["right_duty"] == 76  # 300 * 255 / 1000
        assert not [m for m in msgs if m.name == "FAULT"]


def test_turntable_rate_limit_and_servo_pulse(board, bridge):
    run(board, bridge, 60)
    bridge.send_turntable(0.7853981633974483, 1.5707963267948966)  # 45 deg at 90 deg/s
    msgs, _ = run(board, bridge, 260)
    head = [m for m in msgs if m.name == "HEAD"][-1].fields
    # ~0.25 s at 90 deg/s: 22.5 deg, moving at the limit
    assert 1800 <= head["angle_cdeg"] <= 2500 and head["rate_cdeg_s"] == 9000
    assert head["target_cdeg"] == 4500
    msgs, state = run(board, bridge, 400)
    head = [m for m in msgs if m.name == "HEAD"][-1].fields
    assert head["angle_cdeg"] == 4500 and head["rate_cdeg_s"] == 0
    # 1500 us + 45/170 * 1000 us = 1764.7 us, in whole 0.5 us Timer1 ticks: 1764.5 us.
    # Within a quarter tick: the fast-PWM off-by-one (OCR1A + 1 ticks) read 1765.0.
    assert abs(state["servo_us"] - 1764.5) <= 0.25
    body = bridge.turntable_body()
    assert body["angle"] == pytest.approx(0.7853981633974483, abs=1e-4) and body["rate"] == 0


def test_servo_pulse_is_1500_us_with_the_head_centred(board, bridge):
    # half a tick long (1500.5 us) was a 0.085 deg head offset, enough to flip the verdict
    # of a symmetric scene (uniform-clear went right under simavr)
    _, state = run(board, bridge, 100)
    assert abs(state["servo_us"] - 1500.0) <= 0.25
    bridge.send_turntable(math.radians(-1.0), 1.0)  # -100 cdeg: -11 ticks of 0.5 us
    _, state = run(board, bridge, 200)
    assert abs(state["servo_us"] - 1494.5) <= 0.25


class CorruptingSerial:
    """pyserial wrapper flipping one bit in a fraction of the bytes read (seeded)."""

    def __init__(self, inner, rate, seed):
        self.inner, self.rate, self.rng = inner, rate, random.Random(seed)
        self.clean = bytearray()
        self.flipped_at: list[int] = []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def __setattr__(self, name, value):
        if name == "timeout":
            self.inner.timeout = value
        else:
            super().__setattr__(name, value)

    def read(self, n):
        data = bytearray(self.inner.read(n))
        for i in range(len(data)):
            self.clean.append(data[i])
            if self.rng.random() < self.rate:
                data[i] ^= 1 << self.rng.randrange(8)
                self.flipped_at.append(len(self.clean) - 1)
        return bytes(data)


def frames_touched(clean: bytes, flipped_at: list[int]) -> int:
    """Frames that a flip damaged: the frame holding the byte (a delimiter belongs to the
    frame it ends) and, for a flipped delimiter, the frame after it too."""
    ends = [i for i, b in enumerate(clean) if b == 0]
    touched = set()
    for pos in flipped_at:
        k = next((j for j, e in enumerate(ends) if e >= pos), len(ends))
        touched.add(k)
        if k < len(ends) and ends[k] == pos:
            touched.add(k + 1)
    return len([k for k in touched if k < len(ends)])


def test_one_percent_corruption_never_decodes_a_bad_range(board, built):
    board.set_ranges(DISTANCES)
    wrapper = {}

    def opener(port, baud):
        wrapper["s"] = CorruptingSerial(open_pyserial(port, baud), 0.01, seed=11)
        return wrapper["s"]

    bridge = SerialBridge(board.pty, open_serial=opener)
    assert bridge.open()
    try:
        run(board, bridge, 200)  # settle: first ranges cycle
        before = bridge.decoder.accepted
        msgs, _ = run(board, bridge, 4000, step_ms=50)
    finally:
        bridge.close()
    ranges = [m for m in msgs if m.name == "RANGES"]
    assert len(ranges) > 25
    for m in ranges:
        for got, want in zip(m.fields["ranges_mm"], DISTANCES, strict=True):
            assert abs(got - want) <= TOL_MM
    s = wrapper["s"]
    assert len(s.flipped_at) > 20
    touched = frames_touched(bytes(s.clean), s.flipped_at)
    total_frames = bytes(s.clean).count(0)
    # Every damaged frame was refused, every intact one accepted.
    assert bridge.decoder.accepted == total_frames - touched
    assert bridge.decoder.accepted - before > 0
    assert sum(bridge.dropped.values()) >= touched // 2  # a lost delimiter merges two
    assert bridge.seq_gaps >= touched - 1


def test_board_reset_mid_run_bridge_recovers(board, bridge):
    board.set_ranges(DISTANCES)
    run(board, bridge, 220)
    assert bridge.ranges_valid and bridge.resets == 0
    board.reset()
    msgs, _ = run(board, bridge, 40)
    assert [m.name for m in msgs][:1] == ["HELLO"]
    assert bridge.resets == 1 and bridge.ranges_body() is None  # no stale ranges meanwhile
    run(board, bridge, 120)
    assert bridge.ranges_valid
    got = bridge.ranges_body()["ranges_mm"]
    assert all(abs(g - w) <= TOL_MM for g, w in zip(got, DISTANCES, strict=True))


def test_port_vanishes_and_comes_back(built, tmp_path):
    link = tmp_path / "carmi-board"  # a stable name, as the udev rule gives
    first = SimavrBoard()
    link.symlink_to(first.pty)
    bridge = SerialBridge(str(link), reconnect_s=0.05)
    assert bridge.open()
    second = None
    try:
        run(first, bridge, 120)
        assert bridge.hello is not None
        first.close()
        bridge.poll(0.1)
        assert not bridge.connected and bridge.ranges_body() is None
        second = SimavrBoard()
        link.unlink()
        link.symlink_to(second.pty)
        second.set_ranges(DISTANCES)
        assert bridge.ranges_body() is None
        msgs, _ = run(second, bridge, 240)
        # pyserial flushes input on open, so the new board's HELLO may be gone; its ranges
        # are what counts (a real Mega resets on open and says HELLO again anyway).
        assert bridge.connected and bridge.reconnects >= 1
        assert "RANGES" in [m.name for m in msgs] and bridge.ranges_valid
    finally:
        bridge.close()
        first.close()
        if second is not None:
            second.close()


def test_encoder_pulses_become_odometry(board, bridge):
    run(board, bridge, 60)
    bridge.send_wheels(200, -200)
    run(board, bridge, 20)
    board.pulse_encoders(100, 50)  # 100 pulses of 100 us: done within 20 ms
    msgs, _ = run(board, bridge, 60)
    odom = [m for m in msgs if m.name == "ODOM"][-1].fields
    assert (odom["left_ticks"], odom["right_ticks"]) == (100, -50)  # sign: driven direction
    body = bridge.odometry_body()  # 1000 ticks/m, 0.3 m track: dl 0.1 m, dr -0.05 m
    assert body["yaw"] == pytest.approx(-0.5)
    chord = 2 * (0.025 / -0.5) * math.sin(-0.25)
    assert body["x"] == pytest.approx(chord * math.cos(-0.25))
    assert body["v"] == pytest.approx(0.0) and body["w"] == pytest.approx(-0.4 / 0.3)


def test_board_counts_bad_commands(board, bridge):
    run(board, bridge, 60)
    good = p.encode_frame("DRIVE", 0, dict(left_mm_s=400, right_mm_s=400))
    bad = bytearray(good)
    bad[3] ^= 0x01  # 0x90 -> 0x91 in the payload: CRC fails, the board must not drive
    bridge._ser.write(bytes(bad) + b"\x05\x01\x02\x00")  # and a malformed COBS frame
    msgs, state = run(board, bridge, 500)
    assert state["left_duty"] == 0
    hb = [m for m in msgs if m.name == "HEARTBEAT"][-1].fields
    assert hb["rx_dropped"] == 2 and hb["rx_ok"] == 0
    assert hb["active"] & p.FAULT_BITS["rx_errors"]


def test_two_boards_at_once_free_running(built):
    # Each harness makes its own pty; free-running at real time.
    boards = [SimavrBoard(lockstep=False), SimavrBoard(lockstep=False)]
    bridges = [SerialBridge(b.pty) for b in boards]
    try:
        assert boards[0].pty != boards[1].pty
        for b, br in zip(boards, bridges, strict=True):
            assert br.open()
            b.set_ranges([700 + 100 * k for k in range(8)] if b is boards[0] else [300] * 8)
        t_end = time.monotonic() + 0.6
        while time.monotonic() < t_end:
            for br in bridges:
                br.poll(0.01)
        first, second = (br.ranges_body()["ranges_mm"] for br in bridges)
        assert all(abs(g - (700 + 100 * k)) <= TOL_MM for k, g in enumerate(first))
        assert all(abs(g - 300) <= TOL_MM for g in second)
        # real time: ~0.6 s of board time, allowing for start-up
        board_ms = bridges[0].latest["RANGES"].fields["board_ms"]
        assert 100 <= board_ms <= 800  # not faster than real time; slack for a loaded machine
    finally:
        for br in bridges:
            br.close()
        for b in boards:
            b.close()


def _scripted_run(built) -> list:
    board = SimavrBoard()
    bridge = SerialBridge(board.pty)
    try:
        assert bridge.open()
        board.set_ranges(DISTANCES)
        msgs, _ = run(board, bridge, 200, step_ms=50)
        bridge.send_drive(0.2, 0.5)
        bridge.send_turntable(-0.5, 1.0)
        more, _ = run(board, bridge, 400, step_ms=50)
        return [(m.name, m.seq, m.fields) for m in msgs + more]
    finally:
        bridge.close()
        board.close()


def test_lockstep_runs_are_identical(built):
    # The same inputs at the same steps give the same frames, field for field.
    first, second = _scripted_run(built), _scripted_run(built)
    assert len(first) >= 30  # 600 ms: HELLO, 6 RANGES, 12 HEAD + ODOM, FAULT, HEARTBEAT
    assert first == second
