"""`carmi calibrate` recovers the referee's IR camera mounting and the locker is right with it."""

import json
import math
import subprocess
import sys

from services.referee.profile import load_profile


def test_calibrate_recovers_the_mounting_and_the_locker_locks_her(tmp_path):
    out = tmp_path / "cal.json"
    cmd = [sys.executable, "-m", "services.cli", "calibrate", "--out", str(out), "--check"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(done.stdout)
    assert json.loads(out.read_text())["scale"] == report["scale"]
    ir, depth = load_profile()["ir"], load_profile()["depth"]
    # the IR camera is turned yaw_deg left, and sits offset_left_m to the side: at 2.5 m
    # (the centre pose) the parallax takes atan(offset / 2.5) off the turn
    expected_yaw = ir["yaw_deg"] + math.degrees(math.atan(ir["offset_left_m"] / 2.5))
    assert abs(report["ir_yaw_deg"] - expected_yaw) < 0.3
    focal_ratio = (depth["width_px"] / 2 / math.tan(math.radians(depth["hfov_deg"] / 2))) / (
        ir["width_px"] / 2 / math.tan(math.radians(ir["hfov_deg"] / 2))
    )
    assert abs(report["scale"][0] - focal_ratio) / focal_ratio < 0.05
    after = report["locks_calibrated"]
    assert after["frames"] > 200 and after["correct"] == after["frames"]
    assert after["median_distance_px"] < report["locks_default"]["median_distance_px"]
