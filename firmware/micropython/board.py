# carmi sensor board behaviour for MicroPython, the same as firmware/arduino/carmi_board.ino:
# the ring fired in opposite pairs, the rate-limited head, the wheels with the deadman stop,
# faults, periodic reports. All I/O goes through a HAL object (hal.py on a board, a fake
# in the tests), so this module runs unchanged under CPython and MicroPython.
from board_logic import clip_head, deadman_expired, echo_to_mm, head_step, servo_us
from board_logic import clamp_wheel, trunc_div, wheel_duty
from carmi_proto import Decoder, encode_frame
from proto_spec import BOARD_KINDS, CONFIG_DEFAULTS, FAULTS, PROTO_VERSION, RESETS

FW_MAJOR = 1
FW_MINOR = 0
HEAD_DT_MS = 10
PAIRS = ((0, 4), (1, 5), (2, 6), (3, 7))


class Board:
    def __init__(self, hal):
        self.hal = hal
        self.cfg = dict(CONFIG_DEFAULTS)
        self.rx = Decoder("pc_to_board")
        self.tx_seq = 0
        self.active = FAULTS["deadman"]  # motors held off until the first DRIVE
        self.ranges = [0] * 8
        self.slot = 0
        self.head_pos = 0  # 1e-3 cdeg
        self.head_target = 0
        self.head_rate_limit = 0
        self.head_rate = 0
        self.wheels = [0, 0]
        self.ticks = [0, 0]
        self.enc_seen = [0, 0]
        self.motors_on = False
        self.dropped_at_hb = 0
        now = hal.ticks_ms()
        self.slot_start = self.last_head = self.last_state = self.last_hb = now
        self.last_drive = now

    def elapsed(self, now, then):
        return self.hal.ticks_diff(now, then)

    def send(self, name, values=None):
        self.hal.uart_write(encode_frame(name, self.tx_seq, values))
        self.tx_seq = (self.tx_seq + 1) & 0xFF

    def raise_faults(self, bits):
        rising = bits & ~self.active
        self.active |= bits
        if rising:
            self.send("FAULT", {"raised": rising, "active": self.active,
                                "board_ms": self.hal.ticks_ms()})

    def start(self):
        cause = self.hal.reset_cause()
        self.set_wheels(0, 0)
        self.hal.servo_us(servo_us(0))
        self.send("HELLO", {"proto_version": PROTO_VERSION, "fw_major": FW_MAJOR,
                            "fw_minor": FW_MINOR, "board_kind": BOARD_KINDS["micropython"],
                            "reset_cause": cause, "board_ms": self.hal.ticks_ms()})
        if cause & RESETS["watchdog"]:
            self.raise_faults(FAULTS["watchdog_reset"])
        self.hal.wdt_start()
        self.hal.fire(PAIRS[self.slot])

    def step(self):
        """One pass of the main loop: commands in, then every due job."""
        self.hal.wdt_feed()
        data = self.hal.uart_read()
        if data:
            for msg in self.rx.feed(data):
                self.dispatch(msg)
        now = self.hal.ticks_ms()
        self.ranging(now)
        self.head(now)
        self.periodic(now)

    # ---- motors ----
    def set_wheels(self, left, right):
        self.count_ticks()
        # a DRIVE beyond the motors' top speed is held to it, and ODOM reports what was held
        top = self.cfg["max_wheel_mm_s"]
        self.wheels = [clamp_wheel(left, top), clamp_wheel(right, top)]
        for side in (0, 1):
            mm_s = self.wheels[side]
            self.hal.motor(side, wheel_duty(mm_s, self.cfg["max_wheel_mm_s"]), mm_s >= 0)

    def count_ticks(self):
        # Single-channel encoders: the sign is the direction being driven.
        for side in (0, 1):
            n = self.hal.encoder_count(side)
            delta = n - self.enc_seen[side]
            self.enc_seen[side] = n
            self.ticks[side] += delta if self.wheels[side] >= 0 else -delta

    def motors_off(self, fault):
        self.set_wheels(0, 0)
        self.motors_on = False
        self.raise_faults(fault)

    # ---- ranging ----
    def ranging(self, now):
        if self.elapsed(now, self.slot_start) < self.cfg["slot_ms"]:
            return
        for i in PAIRS[self.slot]:
            self.ranges[i] = echo_to_mm(self.hal.echo_us(i), self.cfg["max_range_mm"])
        self.slot += 1
        if self.slot == 4:
            self.slot = 0
            self.send("RANGES", {"ranges_mm": list(self.ranges), "board_ms": now})
        self.slot_start = now
        self.hal.fire(PAIRS[self.slot])

    # ---- head ----
    def head(self, now):
        dt = self.elapsed(now, self.last_head)
        if dt < HEAD_DT_MS:
            return
        self.last_head = now
        nxt = head_step(self.head_pos, self.head_target, self.head_rate_limit, dt)
        self.head_rate = trunc_div(nxt - self.head_pos, dt)
        self.head_pos = nxt
        self.hal.servo_us(servo_us(trunc_div(self.head_pos, 1000)))

    # ---- reports ----
    def periodic(self, now):
        if self.elapsed(now, self.last_state) >= self.cfg["state_ms"]:
            self.last_state = now
            self.send_state(now)
        if self.elapsed(now, self.last_hb) >= self.cfg["heartbeat_ms"]:
            self.last_hb = now
            self.send_heartbeat(now)
        if self.motors_on and deadman_expired(self.elapsed(now, self.last_drive),
                                              self.cfg["deadman_ms"]):
            self.motors_off(FAULTS["deadman"])

    def send_state(self, now):
        self.send("HEAD", {"angle_cdeg": trunc_div(self.head_pos, 1000),
                           "target_cdeg": self.head_target, "rate_cdeg_s": self.head_rate,
                           "board_ms": now})
        self.count_ticks()
        self.send("ODOM", {"left_ticks": self.ticks[0], "right_ticks": self.ticks[1],
                           "left_mm_s": self.wheels[0], "right_mm_s": self.wheels[1],
                           "board_ms": now})

    def send_heartbeat(self, now):
        dropped = self.rx.total_dropped() & 0xFFFF
        if dropped != self.dropped_at_hb:
            self.raise_faults(FAULTS["rx_errors"])
        else:
            self.active &= ~FAULTS["rx_errors"]
        self.dropped_at_hb = dropped
        self.send("HEARTBEAT", {"active": self.active, "rx_ok": self.rx.accepted & 0xFFFF,
                                "rx_dropped": dropped, "board_ms": now})

    # ---- commands ----
    def dispatch(self, msg):
        name, _seq, f = msg
        if name == "DRIVE":
            self.active &= ~(FAULTS["deadman"] | FAULTS["stop"])
            self.last_drive = self.hal.ticks_ms()
            self.motors_on = True
            self.set_wheels(f["left_mm_s"], f["right_mm_s"])
        elif name == "TURNTABLE":
            self.head_target, clipped = clip_head(f["target_cdeg"])
            self.head_rate_limit = f["rate_cdeg_s"]
            if clipped:
                self.raise_faults(FAULTS["head_limit"])
            else:
                self.active &= ~FAULTS["head_limit"]
        elif name == "CONFIG":
            for k, v in f.items():
                if v:
                    self.cfg[k] = v
        elif name == "STOP":
            self.motors_off(FAULTS["stop"])
