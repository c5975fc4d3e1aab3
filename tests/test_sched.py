"""`--sched`: a service process runs under the CPU scheduling it is told, or says why not."""

import os
import shutil
import subprocess
import sys

import pytest

from services.common import bus
from services.common.launch import free_ports, mesh_endpoints, service_parser, stop_processes
from services.common.sched import Sched, apply_sched, current_sched, parse_sched
from services.referee.local import wait_alive

SETPRIV = shutil.which("setpriv")


def rt_permitted() -> bool:
    """Whether this machine lets a process of ours take SCHED_FIFO (a throwaway one tries)."""
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


@pytest.mark.parametrize(
    "text, expected",
    [
        ("other", Sched("other")),
        ("fifo:10", Sched("fifo", 10)),
        ("RR:99", Sched("rr", 99)),
        (" fifo:1 ", Sched("fifo", 1)),
    ],
)
def test_policies_parse(text, expected):
    assert parse_sched(text) == expected
    assert parse_sched(str(expected)) == expected  # str() is what the launcher passes on


@pytest.mark.parametrize(
    "text, fault",
    [
        ("fifo", "priority 1-99"),
        ("fifo:0", "priority 1-99"),
        ("rr:100", "priority 1-99"),
        ("fifo:x", "priority 1-99"),
        ("other:5", "no priority"),
        ("deadline:5", "policy must be one of"),
    ],
)
def test_bad_policies_are_refused_naming_the_fault(text, fault):
    with pytest.raises(ValueError, match=fault):
        parse_sched(text)


def test_the_service_command_line_refuses_a_bad_policy(capsys):
    with pytest.raises(SystemExit):
        service_parser("decider").parse_args(["--sched", "fifo:0"])
    assert "priority 1-99" in capsys.readouterr().err


def test_a_refused_policy_is_one_warning_and_false(monkeypatch, caplog):
    def refuse(pid, policy, param):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    assert apply_sched(Sched("fifo", 10)) is False
    warnings = [r for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 1 and "fifo:10 refused" in warnings[0].getMessage()


def thread_policies(pid: int) -> dict[str, tuple[int, int]]:
    """Every thread of a process: name -> (policy, real-time priority), from /proc."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/stat") as f:
            stat = f.read()
        fields = stat[stat.rindex(")") + 2 :].split()  # fields from the 3rd (state) on
        out[f"{stat[stat.index('(') + 1 : stat.rindex(')')]}/{tid}"] = (
            int(fields[38]),
            int(fields[37]),
        )
    return out


def start_decider(sched: str, prefix=(), stderr=None):
    """A decider process told `--sched sched`, and a session that saw it come up."""
    ports = free_ports(2)
    listen, _ = mesh_endpoints(ports, 0)
    argv = [*prefix, sys.executable, "-m", "services.decider", "--sched", sched]
    argv += ["--listen", listen[0]]
    proc = subprocess.Popen(argv, stderr=stderr, text=True)
    session = bus.open_session(listen=[f"tcp/127.0.0.1:{ports[1]}"], connect=listen)
    return proc, session


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and sched_* are Linux")
@pytest.mark.skipif(not rt_permitted(), reason="this machine refuses SCHED_FIFO to us")
def test_every_thread_of_a_service_runs_under_the_policy_it_was_given():
    proc, session = start_decider("fifo:10")
    try:
        assert wait_alive(session, "carmi", ["decider"]) == []
        threads = thread_policies(proc.pid)
        assert current_sched(proc.pid) == Sched("fifo", 10)
        # Zenoh's threads started after the policy was set, so they inherited it
        zenoh_threads = [t for t in threads if t.split("/")[0] in ("rx-0", "tx-0", "net-0")]
        assert zenoh_threads, threads
        assert all(threads[t] == (os.SCHED_FIFO, 10) for t in zenoh_threads), threads
    finally:
        session.close()
        stop_processes([proc])


@pytest.mark.skipif(SETPRIV is None, reason="setpriv (util-linux) not installed")
def test_a_service_refused_its_policy_says_so_and_runs_anyway():
    # without CAP_SYS_NICE (and RLIMIT_RTPRIO 0) the kernel refuses SCHED_FIFO, as it would
    # to an unprivileged user
    prefix = [SETPRIV, "--bounding-set=-sys_nice"]
    proc, session = start_decider("fifo:10", prefix, stderr=subprocess.PIPE)
    try:
        assert wait_alive(session, "carmi", ["decider"]) == []
        assert current_sched(proc.pid) == Sched("other")
    finally:
        session.close()
        codes = stop_processes([proc])
    err = proc.stderr.read()
    proc.stderr.close()
    assert codes == [0]
    assert err.count("scheduling fifo:10 refused") == 1, err


@pytest.mark.skipif(not rt_permitted(), reason="this machine refuses SCHED_FIFO to us")
def test_other_takes_a_child_of_a_real_time_launcher_back_to_the_normal_scheduler():
    code = (
        "from services.common.sched import apply_sched, current_sched, Sched;"
        "print(current_sched()); assert apply_sched(Sched('other')); print(current_sched())"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        preexec_fn=lambda: os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(5)),
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["fifo:5", "other"]
