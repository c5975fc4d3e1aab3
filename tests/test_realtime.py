"""Real time: the referee on the wall clock against the robot's stack (router, ACL, the
units' commands), supervision of the service processes, and one chaos pair.

Every run here keeps the normal scheduler (`--sched other`), as the other tests do.
"""

import json
import os
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from services.common.supervise import (
    FIRST_BACKOFF_S,
    MAX_BACKOFF_S,
    STEADY_S,
    Supervisor,
    next_backoff,
)
from services.ops import systemd
from services.ops.stack import RobotStack
from services.referee.realtime import SensorClock

REPO = Path(__file__).resolve().parents[1]
EMPTY = str(REPO / "services" / "referee" / "scenarios" / "empty.toml")
CLI = [sys.executable, "-m", "services.cli"]


# ---------------------------------------------------------------- pure parts


def test_backoff_doubles_to_its_cap_and_resets_after_a_steady_run():
    assert next_backoff(None, 0.0) == FIRST_BACKOFF_S
    assert next_backoff(0.1, 1.0) == 0.2
    assert next_backoff(0.2, 1.0) == 0.4
    assert next_backoff(4.0, 1.0) == MAX_BACKOFF_S
    assert next_backoff(MAX_BACKOFF_S, 1.0) == MAX_BACKOFF_S
    assert next_backoff(MAX_BACKOFF_S, STEADY_S) == FIRST_BACKOFF_S


def test_a_frame_more_than_a_period_late_counts_and_missed_slots_are_skipped():
    clock = SensorClock("ir", 0.1)
    clock.fired(0.05)  # due 0.0, half a period late: on time
    assert (clock.late, clock.due_s) == (0, 0.1)
    clock.fired(0.25)  # due 0.1, 0.15 late: late
    assert clock.late == 1
    clock.fired(0.75)  # due 0.2: late, and the slots 0.3 .. 0.6 (a period behind) are gone
    assert clock.late == 1 + 1 + 4
    assert clock.due_s == pytest.approx(0.7)


def test_the_stack_starts_the_services_with_their_units_exec_start():
    stack = RobotStack.__new__(RobotStack)  # the argv alone, nothing started
    stack.config_dir, stack.robot, stack.log_level = Path("/c"), "r2", None
    stack.sched = "fifo:10"
    argv = stack.service_argv("ultrasonic")
    unit = systemd.exec_argv("ultrasonic", sys.executable, "/c", "r2")
    assert argv[: len(unit) - 2] == [a for a in unit if a not in ("--port", "/dev/carmi-board")]
    assert "--realtime" in argv and argv[argv.index("--sched") + 1] == "fifo:10"
    assert argv[-2:] == ["--parent-pid", str(os.getpid())]


def test_without_a_sched_each_process_gets_its_units_tier():
    stack = RobotStack.__new__(RobotStack)
    stack.config_dir, stack.robot, stack.log_level, stack.sched = Path("/c"), "r2", None, None
    stack.endpoint = "tcp/127.0.0.1:7447"
    got = {}
    for name in ("statemachine", "mapper", "preview", "kinect"):
        argv = stack.service_argv(name)
        got[name] = argv[argv.index("--sched") + 1]
    assert got == {
        "statemachine": "fifo:15",
        "mapper": "fifo:5",
        "preview": "other",
        "kinect": "fifo:10",
    }
    router = stack.router_argv()
    assert router[router.index("--sched") + 1] == "fifo:20"
    stack.sched = "other"  # an explicit one is for every process, the router too
    router = stack.router_argv()
    assert router[router.index("--sched") + 1] == "other"


# ---------------------------------------------------------------- supervision


def test_supervisor_restarts_a_killed_child_and_leaves_a_clean_exit_down():
    events = []
    sup = Supervisor(lambda what, name, extra: events.append((what, name, extra)))
    sleeper = [sys.executable, "-c", "import time; time.sleep(60)"]
    try:
        first = sup.add("sleeper", sleeper).proc.pid
        sup.add("quitter", [sys.executable, "-c", "pass"])
        os.kill(first, signal.SIGKILL)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and (
            sup.children["sleeper"].restarts == 0 or not sup.children["quitter"].exits
        ):
            time.sleep(0.02)
        second = sup.pid("sleeper")
        assert second is not None and second != first
        assert ("exit", "quitter", {"status": 0}) in events
        assert sup.pid("quitter") is None and sup.children["quitter"].restarts == 0
        exits = [e for e in events if e[:2] == ("exit", "sleeper")]
        assert exits[0][2] == {"status": -signal.SIGKILL, "restart_in_s": FIRST_BACKOFF_S}
    finally:
        codes = sup.stop()
    assert codes["sleeper"] == -signal.SIGTERM
    with pytest.raises(ProcessLookupError):
        os.kill(second, 0)


