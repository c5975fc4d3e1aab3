"""`carmi`: one command for every job (run `carmi --help`)."""

import argparse
import importlib
import sys

# subcommand modules, each with add_parser(subparsers); imported lazily so that one broken
# or slow part never stops the others' commands
COMMANDS = (
    "services.common.cli",
    "services.referee.cli",
    "services.tools.bench.cli",
    "services.tools.chaos",
)
OPTIONAL = (
    "services.tools.calibrate",
    "services.tools.decider_cli",
    "services.ops.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="carmi", description="CARMI human-following navigation stack"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS + OPTIONAL:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if name in OPTIONAL and e.name == name:
                continue
            raise
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
