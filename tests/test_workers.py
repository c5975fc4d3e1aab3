"""map_on_workers: results in order, and a failed or dead worker ends the run, never hangs it."""

import contextlib
import os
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
