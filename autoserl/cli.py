"""``autoserl``: the library's command line (demonstrations now; training and evaluation join it).

Each subcommand lives in ``autoserl/commands/<name>.py`` with ``register(subparsers)``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from autoserl import __version__

COMMAND_MODULES = [
    "demo",
    "train",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="autoserl", description="AutoSERL: robot RL from a single demonstration.")
    parser.add_argument("--version", action="version", version=f"autoserl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"autoserl.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except ValueError as exc:
        print(f"autoserl: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
