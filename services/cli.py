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
)
OPTIONAL = (
    "services.tools.calibrate",
    "services.tools.decider_cli",
    "services.tools.results",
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
    from services.common.files import FileRefused

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FileRefused as e:  # a file handed over that is not what it claims: one line
        print(f"carmi: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
