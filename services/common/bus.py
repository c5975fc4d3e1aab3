"""One way to open a Zenoh session for carmi.

A session starts from a JSON5 config (a file, or the built-in loopback peer config), then
layers `--mode`, `--connect`, `--listen` and `--cfg KEY:JSON5` overrides, as zenoh-python's
examples do. Whatever the layers say, multicast and gossip scouting end up off: this robot
never announces itself or probes the network; every endpoint is explicit.
"""

import argparse
import json
from collections.abc import Iterable
from pathlib import Path

import zenoh

DEFAULT_ROBOT = "carmi"
SCOUTING_OFF = {
    "scouting/multicast/enabled": "false",
    "scouting/gossip/enabled": "false",
}


def key(robot: str, topic: str) -> str:
    """The key expression of a topic: carmi/<robot>/<topic>."""
    return f"carmi/{robot}/{topic}"


def topic_of(key_expr: str, robot: str) -> str:
    """The topic of a key expression (inverse of `key`)."""
    prefix = f"carmi/{robot}/"
    if not key_expr.startswith(prefix):
        raise ValueError(f"{key_expr!r} is not under {prefix}")
    return key_expr[len(prefix) :]


def build_config(
    config: str | Path | None = None,
    *,
    mode: str | None = None,
    connect: Iterable[str] = (),
    listen: Iterable[str] = (),
    cfg: Iterable[str] = (),
) -> zenoh.Config:
    """A zenoh.Config from a file (or an empty peer config) plus overrides, scouting off."""
    conf = zenoh.Config.from_file(str(config)) if config else zenoh.Config()
    if mode:
        conf.insert_json5("mode", json.dumps(mode))
    connect, listen = list(connect), list(listen)
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    for item in cfg:
        name, sep, value = item.partition(":")
        if not sep:
            raise ValueError(f"--cfg {item!r}: expected KEY:JSON5")
        conf.insert_json5(name, value)
    for name, value in SCOUTING_OFF.items():
        conf.insert_json5(name, value)
    return conf


def isolated_config() -> zenoh.Config:
    """A peer that talks to nothing outside its own process (for one-process runs)."""
    return build_config(cfg=["listen/endpoints:[]", "connect/endpoints:[]"])


def open_session(config=None, **overrides) -> zenoh.Session:
    """Open a session; `config` is a path or a ready zenoh.Config."""
    conf = config if isinstance(config, zenoh.Config) else build_config(config, **overrides)
    return zenoh.open(conf)


def add_session_args(parser: argparse.ArgumentParser) -> None:
    """The session options every carmi command shares."""
    g = parser.add_argument_group("zenoh session")
    g.add_argument("--zenoh-config", metavar="FILE", help="JSON5 Zenoh config to start from")
    g.add_argument("--mode", choices=["peer", "client", "router"], help="Zenoh mode")
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT")
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT")
    g.add_argument("--cfg", action="append", default=[], metavar="KEY:JSON5")
    g.add_argument("--robot", default=DEFAULT_ROBOT, help="robot name in every key")


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    return build_config(
        args.zenoh_config, mode=args.mode, connect=args.connect, listen=args.listen, cfg=args.cfg
    )
