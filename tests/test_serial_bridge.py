"""SerialBridge and its conversions, against an in-memory serial port (no hardware)."""

import math
import time

import pytest
import serial

from services.ultrasonic import protocol as p
from services.ultrasonic import serial_bridge as sb


class FakeSerial:
    """Bytes queued by the test come out of read(); writes are kept."""

    def __init__(self):
        self.rx = bytearray()
        self.tx = bytearray()
        self.timeout = 0
        self.gone = False

    @property
    def in_waiting(self):
        if self.gone:
            raise serial.SerialException("device vanished")
        return len(self.rx)

    def read(self, n):
        if self.gone:
            raise serial.SerialException("device vanished")
        out = bytes(self.rx[:n])
        del self.rx[:n]
        return out

    def write(self, data):
        self.tx += data
        return len(data)

    def close(self):
        pass


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


HELLO = dict(proto_version=1, fw_major=1, fw_minor=0, board_kind=1, reset_cause=1, board_ms=0)
RANGES = dict(ranges_mm=[1000, 0, 250, 4000, 500, 1500, 3000, 100], board_ms=100)


def make_bridge(ports):
    clock = Clock()

    def opener(port, baud):
        if not ports:
            raise serial.SerialException("no such port")
        return ports.pop(0)

    return sb.SerialBridge("/dev/fake", open_serial=opener, clock=clock, reconnect_s=0.0), clock


def test_wheel_speeds_by_hand():
    # v = 0.2 m/s, w = 1 rad/s, track 0.3 m: wheels 0.2 -+ 0.15 m/s
    assert sb.wheel_speeds_mm_s(0.2, 1.0, 0.3) == (50, 350)
    assert sb.wheel_speeds_mm_s(0.0, 0.0, 0.3) == (0, 0)
    assert sb.wheel_speeds_mm_s(100.0, 0.0, 0.3) == (32767, 32767)  # clipped to i16
    assert sb.body_speed(50, 350, 0.3) == pytest.approx((0.2, 1.0))


def test_angles():
    assert sb.rad_to_cdeg(math.pi / 4) == 4500
    assert sb.rad_to_cdeg(-math.pi / 2) == -9000
    assert sb.cdeg_to_rad(18000) == pytest.approx(math.pi)


def test_integrate_pose_straight_and_turn():
    assert sb.integrate_pose((0, 0, 0), 0.1, 0.1, 0.3) == pytest.approx((0.1, 0, 0))
    # Spin in place: wheels -+0.15 m on a 0.3 m track turn 1 rad, no translation.
    assert sb.integrate_pose((1, 2, 0), -0.15, 0.15, 0.3) == pytest.approx((1, 2, 1.0))
    # Quarter circle of radius 0.15 m: left wheel still, right wheel 0.3 * pi / 2.
    x, y, yaw = sb.integrate_pose((0, 0, 0), 0.0, 0.3 * math.pi / 2, 0.3)
    assert yaw == pytest.approx(math.pi / 2)
    # Midpoint heading: chord of length 2 r sin(45 deg) at 45 deg
    chord = 2 * 0.15 * math.sin(math.pi / 4)
    assert (x, y) == pytest.approx((chord * math.cos(math.pi / 4), chord * math.sin(math.pi / 4)))


def test_bodies():
    head = p.Message(
        "HEAD", 0, dict(angle_cdeg=9000, target_cdeg=9000, rate_cdeg_s=-4500, board_ms=0)
    )
    assert sb.turntable_body(head) == pytest.approx({"angle": math.pi / 2, "rate": -math.pi / 4})
    assert sb.ranges_body(p.Message("RANGES", 0, RANGES)) == {
        "ranges_mm": RANGES["ranges_mm"],
        "board_ms": 100,
    }


def test_odometry_from_ticks():
    odo = sb.Odometry(track_m=0.3, ticks_per_m=1000.0)
    f = dict(left_ticks=0, right_ticks=0, left_mm_s=100, right_mm_s=100, board_ms=0)
    assert odo.update(p.Message("ODOM", 0, f)) == pytest.approx(
        {"x": 0, "y": 0, "yaw": 0, "v": 0.1, "w": 0}
    )
    f = dict(f, left_ticks=100, right_ticks=100)
    assert odo.update(p.Message("ODOM", 1, f))["x"] == pytest.approx(0.1)
    odo.rebase()  # board restarted: counters from 0, pose kept
    f = dict(f, left_ticks=0, right_ticks=0)
    assert odo.update(p.Message("ODOM", 0, f))["x"] == pytest.approx(0.1)


