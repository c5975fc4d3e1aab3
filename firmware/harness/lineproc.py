"""A child process spoken to in text lines on stdin and stdout (the harness, board_server.mjs)."""

from __future__ import annotations

import subprocess
import threading


class LineProcess:
    """`self.proc` is the child; `self.timeout_s` bounds every wait; `self.who` names it."""

    proc: subprocess.Popen
    timeout_s: float
    who: str = "child process"
    quit_s: float = 2.0  # how long `Q` may take before the child is killed

    def _line(self) -> str:
        # A reader thread bounds the wait, so a hung child fails a test, not the run.
        box: list[str] = []
        t = threading.Thread(target=lambda: box.append(self.proc.stdout.readline()), daemon=True)
        t.start()
        t.join(self.timeout_s)
        if not box or not box[0]:
            raise RuntimeError(f"{self.who} gave no answer")
        return box[0].strip()

    def _send(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def stop_process(self) -> None:
        """Ask the child to quit (`Q`), kill it if it does not, close its pipes."""
        if self.proc.poll() is None:
            try:
                self._send("Q")
                self.proc.wait(timeout=self.quit_s)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        for pipe in (self.proc.stdin, self.proc.stdout):
            try:
                pipe.close()
            except OSError:
                pass
