"""`carmi router --config FILE`: a Zenoh router from a config file, until SIGINT or SIGTERM.

The same file suits the official zenohd (deploy/zenoh/router.json5). `--listen` and
`--cfg KEY:JSON5` layer overrides on it, as zenoh's own examples do; scouting is forced
off whatever the file says (services.common.bus.build_config).
"""

import argparse
import os
import sys

import zenoh

from services.common import bus, sdnotify
from services.common.launch import add_sched_arg
from services.common.sched import apply_sched
from services.common.stopping import SignalStop
from services.ops.zconfig import listen_endpoints


def build_config(path: str, listen=(), cfg=()) -> zenoh.Config:
    """The file as zenohd would read it, in router mode, with the overrides on top."""
    return bus.build_config(path, mode="router", listen=listen, cfg=cfg)


def serve(
    config: zenoh.Config,
    stop: SignalStop,
    watchdog: sdnotify.Watchdog,
    parent_pid: int | None = None,
) -> None:
    """Hold the router open until `stop` is set (or the launcher `parent_pid` is gone),
    keeping systemd's watchdog fed."""
    with zenoh.open(config) as session:
        endpoints = " ".join(listen_endpoints(config))
        print(f"carmi router {session.zid()} listening on {endpoints}", flush=True)
        sdnotify.ready()
        tick = min(watchdog.interval_s, 0.5) if watchdog.enabled else 0.5
        while not stop.wait(tick):
            watchdog.maybe_ping()
            if parent_pid is not None and os.getppid() != parent_pid:
                print("carmi router: launcher gone: stopping", file=sys.stderr, flush=True)
                break
        sdnotify.stopping()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="router config (json5)")
    parser.add_argument("--listen", action="append", default=[], help="endpoint, replaces file's")
    parser.add_argument("--cfg", action="append", default=[], help="KEY:JSON5 override")
    add_sched_arg(parser, "unchanged; its unit sets fifo:20")
    parser.add_argument(
        "--parent-pid",
        type=int,
        default=None,
        metavar="PID",
        help="exit when this process, the launcher, is gone (not under systemd)",
    )


def run(args: argparse.Namespace) -> int:
    if getattr(args, "sched", None) is not None:
        apply_sched(args.sched)  # before the session: Zenoh's threads inherit it
    config = build_config(args.config, args.listen, args.cfg)
    serve(config, SignalStop(), sdnotify.Watchdog(), getattr(args, "parent_pid", None))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="carmi router", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