def test_poll_decodes_and_counts():
    port = FakeSerial()
    bridge, clock = make_bridge([port])
    port.rx += p.encode_frame("HELLO", 0, HELLO) + p.encode_frame("RANGES", 1, RANGES)
    port.rx += b"\x07\x09\x00"  # a bad frame
    port.rx += p.encode_frame("RANGES", 3, RANGES)  # seq 2 lost
    msgs = bridge.poll(0.0)
    assert [m.name for m in msgs] == ["HELLO", "RANGES", "RANGES"]
    assert bridge.dropped["cobs"] == 1
    assert bridge.seq_gaps == 1
    assert bridge.ranges_body() == {"ranges_mm": RANGES["ranges_mm"], "board_ms": 100}
    clock.t += 0.6  # older than stale_s = 0.5: never published
    assert bridge.ranges_body() is None


def test_board_reset_invalidates_ranges():
    port = FakeSerial()
    bridge, clock = make_bridge([port])
    port.rx += p.encode_frame("HELLO", 0, HELLO) + p.encode_frame("RANGES", 1, RANGES)
    bridge.poll(0.0)
    assert bridge.ranges_valid and bridge.resets == 0
    port.rx += p.encode_frame("HELLO", 0, HELLO)
    bridge.poll(0.0)
    assert bridge.resets == 1
    assert bridge.ranges_body() is None
    assert bridge.seq_gaps == 0  # a restart's seq 0 is no gap
    port.rx += p.encode_frame("RANGES", 1, RANGES)
    bridge.poll(0.0)
    assert bridge.ranges_valid


def test_reconnect_after_port_vanishes():
    first, second = FakeSerial(), FakeSerial()
    bridge, clock = make_bridge([first])
    first.rx += p.encode_frame("HELLO", 0, HELLO) + p.encode_frame("RANGES", 1, RANGES)
    bridge.poll(0.0)
    first.gone = True
    assert bridge.poll(0.0) == []
    assert not bridge.connected and bridge.reconnects == 1
    assert bridge.ranges_body() is None
    ports = [second]
    bridge._open_serial = lambda port, baud: ports.pop(0)
    second.rx += p.encode_frame("RANGES", 5, RANGES)
    msgs = bridge.poll(0.0)
    assert [m.name for m in msgs] == ["RANGES"] and bridge.connected
    assert bridge.ranges_valid


def test_commands_on_the_wire():
    port = FakeSerial()
    bridge, _ = make_bridge([port])
    assert bridge.send_drive(0.2, 1.0)
    assert bridge.send_turntable(math.pi / 4, math.pi / 2)
    assert bridge.send_config(deadman_ms=300)
    assert bridge.send_stop()
    msgs = p.Decoder("pc_to_board").feed(bytes(port.tx))
    assert [(m.name, m.seq) for m in msgs] == [
        ("DRIVE", 0),
        ("TURNTABLE", 1),
        ("CONFIG", 2),
        ("STOP", 3),
    ]
    assert msgs[0].fields == {"left_mm_s": 50, "right_mm_s": 350}
    assert msgs[1].fields == {"target_cdeg": 4500, "rate_cdeg_s": 9000}
    assert msgs[2].fields["deadman_ms"] == 300 and msgs[2].fields["slot_ms"] == 0
    with pytest.raises(ValueError):
        bridge.send_config(nonsense=1)


def test_no_port_no_crash():
    bridge, _ = make_bridge([])
    assert bridge.poll(0.0) == []
    assert not bridge.send_drive(0.1, 0.0)


def test_bus_outputs_and_commands():
    port = FakeSerial()
    bridge, _ = make_bridge([port])
    head = dict(angle_cdeg=-9000, target_cdeg=0, rate_cdeg_s=0, board_ms=5)
    odom = dict(left_ticks=0, right_ticks=0, left_mm_s=-100, right_mm_s=-100, board_ms=5)
    port.rx += p.encode_frame("HELLO", 0, HELLO) + p.encode_frame("RANGES", 1, RANGES)
    port.rx += p.encode_frame("HEAD", 2, head) + p.encode_frame("ODOM", 3, odom)
    out = bridge.bus_outputs(bridge.poll(0.0))
    assert set(out) == {"ultrasonic/raw", "state/turntable", "state/odometry"}
    assert out["ultrasonic/raw"]["ranges_mm"] == RANGES["ranges_mm"]
    assert out["state/turntable"] == pytest.approx({"angle": -math.pi / 2, "rate": 0.0})
    assert out["state/odometry"] == pytest.approx({"x": 0, "y": 0, "yaw": 0, "v": -0.1, "w": 0})
    assert bridge.handle_command("cmd/drive", {"v": 0.1, "w": 0.0})
    assert bridge.handle_command("cmd/turntable", {"angle": 0.0, "rate": 1.0})
    sent = p.Decoder("pc_to_board").feed(bytes(port.tx))
    assert [m.name for m in sent] == ["DRIVE", "TURNTABLE"]
    assert sent[0].fields == {"left_mm_s": 100, "right_mm_s": 100}
    assert sent[1].fields["rate_cdeg_s"] == round(math.degrees(1.0) * 100)
    with pytest.raises(KeyError):
        bridge.handle_command("cmd/other", {})


