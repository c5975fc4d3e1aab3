# The board's HAL over simulated time, for lock-step runs (MicroPython and CPython).
# Time advances only in step(); an echo lasts 2 d / 343 m/s; commands arrive at 115200 baud.
BYTE_US = 10 * 1000000 / 115200  # start + 8 data + stop bits
LOOP_US = 1000  # one main-loop pass of the board per simulated millisecond


class Line:
    """Both directions of the serial line, in memory."""

    def __init__(self):
        self.to_pc = bytearray()
        self.to_board = bytearray()


class SimHal:
    def __init__(self, line, cause):
        self.t_us = 0
        self.line = line
        self.cause = cause
        self.dist_mm = [0] * 8
        self.width = [0] * 8
        self.servo = 0.0
        self.motors = [(0, True), (0, True)]
        self.enc = [0, 0]
        self.rx_credit_us = 0.0

    def ticks_ms(self):
        return self.t_us // 1000

    def ticks_diff(self, a, b):
        return a - b

    def fire(self, sensors):
        for i in sensors:
            d = self.dist_mm[i]
            self.width[i] = d * 2000 // 343 if d else 0

    def echo_us(self, i):
        return self.width[i]

    def servo_us(self, us):
        self.servo = us

    def motor(self, side, duty, forward):
        self.motors[side] = (duty, forward)

    def encoder_count(self, side):
        return self.enc[side]

    def uart_read(self):
        # only as many bytes as the baud rate lets through since the last pass
        pending = self.line.to_board
        n = min(len(pending), int(self.rx_credit_us / BYTE_US))
        self.rx_credit_us = 0.0 if n == len(pending) else self.rx_credit_us - n * BYTE_US
        out = bytes(pending[:n])
        self.line.to_board = pending[n:]
        return out

    def uart_write(self, data):
        self.line.to_pc += data

    def reset_cause(self):
        return self.cause

    def wdt_start(self):
        pass

    def wdt_feed(self):
        pass


class SimBoard:
    """board.Board on a SimHal: set_ranges, pulse_encoders, step(us) -> pins, reset."""

    def __init__(self, board_module):
        self.mod = board_module
        self.line = Line()
        self.dist = [0] * 8
        self.start(1)

    def start(self, cause):
        self.hal = SimHal(self.line, cause)
        self.hal.dist_mm = list(self.dist)
        self.board = self.mod.Board(self.hal)
        self.board.start()

    def set_ranges(self, mm):
        self.dist = [int(d) for d in mm]
        self.hal.dist_mm = list(self.dist)

    def pulse_encoders(self, left, right):
        self.hal.enc[0] += int(left)
        self.hal.enc[1] += int(right)

    def step(self, us):
        end = self.hal.t_us + int(us)
        while self.hal.t_us < end:
            self.hal.t_us += LOOP_US
            self.hal.rx_credit_us += LOOP_US
            self.board.step()
        m = self.hal.motors
        return {"t_us": self.hal.t_us, "servo_us": self.hal.servo, "left_duty": m[0][0],
                "left_dir": int(m[0][1]), "right_duty": m[1][0], "right_dir": int(m[1][1])}

    def reset(self):
        self.start(2)  # external reset: the board says HELLO again, clock from 0
