"""The MicroPython board (firmware/micropython/board.py) in lock-step, serial in memory.

Same driving interface as SimavrBoard, two engines:

    board = MicroPythonBoard()        # board.py under CPython (fast)
    board = NodeMicroPythonBoard()    # board.py under the real MicroPython (WebAssembly, node)
    bridge = SerialBridge("mpy", open_serial=board.open_serial)
    board.set_ranges([1000] * 8); board.pulse_encoders(12, 10)
    state = board.step(100_000)       # {"t_us", "servo_us", "left_duty", "left_dir", ...}
    board.reset(); board.close()

Only the HAL is simulated (firmware/micropython/test/sim_hal.py): time advances 1 ms per
main-loop pass, an echo lasts 2 d / 343 m/s, commands arrive at 115200 baud. Bytes the PC
writes before a step enter the board at that step's start.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from lineproc import LineProcess

MPY_DIR = Path(__file__).resolve().parents[1] / "micropython"
SERVER = MPY_DIR / "test" / "board_server.mjs"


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


def _firmware_modules():
    for d in (MPY_DIR, MPY_DIR / "test"):
        if str(d) not in sys.path:
            sys.path.insert(0, str(d))
    import board  # noqa: PLC0415 - the firmware's own modules, on their own path
    import sim_hal  # noqa: PLC0415

    return board, sim_hal


class MicroPythonBoard:
    """board.py under CPython."""

    def __init__(self):
        board, sim_hal = _firmware_modules()
        self.sim = sim_hal.SimBoard(board)
        self.serial = LoopbackSerial()

    def open_serial(self, port: str, baud: int) -> LoopbackSerial:
        return self.serial

    def set_ranges(self, mm: list[int]) -> None:
        self.sim.set_ranges(mm)

    def pulse_encoders(self, left: int, right: int) -> None:
        self.sim.pulse_encoders(left, right)

    def step(self, us: float) -> dict:
        self.sim.line.to_board += self.serial.to_board
        self.serial.to_board.clear()
        state = self.sim.step(us)
        self.serial.to_pc += self.sim.line.to_pc
        self.sim.line.to_pc = bytearray()
        return state

    def reset(self) -> None:
        self.sim.reset()

    def close(self) -> None:
        self.serial.close()


class NodeMicroPythonBoard(LineProcess, MicroPythonBoard):
    """board.py under the real MicroPython interpreter (needs node and the npm package in
    firmware/micropython/test/node_modules: `make -f firmware/firmware.mk mpy-test`)."""

    who = "board_server.mjs"
    quit_s = 5.0

    def __init__(self, timeout_s: float = 20.0):
        self.serial = LoopbackSerial()
        self.timeout_s = timeout_s
        self.proc = subprocess.Popen(
            ["node", str(SERVER)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            bufsize=1,
        )
        if self._line() != "READY":
            raise RuntimeError("board_server.mjs did not start")

    def set_ranges(self, mm: list[int]) -> None:
        self._send("R " + " ".join(str(int(d)) for d in mm))

    def pulse_encoders(self, left: int, right: int) -> None:
        self._send(f"E {int(left)} {int(right)}")

    def step(self, us: float) -> dict:
        if self.serial.to_board:
            self._send("W " + bytes(self.serial.to_board).hex())
            self.serial.to_board.clear()
        self._send(f"S {us:.0f}")
        while True:
            kind, _, rest = self._line().partition(" ")
            if kind == "U":
                self.serial.to_pc += bytes.fromhex(rest)
            elif kind == "OK":
                return {
                    k: float(v) if "." in v else int(v)
                    for k, v in (w.split("=") for w in rest.split())
                }
            elif kind in ("CRASHED", "ERR"):
                raise RuntimeError(rest)

    def reset(self) -> None:
        self._send("X")
        while self._line() != "RESET":
            pass

    def close(self) -> None:
        self.serial.close()
        self.stop_process()
