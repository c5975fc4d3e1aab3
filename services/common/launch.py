"""Start services: one from `python -m services.<name>`, or all of them (`carmi up`)."""

import argparse
import importlib
import importlib.util
import logging
import os
import signal
import socket
import subprocess
import sys

from services.common import bus
from services.common.files import FileRefused
from services.common.params import file_params, load_params
from services.common.runtime import ServiceShell
from services.common.sched import apply_sched, parse_sched
from services.common.stopping import SignalStop
from services.common.topology import SERVICE_ORDER

log = logging.getLogger("carmi")


def make_logic(name: str, params: dict | None = None):
    """The pure logic object of a service (its `logic.Logic` class)."""
    return importlib.import_module(f"services.{name}.logic").Logic(params)


def params_file(path: str | None, name: str | None = None) -> dict | None:
    """The [params] table of a service's config file (e.g. /etc/carmi/<service>.toml),
    its values checked against the service's defaults when `name` is given (FileRefused)."""
    if not path:
        return None
    return file_params(path, load_params(name) if name else None)


def start_shell(session, name: str, args: argparse.Namespace | None = None, **kw) -> ServiceShell:
    """A service's shell on a session; a package with a `service.make_shell` has its own."""
    module = service_module(name)
    if module is None:
        params = params_file(getattr(args, "config", None), name)
        return ServiceShell(session, name, make_logic(name, params), **kw)
    return module.make_shell(session, args, **kw)


def import_service(name: str) -> None:
    """Import a service's modules (its logic, and its own shell where it has one)."""
    if importlib.util.find_spec(f"services.{name}.logic") is not None:
        importlib.import_module(f"services.{name}.logic")
    service_module(name)


def install_stop_handlers() -> SignalStop:
    """SIGINT and SIGTERM set the returned flag: the caller closes cleanly and exits 0."""
    return SignalStop()


def service_parser(name: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=f"python -m services.{name}", description=f"carmi {name} service"
    )
    bus.add_session_args(p)
    p.add_argument(
        "--realtime", action="store_true", help="free-running: newest input with age check"
    )
    p.add_argument("--max-ticks", type=int, default=None, help="exit after this many steps")
    p.add_argument(
        "--config", metavar="FILE", help="TOML file whose [params] override the defaults"
    )
    p.add_argument("--log-level", default="INFO")
    add_sched_arg(p, "inherited from the launcher")
    p.add_argument(
        "--parent-pid",
        type=int,
        default=None,
        metavar="PID",
        help="exit when this process, the launcher, is gone (killed without stopping us)",
    )
    own = service_module(name)
    if own is not None and hasattr(own, "add_args"):
        own.add_args(p)  # a service with its own shell adds its own options (ultrasonic: --port)
    return p


def add_sched_arg(parser: argparse.ArgumentParser, default_text: str) -> None:
    parser.add_argument(
        "--sched",
        type=sched_arg,
        metavar="POLICY",
        help=f"CPU scheduling: other, fifo:PRIO or rr:PRIO (default: {default_text})",
    )


