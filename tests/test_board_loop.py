"""The sensor board in the loop: the ultrasonic service on the board's serial line, and
`carmi referee run --board simavr|micropython` against `--board sim`."""

import argparse
import itertools
import json
import math
import queue
import subprocess
import sys
from pathlib import Path

import msgpack
import numpy as np
import pytest
import serial

from services.common import bus, codec
from services.common.runtime import ServiceShell
from services.common.topology import SERVICE_ORDER, load_topology
from services.referee import runner
from services.referee.board import (
    BoardEngine,
    EncoderFeed,
    PtyLine,
    board_missing,
    open_board,
    pins_drive,
    servo_angle,
    wheel_mm_s,
    wheel_travel_m,
)
from services.referee.engine import Engine
from services.referee.local import board_shells, services_up
from services.referee.scenario import load_scenario
from services.ultrasonic.serial_bridge import open_pyserial
from services.ultrasonic.service import (
    SENT_TOPIC,
    BoardShell,
    TtyReadFirst,
    board_topology,
    make_shell,
    serial_settings,
)
from tests.busutil import Collector, wait_until

ROOT = Path(__file__).resolve().parents[1]
EMPTY = ROOT / "services" / "referee" / "scenarios" / "empty.toml"
sys.path.insert(0, str(ROOT / "firmware" / "harness"))
from micropython_board import MicroPythonBoard  # noqa: E402 - firmware tooling on its path


def need(kind: str) -> None:
    why = board_missing(kind)
    if why:
        pytest.skip(f"board {kind}: {why}")


# ---------------------------------------------------------------- board arithmetic


def test_servo_pulse_to_head_angle():
    assert servo_angle(1500) == 0.0
    assert servo_angle(2500) == pytest.approx(math.radians(170.0))
    assert servo_angle(1000) == pytest.approx(math.radians(-85.0))
    assert servo_angle(0) == 0.0  # no pulse yet: the centre


def test_motor_pins_to_body_speed():
    assert wheel_mm_s(255, 1) == 1000.0
    assert wheel_mm_s(51, 0) == -200.0
    # left 200 mm/s, right 400 mm/s on a 0.30 m track: v = 0.3 m/s, w = 0.2 / 0.3 rad/s
    v, w = pins_drive({"left_duty": 51, "left_dir": 1, "right_duty": 102, "right_dir": 1}, 0.30)
    assert v == pytest.approx(0.3) and w == pytest.approx(0.2 / 0.3)


def test_encoder_ticks_carry_their_fractions():
    assert wheel_travel_m(0.0, 1.0, 1.0, 0.30) == (-0.15, 0.15)
    feed = EncoderFeed(0.30, 1000.0)
    feed.add(0.3, 0.0, 0.1)  # 30 mm each wheel
    assert feed.take() == (30, 30) and feed.take() == (0, 0)
    for _ in range(2):
        feed.add(0.00155, 0.0, 1.0)  # 1.55 ticks a time: 1, then 2 (3.1 in all)
    assert feed.take() == (3, 3)
    assert feed.carry[0] == pytest.approx(0.1)
    feed.add(-0.1, 0.0, 0.1)  # backwards: pulses have no sign (the board gives it)
    assert feed.take() == (10, 10)


def test_board_topology_swaps_in_the_board_keys():
    topo = load_topology()
    spec = board_topology(topo).services["ultrasonic"]
    assert spec.inputs == ("ultrasonic/raw",)
    assert set(spec.outputs) == {"ultrasonic/ranges", "state/turntable", "state/odometry"}
    assert set(spec.board_inputs) == {"ultrasonic/raw", "cmd/drive", "cmd/turntable"}
    assert topo.services["ultrasonic"].inputs == ("ultrasonic/raw", "state/turntable")


def test_read_first_sees_every_byte_written_to_a_pty():
    line = PtyLine()
    ser = TtyReadFirst(open_pyserial(line.port, 115200))
    try:
        data = bytes(range(256)) * 4
        line.write(data)
        assert ser.in_waiting == len(data)  # at once: no wait for the kernel's worker
        assert ser.read(2000) == data
        ser.write(b"\x00\x11")
        assert line.read() == b"\x00\x11"
    finally:
        ser.close()
        line.close()


def test_read_first_writes_all_or_says_the_line_is_full():
    line = PtyLine()
    ser = TtyReadFirst(open_pyserial(line.port, 115200))
    ser.write_wait_s = 0.05
    try:
        assert ser.write(b"\x01" * 1000) == 1000
        assert line.read() == b"\x01" * 1000
        with pytest.raises(serial.SerialTimeoutException):
            ser.write(b"\x02" * 1_000_000)  # far more than the pty holds, nobody reading
    finally:
        ser.close()
        line.close()


# ---------------------------------------------------------------- the service on a board


def put(session, topic: str, body: dict, tick: int, stamp_ns: int) -> None:
    schema = load_topology().schema_of(topic)
    payload = codec.encode(schema, body, stamp_ns=stamp_ns, tick=tick, seq=tick, sender="test")
    session.put(bus.key("carmi", topic), payload)


