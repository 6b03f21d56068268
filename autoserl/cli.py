"""``autoserl``: the library's command line — demonstrations, training, evaluation.

Each subcommand lives in ``autoserl/commands/<name>.py`` with ``register(subparsers)``.
"""

from __future__ import annotations

import sys

from autoserl import __version__
from autoserl.cli_base import build_parser as _build
from autoserl.cli_base import run

COMMAND_MODULES = [
    "demo",
    "robot",
    "train",
]


def build_parser():
    return _build("autoserl", "AutoSERL: robot RL from a single demonstration.",
                  "autoserl.commands", COMMAND_MODULES, version=__version__)


def main(argv: list[str] | None = None) -> int:
    return run(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