def read_until(stream, pattern: str, timeout_s: float) -> re.Match:
    """Lines of `stream` until one matches `pattern` (AssertionError on timeout)."""
    deadline = time.monotonic() + timeout_s
    seen = []
    while time.monotonic() < deadline:
        ready, _, _ = select.select([stream], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            break
        line = stream.readline()
        if not line:
            break
        seen.append(line)
        if m := re.search(pattern, line):
            return m
    raise AssertionError(f"no line matching {pattern!r} in:\n{''.join(seen[-30:])}")


def test_up_processes_realtime_restarts_a_killed_service_and_stops_cleanly():
    up = subprocess.Popen(
        [*CLI, "up", "--processes", "--realtime", "--sched", "other", "--log-level", "INFO"],
        cwd=REPO,
        stderr=subprocess.PIPE,
        text=True,
    )
    pids = []
    try:
        first = int(read_until(up.stderr, r"statemachine started \(pid (\d+)\)", 60).group(1))
        read_until(up.stderr, r"carmi up: router on tcp/127\.0\.0\.1:\d+", 60)
        read_until(up.stderr, r"statemachine: up", 60)
        os.kill(first, signal.SIGKILL)
        read_until(up.stderr, r"statemachine failed \(signal SIGKILL\).*restart in 0\.1 s", 30)
        second = int(read_until(up.stderr, r"statemachine started \(pid (\d+)\)", 30).group(1))
        read_until(up.stderr, r"statemachine: up", 60)
        pids = [first, second]
        os.kill(second, 0)  # the new one runs
    finally:
        up.send_signal(signal.SIGTERM)
        code = up.wait(30)
        up.stderr.close()
    assert code == 0
    for pid in pids[1:]:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)  # no orphan left behind


# ---------------------------------------------------------------- the real-time loop


def test_realtime_run_succeeds_and_reports_latency(tmp_path):
    out = tmp_path / "r.json"
    cmd = [*CLI, "referee", "run", EMPTY, "--realtime", "--trials", "1", "--no-alternate"]
    cmd += ["--sched", "other", "--json", str(out)]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    trial = json.loads(out.read_text())["scenarios"][0]["trials"][0]
    assert trial["outcome"] == "success" and trial["collisions"] == 0
    assert (
        trial["latency_ms"]["p50"] > 0 and trial["latency_ms"]["p99"] >= trial["latency_ms"]["p50"]
    )
    assert isinstance(trial["stale_stops"], int) and isinstance(trial["late_frames"], int)
    assert trial["lock"]["frames"] > 100  # records at the depth rate, not the control tick


def test_chaos_kill_of_the_statemachine_stops_the_base_and_it_comes_back(tmp_path):
    out = tmp_path / "c.json"
    cmd = [*CLI, "chaos", EMPTY, "--fault", "kill", "--service", "statemachine", "--at", "2"]
    cmd += ["--sched", "other", "--json", str(out)]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    pair = json.loads(out.read_text())
    assert pair["fired_t"] is not None and pair["speed_at_fault_mps"] > 0.05  # it was driving
    assert pair["rest_s"] is not None  # the deadman stopped the base
    assert pair["back_s"] is not None and pair["resume_s"] is not None
    assert pair["restarts"] == {"statemachine": 1}
    assert pair["outcome"] == "success" and pair["collisions"] == 0
    assert pair["result"]["stale_stops"] >= 1


def gone(pid: int) -> bool:
    """The process has exited (a zombie waiting for its reaper counts as exited)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return True
    return "\nState:\tZ" in status


def test_a_killed_launcher_leaves_no_orphans():
    up = subprocess.Popen(
        [*CLI, "up", "--processes", "--realtime", "--sched", "other", "--log-level", "INFO"],
        cwd=REPO,
        stderr=subprocess.PIPE,
        text=True,
    )
    pids = []
    try:
        for _ in range(7):  # the router and six services
            pids.append(int(read_until(up.stderr, r"started \(pid (\d+)\)", 60).group(1)))
        read_until(up.stderr, r"carmi up: router on", 60)
    finally:
        up.kill()  # no SIGTERM: the launcher cannot stop its children
        up.wait(10)
        up.stderr.close()
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and not all(gone(p) for p in pids):
        time.sleep(0.1)
    assert [p for p in pids if not gone(p)] == []


def test_chaos_counts_the_drive_path_apart_from_side_channels():
    from services.tools.chaos import drive_upstream, summarize

    upstream = drive_upstream()
    # the state machine and all it reads, transitively; the referee and the preview not
    assert {
        "statemachine",
        "locker",
        "airmt",
        "ultrasonic",
        "mapper",
        "decider",
        "kinect",
    } <= upstream
    assert {"ircam", "depthcam"} <= upstream  # on the robot they feed the chain
    assert "preview" not in upstream and "referee" not in upstream

    def pair(service, rest_s, control):
        return {
            "fault": "kill",
            "service": service,
            "fired_t": 4.0,
            "rest_s": rest_s,
            "outcome": "success",
            "collisions": 0,
            "back_s": 0.4,
            "resume_s": 0.4,
            "control_path": control,
        }

    got = summarize(
        [pair("airmt", 0.25, True), pair("preview", 5.6, False), pair("locker", 0.4, True)]
    )
    assert (got["rest_within_limit"], got["control_pairs"], got["control_rest_within_limit"]) == (
        1,
        2,
        1,
    )
