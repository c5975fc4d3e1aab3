"""The depthcam service's shell: a depth camera driver (drivers.py) on a SourceShell.

`python -m services.depthcam [--driver kinect2|openni2|replay] [--replay PATH] [--config FILE]`.
A missing SDK or camera is one error line naming what to install or plug in, exit 2.
"""

from __future__ import annotations

import argparse

from services.common.launch import params_file
from services.common.params import load_params
from services.common.source import SourceShell
from services.depthcam.drivers import make_driver
from services.depthcam.logic import Logic


def depthcam_params(args: argparse.Namespace | None) -> dict:
    """Shipped defaults, the --config file's [params], then --driver / --replay."""
    params = load_params("depthcam", params_file(getattr(args, "config", None)))
    if getattr(args, "driver", None):
        params["driver"] = args.driver
    if getattr(args, "replay", None):
        params["driver"], params["replay_path"] = "replay", args.replay
    return params


def make_shell(session, args: argparse.Namespace | None = None, *, driver=None, **kw):
    kw.pop("realtime", None)  # a source is free-running whatever the launcher says
    params = depthcam_params(args)
    source = driver if driver is not None else make_driver(params)
    return SourceShell(session, "depthcam", Logic(params), source, **kw)


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--driver", choices=["kinect2", "openni2", "replay"], help="(default: config)"
    )
    parser.add_argument(
        "--replay", metavar="PATH", help="play recorded frames (sets --driver replay)"
    )