def get_tick(collector: Collector, tick: int) -> dict:
    """The collector's message of `tick` (earlier ones skipped)."""
    while (msg := collector.get())["header"]["tick"] != tick:
        pass
    return msg


def test_without_a_port_the_service_is_the_plain_shell():
    with bus.open_session(bus.isolated_config()) as session:
        shell = make_shell(session, None)
        try:
            assert type(shell) is ServiceShell
            assert shell.spec.inputs == ("ultrasonic/raw", "state/turntable")
        finally:
            shell.close()


def test_board_service_in_lockstep_publishes_the_board_and_sends_commands():
    topo = load_topology()
    board = MicroPythonBoard()
    with bus.open_session(bus.isolated_config()) as session:
        shell = make_shell(session, None, port="mpy", open_serial=board.open_serial)
        outs = {
            t: Collector(session, bus.key("carmi", t), topo.schema_of(t))
            for t in ("ultrasonic/ranges", "state/turntable", "state/odometry")
        }
        sent = Collector(session, bus.key("carmi", SENT_TOPIC))
        try:
            assert isinstance(shell, BoardShell)
            board.set_ranges([1000, 0, 500, 0, 0, 0, 0, 3000])
            board.step(200_000)  # the first ring cycle fires pair 0+4 before the ranges are in
            put(session, "ultrasonic/raw", {"ranges_mm": [0] * 8, "board_ms": 100}, 0, 10**8)
            ranges = outs["ultrasonic/ranges"].get()
            assert ranges["header"]["tick"] == 0
            # the board's own ranges (1 mm of rounding), not the marker's zeros
            assert ranges["ranges_m"][[0, 2, 7]] == pytest.approx([1.0, 0.5, 3.0], abs=0.002)
            assert np.isnan(ranges["ranges_m"][1])
            assert outs["state/turntable"].get()["angle"] == 0.0
            assert outs["state/odometry"].get()["header"]["tick"] == 0

            # tick-0 commands: both in, then written, then acknowledged
            put(session, "cmd/drive", {"v": 0.3, "w": 0.0}, 0, 10**8)
            put(session, "cmd/turntable", {"angle": 0.5, "rate": 1.0}, 0, 10**8)
            assert msgpack.unpackb(sent.get()) == {"tick": 0}
            pins = board.step(100_000)
            assert pins["left_duty"] == pins["right_duty"] == 76  # 300 of 1000 mm/s * 255
            assert pins["servo_us"] > 1500  # turning left

            # a broken frame on the line: dropped, counted, visible in the status
            board.serial.to_pc += b"\x03\x07\x07\x00"
            put(session, "ultrasonic/raw", {"ranges_mm": [0] * 8, "board_ms": 200}, 1, 2 * 10**8)
            get_tick(outs["ultrasonic/ranges"], 1)
            (reply,) = session.get(bus.key("carmi", "ultrasonic/status"))
            status = msgpack.unpackb(reply.ok.payload.to_bytes())
            assert status["board"]["dropped_total"] == 1
            assert status["board"]["connected"] and status["board"]["sent_ticks"] == 1

            # the board silent for 0.8 s of sim time: head still, no stale ranges
            put(session, "ultrasonic/raw", {"ranges_mm": [0] * 8, "board_ms": 0}, 2, 10**9)
            get_tick(outs["state/turntable"], 2)
            with pytest.raises(queue.Empty):
                outs["ultrasonic/ranges"].get(timeout=0.3)
        finally:
            for c in (*outs.values(), sent):
                c.close()
            shell.close()


def test_serial_settings_shipped_then_config_file_then_command_line(tmp_path):
    assert serial_settings()["port"] == ""  # shipped: no board, the plain service
    conf = tmp_path / "ultrasonic.toml"
    conf.write_text('[serial]\nport = "/dev/carmi-board"\nticks_per_m = 2000.0\n')
    args = argparse.Namespace(config=str(conf), port=None, baud=None)
    settings = serial_settings(args)
    assert settings["port"] == "/dev/carmi-board" and settings["ticks_per_m"] == 2000.0
    assert settings["track_m"] == 0.30  # kept from the shipped table
    args.port, args.baud = "/dev/ttyUSB1", 57600
    assert serial_settings(args)["port"] == "/dev/ttyUSB1"
    assert serial_settings(args)["baud"] == 57600


def test_board_service_in_real_time_publishes_as_frames_come_and_forwards_commands():
    board = MicroPythonBoard()
    topo = load_topology()
    with bus.open_session(bus.isolated_config()) as session:
        ranges = Collector(session, bus.key("carmi", "ultrasonic/ranges"), "ultrasonic.ranges")
        shell = make_shell(session, None, port="mpy", open_serial=board.open_serial, realtime=True)
        try:
            board.set_ranges([0, 0, 800, 0, 0, 0, 0, 0])
            board.step(200_000)
            msg = ranges.get()
            assert msg["header"]["tick"] == -1
            assert msg["ranges_m"][2] == pytest.approx(0.8, abs=0.002)
            payload = codec.encode(
                topo.schema_of("cmd/drive"),
                {"v": -0.2, "w": 0.0},
                stamp_ns=0,
                tick=-1,
                seq=0,
                sender="test",
            )
            session.put(bus.key("carmi", "cmd/drive"), payload)
            assert wait_until(lambda: board.serial.to_board)  # written as it came
            pins = board.step(100_000)
            assert pins["left_duty"] == 51 and pins["left_dir"] == 0  # 200 of 1000 mm/s back
        finally:
            shell.close()
            ranges.close()


