"""Where ``autoserl train --task NAME`` finds its envs: task providers registered as entry points.

A provider is a module registered under the ``autoserl.tasks`` entry-point group (see
``pyproject.toml``) exposing ``TASKS`` (names), ``make_env(task, obs_mode="state", seed=None,
**options)`` and ``load_demo(task)``; optionally ``record_demos(task, n, seed)`` for methods that
start from several demonstrations, and ``make_planner(task, env)`` for the intervention moves.
The simulated benchmark and the kinematic cell register themselves this way, so the library
never imports them (DESIGN.md: nothing in ``autoserl/`` imports ``benchmark/`` or ``real/``).
"""

from __future__ import annotations

from functools import lru_cache
from importlib import import_module
from importlib.metadata import entry_points
from types import ModuleType
from typing import Any

GROUP = "autoserl.tasks"


@lru_cache(maxsize=1)
def _provider_paths() -> dict[str, str]:
    """Task name → provider module path, read from the installed entry points."""
    names: dict[str, str] = {}
    for ep in entry_points(group=GROUP):
        module = import_module(ep.value)
        for task in getattr(module, "TASKS", ()):
            names.setdefault(task, ep.value)
    return names


def task_names() -> list[str]:
    return list(_provider_paths())


def provider(task: str) -> ModuleType:
    paths = _provider_paths()
    if task not in paths:
        known = ", ".join(paths) or "none (is the project installed? run scripts/setup.sh)"
        raise ValueError(f"unknown task {task!r}; known tasks: {known}")
    return import_module(paths[task])


def make_env(task: str, **kwargs: Any):
    return provider(task).make_env(task, **kwargs)


def load_demo(task: str):
    return provider(task).load_demo(task)


def make_planner(task: str, env):
    """The task's motion planner for the intervention moves (``provider.make_planner``), or
    ``None`` when the provider has none (the interventions then follow straight paths)."""
    factory = getattr(provider(task), "make_planner", None)
    return factory(task, env) if factory is not None else None


def record_demos(task: str, n: int, seed: int):
    module = provider(task)
    if n == 1:
        return [module.load_demo(task)]
    record = getattr(module, "record_demos", None)
    if record is None:
        raise ValueError(f"task {task!r} ships one demonstration and cannot record {n}; pass "
                         f"demo files with --demo")
    return list(record(task, n, seed))
