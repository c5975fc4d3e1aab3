"""The robot's stack on this machine, as systemd starts it, without systemd.

A `carmi router` from deploy/zenoh/router.json5 (its ACL included) on a free loopback port,
with freshly generated passwords for the users `services` and `monitor`; every robot
service with its unit's ExecStart (services.ops.systemd.exec_argv: `--realtime`, a client
of the router logged in as `services`, `--config <service>.toml`), pointed at a private
config folder laid out as install.sh lays out /etc/carmi. Every process is supervised
(services.common.supervise: restarted on failure with backoff, as Restart=on-failure).

`--port /dev/carmi-board` is left out of the ultrasonic service's command: off the robot
there is no board, the referee (or nothing) plays its part on the bus.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import sys
import tempfile
import time
from pathlib import Path

import zenoh

from services.common import bus
from services.common.sched import Sched, parse_sched
from services.common.supervise import Supervisor
from services.common.topology import DEFAULT_SCHED, load_topology
from services.ops import systemd
from services.ops.systemd import ROUTER_SCHED
from services.ops.zconfig import credentials

REPO = Path(__file__).resolve().parents[2]
ROUTER_CONFIG = REPO / "deploy" / "zenoh" / "router.json5"
SESSION_TEMPLATE = REPO / "deploy" / "zenoh" / "zenoh.json5"
MONITOR_TEMPLATE = REPO / "deploy" / "zenoh" / "monitor.json5"
TEMPLATE_ENDPOINT = "tcp/127.0.0.1:7447"
ROUTER = "router"


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def write_config_dir(folder: Path, port: int, services_pw: str, monitor_pw: str) -> None:
    """The files install.sh puts in /etc/carmi, for a router on `port`."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "zenoh-credentials.txt").write_text(f"services:{services_pw}\nmonitor:{monitor_pw}\n")
    endpoint = f"tcp/127.0.0.1:{port}"
    for template, name, password in (
        (SESSION_TEMPLATE, "zenoh.json5", services_pw),
        (MONITOR_TEMPLATE, "monitor.json5", monitor_pw),
    ):
        text = template.read_text().replace("CHANGE-ME", password)
        (folder / name).write_text(text.replace(TEMPLATE_ENDPOINT, endpoint))
    for name in systemd.robot_services(systemd.load_topology()):
        shutil.copy(REPO / "services" / name / "config.toml", folder / f"{name}.toml")
    for path in folder.iterdir():
        path.chmod(0o600)


def stack_services(topology: dict, sources: bool) -> list[str]:
    """The robot's services; the camera sources only on the robot (in simulation the referee
    makes their frames)."""
    names = systemd.robot_services(topology)
    return [n for n in names if sources or not topology["service"][n].get("source", False)]


class RobotStack:
    """Router and services up, supervised; `close()` stops them all."""

    def __init__(
        self,
        robot: str = "carmi",
        services=None,
        on_event=None,
        log_level=None,
        sched=None,
        sources: bool = False,
    ):
        self.robot = robot
        self.sched = sched  # None: each service's unit's own (the topology's tiers)
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.services_pw, self.monitor_pw = secrets.token_hex(16), secrets.token_hex(16)
        self._tmp = tempfile.TemporaryDirectory(prefix="carmi-stack-")
        self.config_dir = Path(self._tmp.name)
        write_config_dir(self.config_dir, self.port, self.services_pw, self.monitor_pw)
        self.names = list(services or stack_services(systemd.load_topology(), sources))
        self.env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.env["PYTHONPATH"] = os.pathsep.join(
            p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p
        )
        self.log_level = log_level
        self.supervisor = Supervisor(on_event)
        self.supervisor.add(ROUTER, self.router_argv(), self.env)
        wait_listening(self.port)
        for name in self.names:
            self.supervisor.add(name, self.service_argv(name), self.env)

    def router_argv(self) -> list[str]:
        dictionary = self.config_dir / "zenoh-credentials.txt"
        argv = [sys.executable, "-m", "services.ops.router", "--config", str(ROUTER_CONFIG)]
        argv += ["--listen", self.endpoint, "--sched", str(self.sched or ROUTER_SCHED)]
        argv += ["--cfg", f"transport/auth/usrpwd/dictionary_file:{json.dumps(str(dictionary))}"]
        return [*argv, "--parent-pid", str(os.getpid())]

    def service_argv(self, name: str) -> list[str]:
        argv = systemd.exec_argv(name, sys.executable, str(self.config_dir), self.robot, extra={})
        if self.log_level:
            argv += ["--log-level", self.log_level]
        # systemd sets it from the unit on the robot
        argv += ["--sched", str(self.sched or unit_sched(name))]
        return [*argv, "--parent-pid", str(os.getpid())]

    def session_config(self, user: str = "services") -> zenoh.Config:
        """A client of the router logged in as `user` (services, or monitor: read only)."""
        password = self.services_pw if user == "services" else self.monitor_pw
        items = (*credentials(user, password), "connect/timeout_ms:-1", "listen/endpoints:[]")
        return bus.build_config(mode="client", connect=[self.endpoint], cfg=items)

    def pid(self, name: str) -> int | None:
        return self.supervisor.pid(name)

    def close(self) -> dict[str, int]:
        codes = self.supervisor.stop()
        self._tmp.cleanup()
        return codes


def unit_sched(service: str | None = None) -> Sched:
    """A service's unit's scheduling (its `sched` in the topology); with no service, the
    default tier (fifo:10), which the real-time referee's world runs under."""
    if service is None:
        return parse_sched(DEFAULT_SCHED)
    return parse_sched(load_topology().services[service].sched)


def wait_listening(port: int, timeout_s: float = 20.0) -> None:
    """Until something accepts TCP connections on 127.0.0.1:port."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as sock:
            sock.settimeout(0.2)
            if sock.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise RuntimeError(f"the router did not listen on 127.0.0.1:{port} within {timeout_s:g} s")
