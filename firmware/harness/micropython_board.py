"""The MicroPython board (firmware/micropython/board.py) in lock-step under CPython.

Same driving interface as SimavrBoard, but the serial line is in memory:

    board = MicroPythonBoard()
    bridge = SerialBridge("mpy", open_serial=board.open_serial)
    board.set_ranges([1000] * 8); board.pulse_encoders(12, 10)
    state = board.step(100_000)    # {"t_us", "servo_us", "left_duty", "left_dir", ...}

board.py runs unchanged (the same file the MicroPython tests run under the real
interpreter); only its HAL is simulated: time advances 1 ms per main-loop pass, an echo
lasts 2 d / 343 m/s for the distance given, commands arrive at 115200 baud.
"""

from __future__ import annotations

import sys
from pathlib import Path

MPY_DIR = Path(__file__).resolve().parents[1] / "micropython"
LOOP_US = 1000
BYTE_US = 10 * 1_000_000 / 115200  # start + 8 data + stop bits


class LoopbackSerial:
    """The PC end of the in-memory line (the pyserial methods SerialBridge uses)."""

    def __init__(self):
        self.to_pc = bytearray()
        self.to_board = bytearray()
        self.timeout = 0
        self.is_open = True

    @property
    def in_waiting(self) -> int:
        return len(self.to_pc)

    def read(self, n: int = 1) -> bytes:
        out = bytes(self.to_pc[:n])
        del self.to_pc[:n]
        return out

    def write(self, data: bytes) -> int:
        self.to_board += data
        return len(data)

    def close(self) -> None:
        self.is_open = False


class SimHal:
    """The board's HAL over simulated time (the methods of firmware/micropython/hal.py)."""

    def __init__(self, line: LoopbackSerial, cause: int):
        self.t_us = 0
        self.line = line
        self.cause = cause
        self.dist_mm = [0] * 8
        self.width = [0] * 8
        self.servo = 0.0
        self.motors = [(0, True), (0, True)]
        self.enc = [0, 0]
        self.rx_credit_us = 0.0

    def ticks_ms(self) -> int:
        return self.t_us // 1000

    def ticks_diff(self, a: int, b: int) -> int:
        return a - b

    def fire(self, sensors) -> None:
        for i in sensors:
            self.width[i] = self.dist_mm[i] * 2000 // 343 if self.dist_mm[i] else 0

    def echo_us(self, i: int) -> int:
        return self.width[i]

    def servo_us(self, us: float) -> None:
        self.servo = us

    def motor(self, side: int, duty: int, forward: bool) -> None:
        self.motors[side] = (duty, forward)

    def encoder_count(self, side: int) -> int:
        return self.enc[side]

    def uart_read(self) -> bytes:
        # Only as many bytes as the baud rate lets through since the last pass.
        n = min(len(self.line.to_board), int(self.rx_credit_us / BYTE_US))
        self.rx_credit_us = 0.0 if n == len(self.line.to_board) else self.rx_credit_us - n * BYTE_US
        out = bytes(self.line.to_board[:n])
        del self.line.to_board[:n]
        return out

    def uart_write(self, data: bytes) -> None:
        self.line.to_pc += data

    def reset_cause(self) -> int:
        return self.cause

    def wdt_start(self) -> None:
        pass

    def wdt_feed(self) -> None:
        pass


def _board_module():
    if str(MPY_DIR) not in sys.path:
        sys.path.insert(0, str(MPY_DIR))
    import board  # noqa: PLC0415 - the firmware's own module, found on its own path

    return board


class MicroPythonBoard:
    def __init__(self):
        self.serial = LoopbackSerial()
        self._dist = [0] * 8
        self._start(cause=1)

    def _start(self, cause: int) -> None:
        self.hal = SimHal(self.serial, cause)
        self.hal.dist_mm = list(self._dist)
        self.board = _board_module().Board(self.hal)
        self.board.start()

    def open_serial(self, port: str, baud: int) -> LoopbackSerial:
        return self.serial

    def set_ranges(self, mm: list[int]) -> None:
        self._dist = [int(d) for d in mm]
        self.hal.dist_mm = list(self._dist)

    def pulse_encoders(self, left: int, right: int) -> None:
        self.hal.enc[0] += int(left)
        self.hal.enc[1] += int(right)

    def step(self, us: float) -> dict:
        end = self.hal.t_us + int(us)
        while self.hal.t_us < end:
            self.hal.t_us += LOOP_US
            self.hal.rx_credit_us += LOOP_US
            self.board.step()
        (ld, lf), (rd, rf) = self.hal.motors
        return {
            "t_us": self.hal.t_us,
            "servo_us": self.hal.servo,
            "left_duty": ld,
            "left_dir": int(lf),
            "right_duty": rd,
            "right_dir": int(rf),
        }

    def reset(self) -> None:
        """As the reset button: the board starts again (clock from 0) and says HELLO."""
        self._start(cause=2)

    def close(self) -> None:
        self.serial.close()