def sched_arg(text: str):
    try:
        return parse_sched(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def service_module(name: str):
    """`services.<name>.service` when the service has its own shell, else None."""
    try:
        return importlib.import_module(f"services.{name}.service")
    except ModuleNotFoundError as e:
        if e.name != f"services.{name}.service":
            raise
        return None


def configure_logging(level: str) -> None:
    logging.basicConfig(
        level=getattr(logging, level.upper(), logging.INFO),
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )


def service_main(name: str, argv: list[str] | None = None) -> int:
    """Entry point of one service process; exit status 0 on SIGINT/SIGTERM or max ticks."""
    args = service_parser(name).parse_args(argv)
    configure_logging(args.log_level)
    try:
        check_config(name, args)
    except FileRefused as e:
        print(f"{name}: {e}", file=sys.stderr)
        return 2
    stop = install_stop_handlers()
    if args.sched is not None:
        # the imports (numpy, OpenCV: about a second of CPU) under the normal scheduler: a
        # service (re)started at a real-time priority must not hold a core from the others
        import_service(name)
        apply_sched(args.sched)  # before the session: Zenoh's threads inherit it
    with bus.open_session(bus.config_from_args(args)) as session:
        shell = start_shell(
            session, name, args, robot=args.robot, realtime=args.realtime, max_ticks=args.max_ticks
        )
        log.info("%s: up", name)
        notify("READY=1")
        while not stop.is_set() and not shell.done.is_set():
            stop.wait(0.5)
            notify("WATCHDOG=1")
            if orphaned(args.parent_pid):
                log.warning("%s: launcher %d is gone: stopping", name, args.parent_pid)
                break
        notify("STOPPING=1")
        shell.close()
    log.info("%s: stopped", name)
    return 0


def check_config(name: str, args) -> None:
    """Read --config once before the session opens: a bad file is refused, exit 2."""
    if getattr(args, "config", None):
        defaults = load_params(name) if name in SERVICE_ORDER else None
        file_params(args.config, defaults)


def orphaned(parent_pid: int | None) -> bool:
    """The launcher that started us has died: we were handed to another parent.

    Comparing with our parent's pid, not probing that pid, because a dead launcher's pid
    can be reused by an unrelated process.
    """
    return parent_pid is not None and os.getppid() != parent_pid


def notify(state: str) -> None:
    """sd_notify over NOTIFY_SOCKET (systemd), a no-op when not started by systemd."""
    path = os.environ.get("NOTIFY_SOCKET")
    if not path:
        return
    if path.startswith("@"):
        path = "\0" + path[1:]
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
        s.connect(path)
        s.sendall(state.encode())


# ---------------------------------------------------------------- all services


def free_ports(n: int) -> list[int]:
    """n loopback TCP ports free right now (the kernel picks them)."""
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def mesh_endpoints(ports: list[int], i: int) -> tuple[list[str], list[str]]:
    """Process i listens on its own port and connects to every earlier one: a full mesh."""
    listen = [f"tcp/127.0.0.1:{ports[i]}"]
    connect = [f"tcp/127.0.0.1:{p}" for p in ports[:i]]
    return listen, connect


def spawn_processes(
    names: list[str],
    ports: list[int],
    robot: str = "carmi",
    extra: list[str] = (),
    extra_for: dict[str, list[str]] | None = None,
    sched=None,
) -> list[subprocess.Popen]:
    """Each service its own process, peers on loopback in a full mesh on `ports`.

    `extra` goes to every service, `extra_for[name]` to that one (ultrasonic: `--port DEV`);
    `sched` (a sched.Sched, or a dict of one per service name), when given, as `--sched`.
    """
    procs = []
    for i, name in enumerate(names):
        listen, connect = mesh_endpoints(ports, i)
        own = [*extra, *sched_args(sched, name), *(extra_for or {}).get(name, [])]
        argv = [sys.executable, "-m", f"services.{name}", "--robot", robot, *own]
        argv += ["--parent-pid", str(os.getpid())]
        argv += [a for ep in listen for a in ("--listen", ep)]
        argv += [a for ep in connect for a in ("--connect", ep)]
        procs.append(subprocess.Popen(argv))
    return procs


def sched_args(sched, name: str) -> list[str]:
    """`--sched S` for service `name` from one Sched for all or a dict by name (none: [])."""
    chosen = sched.get(name) if isinstance(sched, dict) else sched
    return [] if chosen is None else ["--sched", str(chosen)]


def stop_processes(procs: list[subprocess.Popen], timeout: float = 10.0) -> list[int]:
    """SIGTERM each process (by its pid), wait, and return the exit codes."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    codes = []
    for p in procs:
        try:
            codes.append(p.wait(timeout))
        except subprocess.TimeoutExpired:
            p.kill()
            codes.append(p.wait())
    return codes


def run_all_in_process(
    session, robot: str = "carmi", names=SERVICE_ORDER, realtime: bool = False
) -> list[ServiceShell]:
    return [start_shell(session, n, None, robot=robot, realtime=realtime) for n in names]
