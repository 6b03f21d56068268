"""``autoserl-bench``: the simulated benchmark's command line.

Each subcommand lives in its own module under ``benchmark/commands/`` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (called with the parsed args,
returning an exit code).
"""

from __future__ import annotations

import sys

from autoserl.cli_base import build_parser as _build
from autoserl.cli_base import run

# Modules under benchmark/commands/, one subcommand (or group) each.
COMMAND_MODULES = [
    "interventions",
    "assets",
    "demo",
    "speed",
    "plan",
    "run",
]


def build_parser():
    return _build("autoserl-bench",
                  "AutoSERL's simulated benchmark: tasks, demos, interventions and experiments.",
                  "benchmark.commands", COMMAND_MODULES)


def main(argv: list[str] | None = None) -> int:
    return run(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
