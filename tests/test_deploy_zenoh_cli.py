"""A third-party client, zenoh-cli from PyPI, watches the robot through the router as `monitor`.

zenoh-cli lives in its own venv (build/zenoh-cli-venv), made here on first use: it is the only
place it is used, and it must not enter the project's environment.
"""

import base64
import json
import select
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from services.common import codec
from services.common.vectors import samples
from services.ops.acl_probe import (
    MONITOR,
    REPO,
    ROUTER_CONFIG,
    SERVICES,
    client,
    free_port,
    start_router,
    stop,
    write_dictionary,
)

VENV = REPO / "build" / "zenoh-cli-venv"
ZENOH_CLI = VENV / "bin" / "zenoh"
PIN = "zenoh-cli==0.7.0"
STATE_KEY = "carmi/carmi/statemachine/state"
DRIVE = "carmi/carmi/cmd/drive"


def ensure_zenoh_cli() -> None:
    if ZENOH_CLI.exists():
        return
    subprocess.run([sys.executable, "-m", "venv", "--clear", str(VENV)], check=True, timeout=120)
    pip = [str(VENV / "bin" / "python"), "-m", "pip", "install", "-q", PIN]
    subprocess.run(pip, check=True, timeout=600)


def cli_argv(endpoint: str, user: str, password: str, *command: str) -> list[str]:
    """zenoh-cli as a client of the router, logged in, with no discovery."""
    cfg = [
        f"transport/auth/usrpwd/user:{json.dumps(user)}",
        f"transport/auth/usrpwd/password:{json.dumps(password)}",
        "scouting/multicast/enabled:false",
        "scouting/gossip/enabled:false",
    ]
    argv = [str(ZENOH_CLI), "--mode", "client", "--connect", endpoint]
    for item in cfg:
        argv += ["--cfg", item]
    return [*argv, *command]


@pytest.fixture(scope="module")
def router(tmp_path_factory):
    ensure_zenoh_cli()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_router(ROUTER_CONFIG, endpoint, write_dictionary(tmp_path_factory.mktemp("r")))
    yield endpoint
    assert stop(proc) == 0


def first_line(proc: subprocess.Popen, publish, timeout_s: float = 15.0) -> str:
    """Publish until the subscriber process prints a line (its subscription takes a moment)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        publish()
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            return proc.stdout.readline()
    raise TimeoutError("zenoh-cli printed nothing")


def test_zenoh_cli_monitor_receives_a_message_that_decodes_per_schema(router):
    body = samples()["statemachine.state"]
    payload = codec.encode("statemachine.state", body, stamp_ns=0, tick=0, seq=0, sender="test")
    argv = cli_argv(router, *MONITOR, "subscribe", "-k", "carmi/carmi/**", "--decoder", "base64")
    argv += ["--line", "{key} {value}"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    try:
        with client(router, *SERVICES) as services:
            line = first_line(proc, lambda: services.put(STATE_KEY, payload))
    finally:
        # SIGTERM, not SIGINT: the subscriber's exit status says nothing here, and zenoh-cli
        # blocked in its session sometimes ignored SIGINT for the 10 s stop() waits (two
        # clean-clone runs failed in the cleanup after the line had arrived)
        stop(proc, signal.SIGTERM)
    key, value = line.split()
    msg = codec.decode(base64.b64decode(value), "statemachine.state")
    assert key == STATE_KEY
    assert (msg["head"], msg["base"], msg["side"]) == ("locked", "pathfinding", "left")
    assert msg["header"]["schema"] == "statemachine.state"


def cli_put(endpoint: str, user: str, password: str, payload: bytes) -> None:
    argv = cli_argv(endpoint, user, password, "put", "-k", DRIVE, "-v", payload.hex())
    subprocess.run(argv, check=True, timeout=30, capture_output=True)


@pytest.mark.parametrize("who, arrives", [(SERVICES, True), (MONITOR, False)])
def test_zenoh_cli_put_on_cmd_arrives_only_from_the_services(router, who, arrives):
    drive = codec.encode("cmd.drive", {"v": 0.25, "w": 0.0}, stamp_ns=0, tick=0, seq=0, sender="x")
    got = []
    with client(router, *SERVICES) as services:
        services.declare_subscriber(DRIVE, lambda s: got.append(s.payload.to_bytes()))
        time.sleep(0.5)
        cli_put(router, *who, drive)
        time.sleep(0.5)
    assert got == ([drive.hex().encode()] if arrives else [])
    if arrives:  # the text zenoh-cli sent is the hex of a valid drive command
        assert codec.decode(bytes.fromhex(got[0].decode()))["v"] == np.float64(0.25)
