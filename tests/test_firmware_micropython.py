"""The MicroPython firmware: mpy-cross compiles every file; its protocol and board tests
pass under the real MicroPython interpreter (WebAssembly, in Node.js) and under CPython."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MPY = ROOT / "firmware" / "micropython"
TESTS = MPY / "test"
MPY_CROSS = Path(sys.executable).parent / "mpy-cross"
SOURCES = sorted(MPY.glob("*.py")) + sorted(TESTS.glob("*.py"))
NODE_PKG = TESTS / "node_modules" / "@micropython" / "micropython-webassembly-pyscript"


@pytest.mark.skipif(not MPY_CROSS.exists(), reason="mpy-cross not in the venv")
@pytest.mark.parametrize("src", SOURCES, ids=lambda p: str(p.relative_to(MPY)))
def test_mpy_cross_compiles(src, tmp_path):
    r = subprocess.run(
        [str(MPY_CROSS), "-o", str(tmp_path / "out.mpy"), str(src)], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out.mpy").stat().st_size > 0


@pytest.mark.skipif(not MPY_CROSS.exists(), reason="mpy-cross not in the venv")
def test_mpy_cross_refuses_cpython_only_syntax(tmp_path):
    # The check above can fail: positional-only parameters are CPython-only syntax.
    bad = tmp_path / "bad.py"
    bad.write_text("def f(a, /, b):\n    return a\n")
    r = subprocess.run(
        [str(MPY_CROSS), "-o", str(tmp_path / "bad.mpy"), str(bad)], capture_output=True
    )
    assert r.returncode != 0


def test_board_tests_under_cpython():
    env = dict(os.environ, PYTHONPATH=f"{MPY}{os.pathsep}{TESTS}")
    code = (
        "import runner, test_proto, test_board\n"
        f"test_proto.VECTORS_PATH = {str(ROOT / 'schemas' / 'serial_vectors.json')!r}\n"
        "raise SystemExit(runner.run([test_proto, test_board]))\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "15 passed, 0 failed" in r.stdout


def _node_ready() -> str | None:
    if shutil.which("node") is None:
        return "node not installed"
    if not NODE_PKG.exists():
        if shutil.which("npm") is None:
            return "npm not installed"
        r = subprocess.run(
            ["npm", "install", "--no-audit", "--no-fund"],
            cwd=TESTS,
            capture_output=True,
            timeout=180,
        )
        if r.returncode != 0 or not NODE_PKG.exists():
            return "npm could not install @micropython/micropython-webassembly-pyscript"
    return None


def test_board_tests_under_micropython():
    why = _node_ready()
    if why:
        pytest.skip(why)
    r = subprocess.run(
        ["node", str(TESTS / "run_tests.mjs")], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "MicroPython v1." in r.stdout  # the real interpreter, not CPython
    assert "15 passed, 0 failed" in r.stdout


def _mpy_board(engine):
    sys.path.insert(0, str(ROOT / "firmware" / "harness"))
    import micropython_board as mb

    if engine == "node":
        why = _node_ready()
        if why:
            pytest.skip(why)
        return mb.NodeMicroPythonBoard()
    return mb.MicroPythonBoard()


def _drain(bridge):
    out = []
    while got := bridge.poll(0.0):
        out += got
    return out


@pytest.mark.parametrize("engine", ["cpython", "node"])
def test_lockstep_micropython_board_with_bridge(engine):
    from services.ultrasonic import protocol as p
    from services.ultrasonic.serial_bridge import SerialBridge

    board = _mpy_board(engine)
    try:
        bridge = SerialBridge("mpy", open_serial=board.open_serial)
        _lockstep_scenario(board, bridge, p)
    finally:
        board.close()


def _lockstep_scenario(board, bridge, p):
    dist = [1000, 0, 250, 3999, 500, 1500, 3000, 100]
    board.set_ranges(dist)  # pair 0+4 was fired at start: the 2nd ring cycle has them all
    board.step(200_000)
    msgs = _drain(bridge)
    assert msgs[0].name == "HELLO" and msgs[0].fields["board_kind"] == 2
    got = bridge.ranges_body()["ranges_mm"]
    assert all(abs(g - w) <= 1 for g, w in zip(got, dist, strict=True))
    bridge.send_wheels(500, 500)
    state = board.step(100_000)
    assert state["left_duty"] == 127 and state["left_dir"] == 1
    state = board.step(200_000)  # 300 ms after the DRIVE: deadman
    assert state["left_duty"] == 0
    faults = [m for m in _drain(bridge) if m.name == "FAULT"]
    assert faults and faults[0].fields["raised"] == p.FAULT_BITS["deadman"]
    bridge.send_turntable(0.7853981633974483, 3.0)
    state = board.step(500_000)
    assert abs(state["servo_us"] - (1500 + 4500 * 1000 / 17000)) < 1e-6
    board.reset()
    board.step(20_000)
    _drain(bridge)
    assert bridge.resets == 1 and bridge.ranges_body() is None
    board.step(100_000)
    _drain(bridge)
    assert bridge.ranges_valid
