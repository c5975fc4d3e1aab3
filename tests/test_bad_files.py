"""A file handed over that is not UTF-8 text, or not what it claims, is refused in one line
naming the file, exit status 2 (through the command line, as a user meets it)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BINARY = bytes(range(256)) * 8  # 0x80 at offset 128: not UTF-8


def run(*argv):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [sys.executable, *argv], cwd=REPO, env=env, capture_output=True, text=True, timeout=60
    )


def one_line(proc, path: Path, words: str):
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and str(path) in lines[0] and words in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (BINARY, "not UTF-8 text (byte 0x80 at offset 128)"),
        (b'name = "x"\n\0\n', "not text (a NUL byte at offset 11)"),
        (b"\x89PNG\r\n\x1a\n", "not UTF-8 text"),
        (b'{"name": "json"}\n', "<toml>"),  # a JSON file named .toml: not TOML
    ],
)
def test_a_scenario_that_is_not_a_scenario_file(tmp_path, content, words):
    path = tmp_path / "scenario.toml"
    path.write_bytes(content)
    one_line(run("-m", "services.cli", "referee", "run", str(path)), path, words)


def test_a_scenario_folder_with_one_binary_file(tmp_path):
    (tmp_path / "a.toml").write_bytes(BINARY)
    proc = run("-m", "services.cli", "referee", "suite", str(tmp_path))
    one_line(proc, tmp_path / "a.toml", "not UTF-8 text")


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (BINARY, "not UTF-8 text"),
        (b"[params\nstop_m = 1\n", "not TOML"),
        (b'[params]\nstop_m = "near"\n', "params.stop_m: expected a number, got a str"),
        (b"[params]\nstop_m = nan\n", "params.stop_m: nan is not finite"),
        (b"[params]\nstop_m = true\n", "params.stop_m: expected a number, got a boolean"),
    ],
)
def test_a_service_config_that_is_not_a_config(tmp_path, content, words):
    path = tmp_path / "statemachine.toml"
    path.write_bytes(content)
    proc = run("-m", "services.statemachine", "--config", str(path), "--max-ticks", "1")
    one_line(proc, path, words)


def test_the_board_service_config_too(tmp_path):
    path = tmp_path / "ultrasonic.toml"
    path.write_bytes(BINARY)
    proc = run("-m", "services.ultrasonic", "--config", str(path), "--max-ticks", "1")
    one_line(proc, path, "not UTF-8 text")


def test_a_calibration_that_is_not_json(tmp_path):
    from services.common.files import FileRefused
    from services.locker.calibration import load_calibration

    path = tmp_path / "calibration.json"
    for content in (BINARY, b"not json", b"[1, 2]"):
        path.write_bytes(content)
        with pytest.raises(FileRefused, match=str(path)):
            load_calibration(path)