# ---------------------------------------------------------------- the referee with a board


def run_empty(kind: str, processes: bool = False, repeat: bool = False):
    """One trial of empty.toml: (trial result, records, exit codes); with repeat, the
    records of the same trial run again on the same board are appended to the tuple."""
    scenario = load_scenario(EMPTY)
    board = open_board(kind) if kind != "sim" else None
    try:
        port = board.port if board is not None else None
        with services_up(processes, board_port=port) as (session, codes):
            engine = Engine(session) if board is None else BoardEngine(session, board)
            engine.wait_ready(scenario)
            options = runner.RunOptions(trials=1, alternate=False)
            run = runner.run_scenario(engine, scenario, options)
            trial = run.result["trials"][0]
            again = engine.run_trial(scenario, trial["seed"]) if repeat else None
            engine.close()
    finally:
        if board is not None:
            board.close()
    out = (trial, run.records[0], codes)
    return (*out, again.records) if repeat else out


def trajectory(records) -> list[str]:
    return [repr((r["t"], *r["robot"], r["head"], *r["cmd"])) for r in records]


@pytest.fixture(scope="module")
def sim_run():
    return run_empty("sim")


def close_to_sim(trial, records, sim_run) -> None:
    sim_trial, sim_records, _ = sim_run
    assert trial["outcome"] == "success"
    end, sim_end = np.array(records[-1]["robot"][:2]), np.array(sim_records[-1]["robot"][:2])
    assert np.hypot(*(end - sim_end)) < 0.3
    assert trial["distance_m"] == pytest.approx(sim_trial["distance_m"], rel=0.2)


def test_simavr_in_the_loop_follows_the_sim_trajectory(sim_run):
    need("simavr")
    trial, records, _, again = run_empty("simavr", repeat=True)
    close_to_sim(trial, records, sim_run)
    assert trajectory(again) == trajectory(records)  # a trial does not depend on the last
    # one tick more command latency: the board moves a tick later than the sim's first move
    first = [
        next(i for i, r in enumerate(rs) if r["robot"][0] != rs[0]["robot"][0])
        for rs in (sim_run[1], records)
    ]
    assert first[1] == first[0] + 1


def test_simavr_in_the_loop_same_trajectory_in_processes():
    need("simavr")
    _, single, _ = run_empty("simavr")
    _, multi, codes = run_empty("simavr", processes=True)
    assert trajectory(single) == trajectory(multi)
    assert codes == [0] * len(SERVICE_ORDER)


def test_micropython_in_the_loop_follows_the_sim_and_repeats_a_trial(sim_run):
    need("micropython")
    trial, records, _, again = run_empty("micropython", repeat=True)
    close_to_sim(trial, records, sim_run)
    assert trajectory(again) == trajectory(records)


@pytest.mark.parametrize("kind", ["simavr", "micropython"])
def test_referee_run_cli_with_a_board(kind, tmp_path, sim_run):
    need(kind)
    out = tmp_path / "r.json"
    cmd = [sys.executable, "-m", "services.cli", "referee", "run", str(EMPTY)]
    cmd += ["--trials", "1", "--board", kind, "--json", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    trial = json.loads(out.read_text())["scenarios"][0]["trials"][0]
    assert trial["outcome"] == "success"
    assert trial["distance_m"] == pytest.approx(sim_run[0]["distance_m"], rel=0.2)


def test_board_deadman_stops_the_robot_when_the_statemachine_dies():
    need("simavr")
    scenario = load_scenario(EMPTY)
    board = open_board("simavr")
    with bus.open_session(bus.isolated_config()) as session:
        started = board_shells(session, "carmi", SERVICE_ORDER, board.port)
        shells = dict(zip(SERVICE_ORDER, started, strict=True))
        engine = BoardEngine(session, board)
        try:
            engine.wait_ready(scenario)
            ticks = engine.drive_ticks(scenario, 60, answer_timeout_s=0.3)
            world, answers, _ = next(itertools.dropwhile(lambda x: x[0].t < 2.0, ticks))
            assert answers is not None and world.v > 0.2
            shells.pop("statemachine").close()  # its commands stop, as if killed
            after = [(a, pins["left_duty"], w.v) for w, a, pins in itertools.islice(ticks, 12)]
            assert all(a is None for a, _, _ in after)
            # the last DRIVE enters the next step; 250 ms later the board cuts the motors
            assert next(i for i, (_, duty, _) in enumerate(after) if duty == 0) <= 3
            assert after[-1][2] == 0.0  # and the world's robot has come to a stop
            assert shells["ultrasonic"].status()["board"]["faults_seen"] >= 1
        finally:
            engine.close()
            for shell in shells.values():
                shell.close()
            board.close()


def test_board_name_unknown_is_refused():
    assert "unknown board" in board_missing("esp32")
