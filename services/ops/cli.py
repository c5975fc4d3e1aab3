"""`carmi router`, `carmi monitor`, `carmi record` and `carmi replay` (registered by
services/cli.py)."""

import logging
import sys

from services.common import bus
from services.common.stopping import SignalStop
from services.ops import monitor_args, router

log = logging.getLogger("carmi.record")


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
    add_record_parser(sub)
    add_replay_parser(sub)


def add_record_parser(sub) -> None:
    p = sub.add_parser("record", help="record bus keys to an MCAP file (docs/recording.md)")
    bus.add_session_args(p)
    p.add_argument("file", metavar="FILE.mcap")
    p.add_argument("--keys", nargs="+", metavar="KEY", help="keys to record (default: all)")
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    p.add_argument(
        "--flush-s",
        type=float,
        default=1.0,
        help="close a chunk at least this often (s): what a killed recorder can lose",
    )
    p.add_argument("--chunk-kb", type=int, default=1024, help="close a chunk past this size")
    p.add_argument("--compression", choices=["zstd", "lz4", "none"], default="zstd")
    p.add_argument("--log-level", default="INFO")
    p.set_defaults(func=record_command)


def add_replay_parser(sub) -> None:
    p = sub.add_parser("replay", help="publish an MCAP recording on the bus (docs/recording.md)")
    bus.add_session_args(p)
    p.add_argument("file", metavar="FILE.mcap")
    p.add_argument(
        "--keys", nargs="+", metavar="KEY", help="keys to publish (default: the sensor keys)"
    )
    p.add_argument("--rate", type=float, default=1.0, help="speed of a timed replay (2 = 2x)")
    p.add_argument("--loop", action="store_true", help="start again at the end until stopped")
    p.add_argument(
        "--wait",
        nargs="+",
        metavar="KEY",
        help="lock-step: the keys to wait for each tick (default: those recorded, not replayed)",
    )
    p.add_argument("--timeout", type=float, default=10.0, help="lock-step: s to wait a tick")
    p.add_argument("--seed", type=int, default=None, help="reset the services with this seed first")
    p.add_argument("--trial", type=int, default=0, help="the trial number of that reset")
    p.add_argument(
        "--accept-truncated",
        action="store_true",
        help="replay the readable part of a file whose recorder was killed",
    )
    p.add_argument("--log-level", default="INFO")
    p.set_defaults(func=replay_command)


def refuse(error) -> int:
    print(f"carmi: {error}", file=sys.stderr)
    return 2


def record_command(args) -> int:
    from services.common.topology import load_topology
    from services.ops.bag import BusRecorder

    logging.basicConfig(level=getattr(logging, args.log_level.upper(), logging.INFO))
    keys = load_topology().keys
    unknown = [k for k in args.keys or () if k not in keys]
    if unknown:
        return refuse(f"--keys: {unknown[0]!r} is not a key of services/topology.toml")
    topics = {k: keys[k] for k in (args.keys or keys)}
    stop = SignalStop()
    options = {
        "chunk_bytes": args.chunk_kb * 1024,
        "flush_s": args.flush_s,
        "compression": args.compression,
    }
    with open(args.file, "wb") as stream, bus.open_session(bus.config_from_args(args)) as session:
        recorder = BusRecorder(session, args.robot, stream, topics, **options)
        print(f"carmi record: {len(topics)} keys -> {args.file}", file=sys.stderr, flush=True)
        stop.wait(args.duration)
        stats = recorder.close()
    total = sum(stats.written.values())
    print(
        f"carmi record: {total} messages ({stats.bytes} payload bytes),"
        f" {sum(stats.dropped.values())} dropped -> {args.file}",
        file=sys.stderr,
    )
    return 0


def replay_command(args) -> int:
    from services.ops import recording
    from services.ops.bag import Replayer, ReplayError, reset_for_replay

    logging.basicConfig(level=getattr(logging, args.log_level.upper(), logging.INFO))
    try:
        source = recording.McapReplaySource(args.file, accept_truncated=args.accept_truncated)
    except recording.RecordingError as e:
        return refuse(e)
    stop = SignalStop()
    with bus.open_session(bus.config_from_args(args)) as session:
        try:
            replayer = Replayer(session, args.robot, source, args.keys)
        except recording.RecordingError as e:
            return refuse(e)
        mode = "lock-step" if source.contents.lockstep else f"timed x{args.rate:g}"
        print(f"carmi replay: {args.file}: {', '.join(replayer.keys)} ({mode})", file=sys.stderr)
        replayer.wait_matched()
        try:
            while not stop.is_set():
                if args.seed is not None:
                    reset_for_replay(
                        session, args.robot, args.seed, args.trial, replayer.keys, args.timeout
                    )
                if source.contents.lockstep:
                    replayer.run_lockstep(stop, args.timeout, args.wait)
                else:
                    replayer.run_timed(args.rate, stop)
                if not args.loop:
                    break
        except (ReplayError, recording.RecordingError) as e:
            print(f"carmi replay: {args.file}: {e}", file=sys.stderr)
            return 1
        finally:
            replayer.close()
    print(f"carmi replay: {replayer.published} messages published", file=sys.stderr)
    return 0
