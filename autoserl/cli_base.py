"""The command-line skeleton ``autoserl`` and ``autoserl-bench`` share: one module per
subcommand exposing ``register(subparsers)``, which sets ``func`` (args → exit code)."""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

from autoserl.errors import OperatorError


def build_parser(prog: str, description: str, package: str, modules: Sequence[str],
                 version: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=description)
    if version:
        parser.add_argument("--version", action="version", version=f"{prog} {version}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in modules:
        importlib.import_module(f"{package}.{name}").register(sub)
    return parser


def run(parser: argparse.ArgumentParser, argv: list[str] | None = None) -> int:
    """Parse, dispatch, and turn bad input (``ValueError``) into a one-line error, exit 2, and a
    failure at the robot (:class:`~autoserl.errors.OperatorError`) into one line, exit 1."""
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
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    except OperatorError as exc:
        print(f"{parser.prog}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
