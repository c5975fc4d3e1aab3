"""A stop flag that SIGINT and SIGTERM set without taking a lock in the handler.

Setting a threading.Event from a signal handler deadlocks when the signal lands while the
main thread is inside that Event's own wait(): the handler runs on the main thread and
blocks on the Condition lock the interrupted wait holds. The router hung so on SIGTERM in 2
of 40 starts (faulthandler: the handler's `stop.set` under `stop.wait`), and every service
main loop had the same shape. Here the handler only stores a flag; the signal's byte on
the wakeup fd (written by the C-level handler, async-signal-safe) ends the wait at once.
"""

import os
import select
import signal
import time

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class SignalStop:
    """Event-like: `wait(timeout)` returns True once a stop signal came or `set()` was
    called (from any thread). Install from the main thread (signal's rule)."""

    def __init__(self, signals=STOP_SIGNALS):
        self._read, self._write = os.pipe()
        for fd in (self._read, self._write):
            os.set_blocking(fd, False)
        self._flag = False
        self._previous_fd = signal.set_wakeup_fd(self._write, warn_on_full_buffer=False)
        self._previous = {s: signal.signal(s, self._on_signal) for s in signals}

    def _on_signal(self, signum, frame) -> None:
        self._flag = True  # a plain store: nothing here may wait on a lock

    def set(self) -> None:
        self._flag = True
        try:
            os.write(self._write, b"\0")
        except BlockingIOError:
            pass  # the pipe is full of wake-ups already

    def is_set(self) -> bool:
        return self._flag

    def wait(self, timeout: float | None = None) -> bool:
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._flag:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return False
            select.select([self._read], [], [], left)
            self._drain()
        return True

    def close(self) -> None:
        """Give the signals back to what had them before (tests; a process just exits)."""
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        signal.set_wakeup_fd(self._previous_fd)
        os.close(self._read)
        os.close(self._write)

    def _drain(self) -> None:
        try:
            while os.read(self._read, 4096):
                pass
        except BlockingIOError:
            pass
