"""make flash-arduino / flash-micropython refuse a missing or absent port in one line (exit 2)
and give avrdude and mpremote a time limit."""

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
HEX = REPO / "build" / "arduino" / "mega" / "carmi_board.hex"
pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="no make")


def make(*args, env=None, timeout=60) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["make", "--no-print-directory", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **(env or {})},
    )


@pytest.mark.parametrize("goal", ["flash-arduino", "flash-micropython"])
@pytest.mark.parametrize("makefile", [(), ("-f", "firmware/firmware.mk")])
def test_an_absent_port_is_refused_in_one_line(goal, makefile, tmp_path):
    gone = tmp_path / "ttyACM9"
    done = make("-n", *makefile, goal, f"PORT={gone}")
    assert done.returncode == 2
    assert done.stdout == ""  # nothing was run, not even the venv or the build
    (line,) = done.stderr.strip().splitlines()
    assert line.endswith(
        f"firmware/port-check.mk:11: *** no serial port {gone}: plug the board in"
        " (deploy/udev/99-carmi-board.rules names it /dev/carmi-board) or give"
        " PORT=/dev/ttyACM0.  Stop."
    )


def test_an_empty_port_is_refused_in_one_line():
    done = make("-n", "flash-arduino", "PORT=")
    assert done.returncode == 2 and done.stdout == ""
    (line,) = done.stderr.strip().splitlines()
    assert "PORT is empty" in line and "make flash-arduino PORT=/dev/carmi-board" in line


@pytest.mark.skipif(os.path.exists("/dev/carmi-board"), reason="a board is plugged in")
def test_no_port_given_means_the_udev_name_and_it_is_not_there():
    done = make("-n", "flash-micropython")
    assert done.returncode == 2
    assert "no serial port /dev/carmi-board" in done.stderr


def test_avrdude_and_mpremote_run_under_a_time_limit(tmp_path):
    port = tmp_path / "ttyACM0"
    port.touch()
    done = make(
        "-n", "-f", "firmware/firmware.mk", "flash-arduino", "flash-micropython",
        f"PORT={port}", "-o", str(HEX), "-o", "mpy-check",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert f"timeout 120 avrdude -p atmega2560 -c wiring -P {port} " in done.stdout
    assert f"timeout 120 {REPO}/.venv/bin/mpremote connect {port} " in done.stdout


def test_a_hung_avrdude_is_ended_with_one_line(tmp_path):
    port = tmp_path / "ttyACM0"
    port.touch()
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    hung = bin_dir / "avrdude"
    hung.write_text("#!/bin/sh\nexec sleep 60\n")  # a port that answers nothing
    hung.chmod(0o755)
    started = time.monotonic()
    done = make(
        "-s", "-f", "firmware/firmware.mk", "flash-arduino", f"PORT={port}",
        "FLASH_TIMEOUT_S=1", "-o", str(HEX),
        env={"PATH": f"{bin_dir}:{os.environ['PATH']}"},
    )  # fmt: skip
    assert time.monotonic() - started < 30
    assert done.returncode == 2
    assert f"avrdude: no answer from {port} in 1 s" in done.stderr
