"""Bring the services up for a referee run: in this process, or each as its own process."""

import contextlib
import time

import msgpack
import zenoh

from services.common import bus
from services.common.launch import (
    free_ports,
    mesh_endpoints,
    run_all_in_process,
    spawn_processes,
    start_shell,
    stop_processes,
)
from services.common.topology import SERVICE_ORDER


def wait_alive(session, robot: str, names, timeout: float = 30.0) -> list[str]:
    """Wait for every service's liveliness token; return the ones still missing."""
    deadline = time.monotonic() + timeout
    missing = list(names)
    while missing and time.monotonic() < deadline:
        alive = {
            str(r.ok.key_expr).split("/")[-2]
            for r in session.liveliness().get(bus.key(robot, "*/alive"))
            if r.ok
        }
        missing = [n for n in names if n not in alive]
        if missing:
            time.sleep(0.1)
    return missing


def wait_connected(session, robot: str, names, timeout: float = 30.0) -> list[str]:
    """Wait until every service's outputs reach a subscriber; return the services still not.

    Liveliness only says a service is up; in a mesh of processes the links between the
    services come a moment later, and a tick published before them would be lost.
    """
    deadline = time.monotonic() + timeout
    waiting = list(names)
    while waiting and time.monotonic() < deadline:
        replies = session.get(
            bus.key(robot, "*/status"),
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
            timeout=2.0,
        )
        ready = set()
        for r in replies:
            if r.ok is not None:
                status = msgpack.unpackb(r.ok.payload.to_bytes())
                if all(status.get("matched", {}).values()):
                    ready.add(status["service"])
        waiting = [n for n in names if n not in ready]
        if waiting:
            time.sleep(0.05)
    return waiting


# ---- the sensor board in the loop (--board): the ultrasonic service on the board's port


def board_shells(session, robot: str, names, board_port: str) -> list:
    """Every service in this process, the ultrasonic one reading the board on board_port."""
    return [
        start_shell(
            session, n, None, robot=robot, **({"port": board_port} if n == "ultrasonic" else {})
        )
        for n in names
    ]


def spawn_board_processes(names, ports, robot: str, board_port: str, sched=None) -> list:
    """spawn_processes (same full mesh), but the ultrasonic process reads the board."""
    return spawn_processes(
        list(names), ports, robot, extra_for={"ultrasonic": ["--port", board_port]}, sched=sched
    )


@contextlib.contextmanager
def services_up(
    processes: bool,
    robot: str = "carmi",
    names=SERVICE_ORDER,
    board_port: str | None = None,
    sched=None,
):
    """A session on which every service answers; yields (session, exit_codes list).

    board_port: the ultrasonic service fronts the sensor board on that serial port.
    sched: the service processes' CPU scheduling (a `sched.Sched`; None: this process's).
    """
    codes: list[int] = []
    if not processes:
        with bus.open_session(bus.isolated_config()) as session:
            if board_port:
                shells = board_shells(session, robot, names, board_port)
            else:
                shells = run_all_in_process(session, robot, names)
            try:
                yield session, codes
            finally:
                for shell in shells:
                    shell.close()
        return
    ports = free_ports(len(names) + 1)
    if board_port:
        procs = spawn_board_processes(list(names), ports, robot, board_port, sched)
    else:
        procs = spawn_processes(list(names), ports, robot, sched=sched)
    try:
        listen, connect = mesh_endpoints(ports, len(names))
        with bus.open_session(listen=listen, connect=connect) as session:
            missing = wait_alive(session, robot, names)
            if missing:
                raise RuntimeError(f"services did not come up: {', '.join(missing)}")
            yield session, codes
    finally:
        codes.extend(stop_processes(procs))