def test_reset_forgets_head_state():
    port = FakeSerial()
    bridge, _ = make_bridge([port])
    head = dict(angle_cdeg=4500, target_cdeg=4500, rate_cdeg_s=0, board_ms=5)
    port.rx += p.encode_frame("HELLO", 0, HELLO) + p.encode_frame("HEAD", 1, head)
    bridge.poll(0.0)
    assert bridge.turntable_body()["angle"] == pytest.approx(math.pi / 4)
    port.rx += p.encode_frame("HELLO", 0, HELLO)
    assert bridge.bus_outputs(bridge.poll(0.0)) == {}
    assert bridge.turntable_body() is None


def test_bodies_pass_the_bus_schemas():
    from services.common import codec

    port = FakeSerial()
    bridge, _ = make_bridge([port])
    head = dict(angle_cdeg=-9000, target_cdeg=0, rate_cdeg_s=300, board_ms=5)
    odom = dict(left_ticks=0, right_ticks=10, left_mm_s=-100, right_mm_s=100, board_ms=5)
    port.rx += p.encode_frame("HELLO", 0, HELLO) + p.encode_frame("RANGES", 1, RANGES)
    port.rx += p.encode_frame("HEAD", 2, head) + p.encode_frame("ODOM", 3, odom)
    port.rx += p.encode_frame("ODOM", 4, dict(odom, right_ticks=20))
    out = bridge.bus_outputs(bridge.poll(0.0))
    schemas = {
        "ultrasonic/raw": "ultrasonic.raw",
        "state/turntable": "state.turntable",
        "state/odometry": "state.odometry",
    }
    for topic, body in out.items():
        wire = codec.encode(schemas[topic], body, stamp_ns=0, tick=-1, seq=0, sender="t")
        back = codec.decode(wire, schemas[topic])
        assert {k: back[k] for k in body} == body


def test_frozen_sim_clock_does_not_hang_poll():
    # In lock-step the clock is the sim's and stands still during a poll.
    port = FakeSerial()
    bridge, clock = make_bridge([port])
    t0 = time.monotonic()
    assert bridge.poll(0.05) == []
    assert time.monotonic() - t0 < 1.0
    port.rx += p.encode_frame("RANGES", 1, RANGES)
    bridge.poll(0.0)
    clock.t = 0.4
    assert bridge.ranges_valid
    clock.t = 0.6  # the sim moved on past stale_s without new ranges
    assert not bridge.ranges_valid


@pytest.mark.parametrize(
    ("v", "w"), [(math.nan, 0.0), (0.1, math.inf), (-math.inf, 0.0), (math.nan, math.nan)]
)
def test_a_non_finite_drive_is_refused_with_a_stop(v, w):
    port = FakeSerial()
    bridge, _ = make_bridge([port])
    assert bridge.send_drive(v, w)
    msgs = p.Decoder("pc_to_board").feed(bytes(port.tx))
    assert [m.name for m in msgs] == ["STOP"] and bridge.refused == 1


def test_a_non_finite_head_command_holds_the_head():
    port = FakeSerial()
    bridge, _ = make_bridge([port])
    assert bridge.send_turntable(math.nan, 1.0)
    (msg,) = p.Decoder("pc_to_board").feed(bytes(port.tx))
    assert (msg.name, msg.fields["rate_cdeg_s"]) == ("TURNTABLE", 0) and bridge.refused == 1


def test_drive_clamped_to_the_configured_maximum():
    # 5 m/s and 9 rad/s asked; 0.5 m/s and 1.5 rad/s on a 0.3 m track: 0.5 -+ 0.225 m/s
    port = FakeSerial()
    bridge, _ = make_bridge([port])
    assert bridge.send_drive(5.0, 9.0)
    (msg,) = p.Decoder("pc_to_board").feed(bytes(port.tx))
    assert (msg.fields["left_mm_s"], msg.fields["right_mm_s"]) == (275, 725)
    assert bridge.refused == 0
