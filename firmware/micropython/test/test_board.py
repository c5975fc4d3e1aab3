# Board behaviour with the fake HAL (MicroPython and CPython).
import board
import carmi_proto as cp
from fake_hal import FakeHal
from proto_spec import FAULTS, RESETS

DIST = [1000, 0, 250, 3999, 500, 1500, 3000, 100]


def make(cause=1):
    hal = FakeHal(cause)
    b = board.Board(hal)
    b.start()
    return hal, b, cp.Decoder("board_to_pc")


def run(hal, b, ms):
    for _ in range(ms):
        hal.now += 1
        b.step()


def received(hal, dec):
    msgs = dec.feed(bytes(hal.tx))
    hal.tx = bytearray()
    return msgs


def names(msgs):
    return [m[0] for m in msgs]


def test_hello_first():
    hal, b, dec = make()
    msgs = received(hal, dec)
    assert names(msgs) == ["HELLO"]
    assert msgs[0][2]["board_kind"] == 2 and msgs[0][2]["proto_version"] == 1
    assert hal.wdt_started and hal.fired == [(0, 4)]


def test_watchdog_reset_reported():
    hal, b, dec = make(cause=RESETS["watchdog"])
    msgs = received(hal, dec)
    assert names(msgs) == ["HELLO", "FAULT"]
    assert msgs[1][2]["raised"] == FAULTS["watchdog_reset"]


def test_ranges_every_ring_cycle():
    hal, b, dec = make()
    hal.dist_mm = list(DIST)
    run(hal, b, 100)
    ranges = [m for m in received(hal, dec) if m[0] == "RANGES"]
    assert len(ranges) == 1 and ranges[0][2]["board_ms"] == 100
    # 1000 mm -> 5830 us -> 999 mm (integer us and mm both truncate)
    got = ranges[0][2]["ranges_mm"]
    for g, w in zip(got, DIST):
        assert abs(g - w) <= 1, (got, DIST)
    assert hal.fired[:5] == [(0, 4), (1, 5), (2, 6), (3, 7), (0, 4)]


def test_deadman_stops_motors():
    hal, b, dec = make()
    received(hal, dec)
    hal.rx += cp.encode_frame("DRIVE", 0, {"left_mm_s": 500, "right_mm_s": -250})
    run(hal, b, 1)
    assert hal.motors == [(127, True), (63, False)]
    run(hal, b, 250)  # 250 ms after the DRIVE: still on
    assert hal.motors[0][0] == 127
    run(hal, b, 1)
    assert hal.motors == [(0, True), (0, True)]
    faults = [m for m in received(hal, dec) if m[0] == "FAULT"]
    assert len(faults) == 1 and faults[0][2]["raised"] == FAULTS["deadman"]


def test_a_drive_beyond_the_top_speed_is_held_to_it():
    # max_wheel_mm_s 1000 (the default): 5000 mm/s is driven and reported as 1000
    hal, b, dec = make()
    received(hal, dec)
    hal.rx += cp.encode_frame("DRIVE", 0, {"left_mm_s": 5000, "right_mm_s": -32768})
    run(hal, b, 50)
    assert hal.motors == [(255, True), (255, False)] and b.wheels == [1000, -1000]
    odom = [m for m in received(hal, dec) if m[0] == "ODOM"]
    assert (odom[-1][2]["left_mm_s"], odom[-1][2]["right_mm_s"]) == (1000, -1000)


def test_head_rate_limit():
    hal, b, dec = make()
    hal.rx += cp.encode_frame("TURNTABLE", 0, {"target_cdeg": 4500, "rate_cdeg_s": 9000})
    run(hal, b, 250)
    heads = [m[2] for m in received(hal, dec) if m[0] == "HEAD"]
    # a head step every 10 ms (t = 10 .. 250), each 9000 cdeg/s * 0.01 s = 90 cdeg: 25 * 90
    assert heads[-1]["board_ms"] == 250 and heads[-1]["angle_cdeg"] == 2250
    assert heads[-1]["rate_cdeg_s"] == 9000
    run(hal, b, 500)
    assert abs(hal.servo - (1500 + 4500 * 1000 / 17000)) < 1e-6


def test_head_limit_fault_and_stop():
    hal, b, dec = make()
    received(hal, dec)
    hal.rx += cp.encode_frame("TURNTABLE", 0, {"target_cdeg": 20000, "rate_cdeg_s": 100})
    hal.rx += cp.encode_frame("DRIVE", 1, {"left_mm_s": 100, "right_mm_s": 100})
    hal.rx += cp.encode_frame("STOP", 2)
    run(hal, b, 1)
    faults = [m[2]["raised"] for m in received(hal, dec) if m[0] == "FAULT"]
    assert faults == [FAULTS["head_limit"], FAULTS["stop"]]
    assert b.head_target == 17000 and hal.motors[0][0] == 0


def test_bad_frames_counted_in_heartbeat():
    hal, b, dec = make()
    good = cp.encode_frame("DRIVE", 0, {"left_mm_s": 0, "right_mm_s": 0})
    bad = bytearray(good)
    bad[3] ^= 0x10  # inside the payload: a CRC failure
    hal.rx += bytes(bad) + good + cp.encode_frame("HELLO", 0, {"proto_version": 1,
        "fw_major": 1, "fw_minor": 0, "board_kind": 1, "reset_cause": 0, "board_ms": 0})
    run(hal, b, 500)
    msgs = received(hal, dec)
    hb = [m[2] for m in msgs if m[0] == "HEARTBEAT"][-1]
    assert hb["rx_ok"] == 1 and hb["rx_dropped"] == 2  # bad CRC, HELLO is not a command
    assert hb["active"] & FAULTS["rx_errors"]


def test_config_changes_slot():
    hal, b, dec = make()
    hal.rx += cp.encode_frame("CONFIG", 0, {"deadman_ms": 0, "slot_ms": 10, "max_range_mm": 0,
                                            "state_ms": 0, "heartbeat_ms": 0,
                                            "max_wheel_mm_s": 0})
    run(hal, b, 100)
    ranges = [m for m in received(hal, dec) if m[0] == "RANGES"]
    assert len(ranges) >= 2 and b.cfg["deadman_ms"] == 250


def test_encoder_ticks_signed():
    hal, b, dec = make()
    hal.rx += cp.encode_frame("DRIVE", 0, {"left_mm_s": 100, "right_mm_s": -100})
    run(hal, b, 1)
    hal.enc = [30, 20]
    run(hal, b, 50)
    odom = [m[2] for m in received(hal, dec) if m[0] == "ODOM"][-1]
    assert (odom["left_ticks"], odom["right_ticks"]) == (30, -20)
