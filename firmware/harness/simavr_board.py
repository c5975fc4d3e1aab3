"""Drive build/carmi_harness (the emulated sensor board) from Python.

    board = SimavrBoard(elf, harness)        # starts it in lock-step; board.pty is the port
    board.set_ranges([1000] * 8)              # echo distances, mm (0 = no echo)
    board.pulse_encoders(12, 10)              # wheel encoder ticks to come
    state = board.step(100_000)               # run 100 ms of MCU time -> pin state dict
    board.reset(); board.close()

step() returns {"t_us", "servo_us", "left_duty", "left_dir", "right_duty", "right_dir"}
and board.events collects the harness's SERVO/MOTOR lines as (kind, dict).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from lineproc import LineProcess

ROOT = Path(__file__).resolve().parents[2]
HARNESS = ROOT / "build" / "carmi_harness"
ELF = ROOT / "build" / "arduino" / "simavr" / "carmi_board.elf"


def parse_fields(words: list[str]) -> dict:
    out = {}
    for w in words:
        k, _, v = w.partition("=")
        out[k] = float(v) if "." in v else int(v)
    return out


class SimavrBoard(LineProcess):
    who = "harness"

    def __init__(
        self,
        elf: Path = ELF,
        harness: Path = HARNESS,
        lockstep: bool = True,
        timeout_s: float = 10.0,
    ):
        args = [str(harness)] + (["--lockstep"] if lockstep else []) + [str(elf)]
        self.proc = subprocess.Popen(
            args,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            bufsize=1,
        )
        self.timeout_s = timeout_s
        self.events: list[tuple[str, dict]] = []
        self.pty = ""
        while not self.pty:
            line = self._line()
            if line.startswith("PTY "):
                self.pty = line.split()[1]

    def set_ranges(self, mm: list[int]) -> None:
        self._send("R " + " ".join(str(int(d)) for d in mm))

    def pulse_encoders(self, left: int, right: int) -> None:
        """Queue wheel encoder pulses (one per tick, 100 us each) from the next step on."""
        self._send(f"E {int(left)} {int(right)}")

    def step(self, us: float) -> dict:
        self._send(f"S {us:.0f}")
        while True:
            line = self._line()
            kind, *rest = line.split()
            if kind == "OK":
                return parse_fields(rest)
            if kind == "MOTOR":
                self.events.append((f"MOTOR_{rest[0]}", parse_fields(rest[1:])))
            elif kind == "SERVO":
                self.events.append(("SERVO", parse_fields(rest)))
            elif kind in ("CRASHED", "ERR"):
                raise RuntimeError(line)

    def reset(self) -> None:
        self._send("X")
        while not self._line().startswith("RESET"):
            pass

    def close(self) -> None:
        self.stop_process()
