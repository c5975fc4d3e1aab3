"""The firmware's C++ protocol and board logic, compiled for the host and run on the vectors."""

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MK = ["make", "-s", "-f", str(ROOT / "firmware" / "firmware.mk")]


def test_generated_tables_match_schema():
    # carmi_proto_gen.h and proto_spec.py must be what the schema gives today.
    r = subprocess.run(
        [str(ROOT / ".venv/bin/python"), str(ROOT / "firmware/tools/gen_proto.py"), "--check"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.skipif(
    shutil.which("g++") is None or shutil.which("make") is None, reason="no g++/make"
)
def test_host_vectors_and_board_logic():
    r = subprocess.run(MK + ["host-test"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "0 failed" in r.stdout
    # 14 frames + 14 streams were checked, not an empty run
    assert "14 frame vectors, 14 stream vectors" in r.stdout


@pytest.mark.skipif(shutil.which("g++") is None, reason="no g++")
def test_host_test_fails_on_a_wrong_vector(tmp_path):
    # The C++ checks can fail: a vectors header with one wrong byte must be refused.
    gen = tmp_path / "vectors_gen.h"
    subprocess.run(
        [
            str(ROOT / ".venv/bin/python"),
            str(ROOT / "firmware/tools/gen_proto.py"),
            "--host-vectors",
            str(gen),
        ],
        check=True,
    )
    text = gen.read_text()
    gen.write_text(
        text.replace(
            "static const uint8_t wire[] = {5, 2, 7,", "static const uint8_t wire[] = {5, 2, 8,", 1
        )
    )
    assert gen.read_text() != text
    exe = tmp_path / "t"
    subprocess.run(
        [
            "g++",
            "-std=c++11",
            f"-I{ROOT}/firmware/arduino",
            f"-I{tmp_path}",
            str(ROOT / "firmware/host/test_vectors.cpp"),
            str(ROOT / "firmware/arduino/carmi_proto.cpp"),
            "-o",
            str(exe),
        ],
        check=True,
    )
    r = subprocess.run([str(exe)], capture_output=True, text=True)
    assert r.returncode == 1 and "FAIL" in r.stderr
