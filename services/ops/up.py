"""`carmi up` and `carmi topology`: the launcher (operations: it starts what systemd would)."""

import argparse
import sys
from pathlib import Path

from services.common import bus
from services.common.launch import (
    add_sched_arg,
    configure_logging,
    free_ports,
    install_stop_handlers,
    spawn_processes,
    start_shell,
    stop_processes,
)
from services.common.sched import apply_sched
from services.common.topology import ALL_SERVICES, ROBOT_SERVICES, load_topology, mermaid
from services.ops.stack import RobotStack


def add_parser(sub) -> None:
    up = sub.add_parser("up", help="start every service (one process, or --processes)")
    bus.add_session_args(up)
    up.add_argument(
        "--processes", action="store_true", help="each service its own process, peers on loopback"
    )
    up.add_argument(
        "--sources",
        action="store_true",
        help="on the robot: the camera sources (ircam, depthcam) instead of the referee",
    )
    up.add_argument(
        "--config-dir",
        metavar="DIR",
        help="each service's --config DIR/<service>.toml where that file exists (/etc/carmi)",
    )
    up.add_argument(
        "--realtime",
        action="store_true",
        help="free-running, as on the robot; with --processes: a carmi router and the"
        " services as the systemd units start them, supervised (docs/realtime.md)",
    )
    up.add_argument("--log-level", default="INFO")
    add_sched_arg(up, "unchanged; --processes --realtime: each unit's tier (docs/realtime.md)")
    up.set_defaults(func=up_command)
    topo = sub.add_parser("topology", help="print the service graph")
    topo.add_argument("--format", choices=["mermaid", "table"], default="table")
    topo.add_argument(
        "--sources", action="store_true", help="mermaid: with the robot's camera sources"
    )
    topo.set_defaults(func=topology_command)


def up_names(sources: bool) -> list[str]:
    """Simulation: the pipeline and the referee. The robot (--sources): the camera sources
    and the pipeline; the referee never runs beside the sources (both publish the frames)."""
    return list(ROBOT_SERVICES if sources else ALL_SERVICES)


def service_configs(config_dir: str | None, names: list[str]) -> dict[str, str]:
    """Service -> DIR/<service>.toml, for those that have that file."""
    if not config_dir:
        return {}
    paths = {name: Path(config_dir) / f"{name}.toml" for name in names}
    return {name: str(path) for name, path in paths.items() if path.is_file()}


def service_args(configs: dict[str, str], name: str) -> argparse.Namespace | None:
    """What a service's own shell reads of its command line, in one process: --config."""
    return argparse.Namespace(config=configs[name]) if name in configs else None


def up_command(args) -> int:
    configure_logging(args.log_level)
    stop = install_stop_handlers()
    if args.processes and args.realtime:
        return robot_stack(args, stop)
    names = up_names(args.sources)
    configs = service_configs(args.config_dir, names)
    if args.processes:
        ports = free_ports(len(names))
        extra_for = {name: ["--config", path] for name, path in configs.items()}
        # on the robot everything runs free on the clock (the sources stamp tick -1)
        extra = ["--realtime"] if args.sources or args.realtime else []
        procs = spawn_processes(
            names, ports, args.robot, extra=extra, extra_for=extra_for, sched=args.sched
        )
        stop.wait()
        codes = stop_processes(procs)
        return 0 if all(c == 0 for c in codes) else 1
    if args.sched is not None:
        apply_sched(args.sched)  # before the session: Zenoh's threads inherit it
    conf = bus.config_from_args(args)
    if not (args.listen or args.connect or args.zenoh_config):
        conf = bus.isolated_config()
    with bus.open_session(conf) as session:
        realtime = args.realtime or args.sources
        shells = [
            start_shell(session, n, service_args(configs, n), robot=args.robot, realtime=realtime)
            for n in names
        ]
        print(f"carmi up: {', '.join(names)} on one session", file=sys.stderr)
        stop.wait()
        for shell in shells:
            shell.close()
    return 0


def robot_stack(args, stop) -> int:
    """The robot's stack by hand: router and services as systemd starts them, supervised."""

    stack = RobotStack(args.robot, log_level=args.log_level, sched=args.sched, sources=args.sources)
    print(
        f"carmi up: router on {stack.endpoint}, {', '.join(stack.names)} supervised;"
        f" monitor with --zenoh-config {stack.config_dir / 'monitor.json5'}",
        file=sys.stderr,
        flush=True,
    )
    stop.wait()
    codes = stack.close()
    return 0 if all(c == 0 for c in codes.values()) else 1


def topology_command(args) -> int:
    topo = load_topology()
    if args.format == "mermaid":
        print(mermaid(topo, sources=args.sources))
        return 0
    for s in topo.services.values():
        print(f"{s.name:13s} in: {', '.join(s.inputs)}")
        print(f"{'':13s} out: {', '.join(s.outputs)}")
    return 0
