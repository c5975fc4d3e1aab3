"""Speed of the emulated board: MCU time per wall time, lock-step and free-running.

Run after `make -f firmware/firmware.mk build harness`:
    .venv/bin/python firmware/tools/bench_harness.py
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "firmware" / "harness")]

from simavr_board import ELF, HARNESS, SimavrBoard  # noqa: E402

from services.ultrasonic.serial_bridge import SerialBridge  # noqa: E402


def lockstep(ticks: int = 50) -> tuple[float, float]:
    board = SimavrBoard()
    bridge = SerialBridge(board.pty)
    bridge.open()
    board.set_ranges([1000] * 8)
    t = time.perf_counter()
    for _ in range(ticks):  # referee-like: 100 ms steps, frames read after each
        board.step(100_000)
        while bridge.poll(0.005):
            pass
    ticked = time.perf_counter() - t
    t = time.perf_counter()
    board.step(5_000_000)
    single = time.perf_counter() - t
    bridge.close()
    board.close()
    return ticks * 0.1 / ticked, 5.0 / single


def free_running(wall_s: float = 2.0) -> float:
    proc = subprocess.Popen(
        [str(HARNESS), "--fast", str(ELF)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    line = ""
    while not line.startswith("PTY "):
        line = proc.stdout.readline()
    bridge = SerialBridge(line.split()[1])
    bridge.open()
    t = time.perf_counter()
    while time.perf_counter() - t < wall_s:
        bridge.poll(0.05)
    board_ms = bridge.latest["HEAD"].fields["board_ms"]
    proc.stdin.write("Q\n")
    proc.stdin.flush()
    proc.wait(timeout=5)
    proc.stdin.close()
    proc.stdout.close()
    bridge.close()
    return board_ms / 1000.0 / wall_s


def main() -> None:
    ticked, single = lockstep()
    print(f"lock-step, 100 ms steps with bridge polling: {ticked:.1f}x real time")
    print(f"lock-step, one 5 s step: {single:.1f}x real time")
    print(f"free-running --fast with bridge polling: {free_running():.1f}x real time")


if __name__ == "__main__":
    main()
