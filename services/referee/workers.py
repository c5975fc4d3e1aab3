"""Items of work spread over worker processes, each with its own services.

`carmi referee suite --jobs` and `carmi compare/tune --jobs` both run independent trials on
a few workers. Each worker enters `setup()` once (it brings up its own services on its own
loopback ports), then takes items from one shared queue, so a long item does not hold
back the others. Results come back in the items' order.

A worker that raises, or dies without a word (killed, out of memory), stops the run: the
other workers are terminated and `WorkerError` names the worker and the cause. Waiting on
a worker that is gone would hang the caller, and CI with it.

The workers end with the run: a SIGTERM to the caller (`kill PID`) ends its wait as an exit,
which terminates them, and a worker whose caller is gone without a word (SIGKILL) stops
by itself, closing its services. Before, a suite sent SIGTERM left both its workers running
its rooms for 40 minutes on a 2-core machine.
"""

import contextlib
import multiprocessing
import os
import queue
import signal
import threading
import time
import traceback
from collections.abc import Callable, Sequence

POLL_S = 0.5  # how often a dead worker is looked for while results are awaited


class WorkerError(RuntimeError):
    """A worker failed: the message says which and why."""


@contextlib.contextmanager
def no_setup():
    yield None


def map_on_workers(
    work: Callable, items: Sequence, jobs: int, setup: Callable = no_setup
) -> tuple[list, list[int]]:
    """([work(context, item) for item in items], exit codes the contexts collected).

    `setup()` is a context manager yielding a worker's context; if the context has a
    `codes` list (services_up's exit codes), it is read after the context closed. With
    jobs = 1 everything runs in this process. `work` and `setup` must be picklable
    (module-level functions or partials of them).
    """
    jobs = max(1, min(jobs, len(items)))
    if jobs == 1:
        with setup() as context:
            results = [work(context, item) for item in items]
        return results, list(getattr(context, "codes", []))
    return _map_on_processes(work, items, jobs, setup)


def _map_on_processes(work, items, jobs: int, setup) -> tuple[list, list[int]]:
    ctx = multiprocessing.get_context("spawn")
    tasks, results = ctx.Queue(), ctx.Queue()
    for k in range(len(items)):
        tasks.put(k)
    for _ in range(jobs):
        tasks.put(None)
    workers = [
        ctx.Process(target=_worker, args=(n, tasks, results, work, items, setup), daemon=True)
        for n in range(jobs)
    ]
    for w in workers:
        w.start()
    try:
        with sigterm_as_exit():
            out, codes = _collect(workers, results, len(items))
    finally:
        for w in workers:
            if w.is_alive():
                w.terminate()
            w.join()
    return [out[k] for k in range(len(items))], codes


def _collect(workers, results, count: int) -> tuple[dict, list[int]]:
    """Every result and every worker's 'done', or WorkerError when one failed or died."""
    out: dict[int, object] = {}
    codes: list[int] = []
    done: set[int] = set()
    while len(done) < len(workers):
        try:
            kind, n, value = results.get(timeout=POLL_S)
        except queue.Empty:
            _check_alive(workers, done, results)
            continue
        if kind == "result":
            out[value[0]] = value[1]
        elif kind == "error":
            raise WorkerError(f"worker {n} failed: {value}")
        else:
            codes += value
            done.add(n)
    if len(out) != count:
        raise WorkerError(f"{count - len(out)} of {count} items came back from no worker")
    return out, codes


def _check_alive(workers, done: set[int], results) -> None:
    for n, w in enumerate(workers):
        if n not in done and not w.is_alive() and results.empty():
            raise WorkerError(f"worker {n} died (exit code {w.exitcode}) before it finished")


def raise_exit(signum, _frame) -> None:
    raise SystemExit(128 + signum)


@contextlib.contextmanager
def sigterm_as_exit():
    """SIGTERM raises SystemExit while inside (in the main thread only, where Python runs
    signal handlers), so `finally` blocks run: the default action ends the process at once."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = signal.signal(signal.SIGTERM, raise_exit)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, before)


def exit_with_parent(parent: int, poll_s: float = POLL_S) -> threading.Thread:
    """A thread that sends this process SIGTERM once its parent `parent` is gone (it is
    re-parented: the pid it reports changes)."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        os.kill(os.getpid(), signal.SIGTERM)

    thread = threading.Thread(target=watch, name="parent-watch", daemon=True)
    thread.start()
    return thread


def _worker(n: int, tasks, results, work, items, setup) -> None:
    signal.signal(signal.SIGTERM, raise_exit)  # the setup's context closes its services
    exit_with_parent(os.getppid())
    try:
        with setup() as context:
            while (k := tasks.get()) is not None:
                results.put(("result", n, (k, work(context, items[k]))))
        results.put(("done", n, list(getattr(context, "codes", []))))
    except SystemExit:
        results.cancel_join_thread()  # stopped: no one may be reading the queue any more
        raise
    except BaseException as e:  # noqa: BLE001 - any failure must reach the parent
        detail = "".join(traceback.format_exception_only(type(e), e)).strip()
        results.put(("error", n, detail))
