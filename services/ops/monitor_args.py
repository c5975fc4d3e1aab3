"""`carmi monitor`'s options, apart from monitor.py so that `carmi --help` need not import Rerun."""

import argparse

from services.common import bus


def add_arguments(parser: argparse.ArgumentParser) -> None:
    bus.add_session_args(parser)
    sink = parser.add_mutually_exclusive_group(required=True)
    sink.add_argument("--save", metavar="FILE.rrd", help="write the recording to a file")
    sink.add_argument("--serve", action="store_true", help="serve it to viewers (rerun gRPC)")
    parser.add_argument("--bind", default="127.0.0.1", help="address of the --serve server")
    parser.add_argument("--port", type=int, default=9876, help="port of the --serve server")
    parser.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    parser.add_argument("--recording-id", default=None, help="share one recording id")
    parser.add_argument("--scenario", metavar="FILE.toml", help="draw this scenario's room")
    parser.add_argument(
        "--raw",
        action="store_true",
        help="the raw camera frames (about 740 KB a tick) instead of the compressed previews",
    )
    parser.add_argument("--log-level", default="INFO")
