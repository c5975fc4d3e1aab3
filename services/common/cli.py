"""`carmi up` and `carmi topology`."""

import sys

from services.common import bus
from services.common.launch import (
    add_sched_arg,
    configure_logging,
    free_ports,
    install_stop_handlers,
    run_all_in_process,
    spawn_processes,
    stop_processes,
)
from services.common.sched import apply_sched
from services.common.topology import ALL_SERVICES, load_topology, mermaid


def add_parser(sub) -> None:
    up = sub.add_parser("up", help="start every service (one process, or --processes)")
    bus.add_session_args(up)
    up.add_argument(
        "--processes", action="store_true", help="each service its own process, peers on loopback"
    )
    up.add_argument(
        "--realtime",
        action="store_true",
        help="free-running, as on the robot; with --processes: a carmi router and the"
        " services as the systemd units start them, supervised (docs/realtime.md)",
    )
    up.add_argument("--log-level", default="INFO")
    add_sched_arg(up, "unchanged; --processes --realtime: the units', fifo:10")
    up.set_defaults(func=up_command)
    topo = sub.add_parser("topology", help="print the service graph")
    topo.add_argument("--format", choices=["mermaid", "table"], default="table")
    topo.set_defaults(func=topology_command)


def up_command(args) -> int:
    configure_logging(args.log_level)
    stop = install_stop_handlers()
    if args.processes and args.realtime:
        return robot_stack(args, stop)
    if args.processes:
        ports = free_ports(len(ALL_SERVICES))
        procs = spawn_processes(list(ALL_SERVICES), ports, args.robot, sched=args.sched)
        stop.wait()
        codes = stop_processes(procs)
        return 0 if all(c == 0 for c in codes) else 1
    if args.sched is not None:
        apply_sched(args.sched)  # before the session: Zenoh's threads inherit it
    conf = bus.config_from_args(args)
    if not (args.listen or args.connect or args.zenoh_config):
        conf = bus.isolated_config()
    with bus.open_session(conf) as session:
        shells = run_all_in_process(session, args.robot, ALL_SERVICES, realtime=args.realtime)
        print(f"carmi up: {', '.join(ALL_SERVICES)} on one session", file=sys.stderr)
        stop.wait()
        for shell in shells:
            shell.close()
    return 0


def robot_stack(args, stop) -> int:
    """The robot's stack by hand: router and services as systemd starts them, supervised."""
    # services.ops builds it from the units' own commands; imported here, only for this
    from services.ops.stack import RobotStack

    stack = RobotStack(args.robot, log_level=args.log_level, sched=args.sched)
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
        print(mermaid(topo))
        return 0
    for s in topo.services.values():
        print(f"{s.name:13s} in: {', '.join(s.inputs)}")
        print(f"{'':13s} out: {', '.join(s.outputs)}")
    return 0
