"""SignalStop: SIGTERM and SIGINT end a wait at once, whenever they land."""

import signal
import subprocess
import sys
import threading
import time

from services.common.stopping import SignalStop

WAITER = """
import sys
from services.common.stopping import SignalStop
stop = SignalStop()
print("waiting", flush=True)
while not stop.wait(0.001):  # mostly inside wait: where an Event set by the handler hung
    pass
sys.exit(0)
"""


def test_wait_times_out_false_and_set_from_a_thread_ends_it():
    before = signal.getsignal(signal.SIGTERM)
    stop = SignalStop()
    try:
        started = time.monotonic()
        assert stop.wait(0.05) is False and time.monotonic() - started >= 0.05
        threading.Timer(0.05, stop.set).start()
        assert stop.wait(5.0) is True and stop.is_set()
        assert time.monotonic() - started < 2.0
    finally:
        stop.close()
    assert signal.getsignal(signal.SIGTERM) == before


def test_a_stop_signal_ends_a_waiting_process_promptly_every_time():
    for signum in [signal.SIGTERM, signal.SIGINT] * 10:
        proc = subprocess.Popen([sys.executable, "-c", WAITER], stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "waiting"
        proc.send_signal(signum)  # by its pid
        try:
            assert proc.wait(timeout=5.0) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            proc.stdout.close()
