"""map_on_workers: results in order, and a failed or dead worker ends the run, never hangs it."""

import contextlib
import os
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

import pytest

from services.referee.workers import WorkerError, map_on_workers


def square(_context, x):
    return x * x


def die_on_three(_context, x):
    if x == 3:
        os._exit(3)  # as if killed: no exception, no message
    time.sleep(0.05)
    return x


def raise_on_three(_context, x):
    if x == 3:
        raise ValueError("bad item 3")
    time.sleep(0.05)
    return x


@contextlib.contextmanager
def with_codes():
    context = SimpleNamespace(codes=[])
    yield context
    context.codes.append(0)  # as services_up does once its services stopped


def test_results_come_back_in_the_items_order_from_two_workers():
    results, codes = map_on_workers(square, list(range(7)), 2, with_codes)
    assert results == [0, 1, 4, 9, 16, 25, 36]
    assert codes == [0, 0]  # one per worker, read after its context closed


def test_one_job_runs_in_this_process():
    assert map_on_workers(square, [2, 3], 1, with_codes) == ([4, 9], [0])


def test_a_worker_that_dies_silently_ends_the_run_with_its_exit_code():
    started = time.monotonic()
    with pytest.raises(WorkerError, match=r"died \(exit code 3\)"):
        map_on_workers(die_on_three, list(range(8)), 2)
    assert time.monotonic() - started < 30


def test_a_worker_that_raises_names_the_error():
    with pytest.raises(WorkerError, match="ValueError: bad item 3"):
        map_on_workers(raise_on_three, list(range(8)), 2)


DRIVER = """
import os, sys, time
sys.path.insert(0, {root!r})
from services.referee.workers import map_on_workers

def linger(_context, x):
    open(os.path.join({folder!r}, str(os.getpid())), "w").close()
    time.sleep(120)  # a long room
    return x

if __name__ == "__main__":
    map_on_workers(linger, [0, 1], 2)
"""


def alive(pid: int) -> bool:
    """Running, not a zombie waiting for a parent to reap it."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def workers_of_a_killed_run(tmp_path, sig) -> list[int]:
    """Start a 2-worker run in its own process, send it `sig` once both workers are in
    their room, and return the workers' pids still alive 10 s later."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    script = tmp_path / "driver.py"
    script.write_text(DRIVER.format(root=root, folder=str(tmp_path)))
    run = subprocess.Popen([sys.executable, str(script)])
    pids: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while len(pids := [int(p.name) for p in tmp_path.iterdir() if p.name.isdigit()]) < 2:
            assert time.monotonic() < deadline, "the workers never started"
            time.sleep(0.1)
        os.kill(run.pid, sig)
        run.wait(timeout=30)
        deadline = time.monotonic() + 10
        while any(alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.1)
        return [p for p in pids if alive(p)]
    finally:
        for p in pids:
            if alive(p):
                os.kill(p, 9)  # ours, by pid: never left behind by a failing test
        if run.poll() is None:
            run.kill()


def test_a_run_sent_sigterm_ends_its_workers(tmp_path):
    assert workers_of_a_killed_run(tmp_path, signal.SIGTERM) == []


def test_workers_stop_by_themselves_when_their_run_is_killed(tmp_path):
    assert workers_of_a_killed_run(tmp_path, signal.SIGKILL) == []
