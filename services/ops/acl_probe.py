"""Helpers for tests that need a real carmi router: a subprocess on a free loopback port."""

import select
import signal
import socket
import subprocess
import sys
from pathlib import Path

import zenoh

from services.common.bus import build_config
from services.ops.zconfig import credentials

REPO = Path(__file__).resolve().parents[2]
ROUTER_CONFIG = REPO / "deploy" / "zenoh" / "router.json5"
ROUTER_TLS_CONFIG = REPO / "deploy" / "zenoh" / "router-tls.json5"
SERVICES = ("services", "svc-test-pw")
MONITOR = ("monitor", "mon-test-pw")


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def write_dictionary(directory: Path, users=(SERVICES, MONITOR)) -> Path:
    """The usrpwd dictionary file: one user:password a line."""
    path = Path(directory) / "credentials.txt"
    path.write_text("".join(f"{user}:{password}\n" for user, password in users))
    return path


def router_argv(config: Path, endpoint: str, dictionary: Path, cfg=()) -> list[str]:
    argv = [sys.executable, "-m", "services.ops.router", "--config", str(config)]
    argv += ["--listen", endpoint]
    argv += ["--cfg", f'transport/auth/usrpwd/dictionary_file:"{dictionary}"']
    for item in cfg:
        argv += ["--cfg", item]
    return argv


def start_router(config: Path, endpoint: str, dictionary: Path, cfg=(), timeout_s=20.0):
    """Start `python -m services.ops.router` and wait for its ready line."""
    proc = subprocess.Popen(
        router_argv(config, endpoint, dictionary, cfg), cwd=REPO, stdout=subprocess.PIPE, text=True
    )
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    line = proc.stdout.readline() if ready else ""
    if "listening on " + endpoint not in line:
        stop(proc)
        raise RuntimeError(f"router did not start: {line!r}")
    return proc


def stop(proc: subprocess.Popen, signum=signal.SIGINT, timeout_s=10.0) -> int:
    """Signal the process (by its pid), wait, kill if it hangs; its exit status."""
    if proc.poll() is None:
        proc.send_signal(signum)
    try:
        return proc.wait(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()


def client(endpoint: str, user: str, password: str, cfg=(), timeout_ms=1000) -> zenoh.Session:
    """A client session logged in as `user`."""
    items = (*credentials(user, password), f"connect/timeout_ms:{timeout_ms}", *cfg)
    return zenoh.open(build_config(mode="client", connect=[endpoint], cfg=items))
