"""`carmi router` and `carmi monitor` (registered by services/cli.py)."""

from services.ops import monitor_args, router


def run_monitor(args) -> int:
    from services.ops import monitor  # imports Rerun: only when the command runs

    return monitor.run(args)


def add_parser(sub) -> None:
    r = sub.add_parser("router", help="run the Zenoh router from a config file (robot side)")
    router.add_arguments(r)
    r.set_defaults(func=router.run)
    m = sub.add_parser("monitor", help="watch a robot in Rerun: --save FILE.rrd or --serve")
    monitor_args.add_arguments(m)
    m.set_defaults(func=run_monitor)
