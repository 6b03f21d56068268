"""Where ``autoserl train --task NAME`` finds its envs: task providers registered as entry points.

A provider is a module registered under the ``autoserl.tasks`` entry-point group (see
``pyproject.toml``) exposing ``TASKS`` (names), ``make_env(task, obs_mode="state", seed=None,
**options)`` and ``load_demo(task)``; optionally ``record_demos(task, n, seed)`` for methods that
start from several demonstrations, ``make_planner(task, env)`` for the intervention moves, and
``make_eval_env(task, **kwargs)`` for an evaluation env whose episodes depend only on their
reset seeds and the policy (when ``make_env``'s do not); ``physics(task, **options)`` for the
simulator settings a run records (:func:`physics`), with ``unrecorded_physics(task, **options)``
for run configs written before it did.
``make_env`` should reject an option it does not know with :func:`check_env_options`.
The simulated benchmark and the kinematic cell register themselves this way, so the library
never imports them (DESIGN.md: nothing in ``autoserl/`` imports ``benchmark/`` or ``real/``).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Iterable, Mapping
from functools import lru_cache
from importlib import import_module
from importlib.metadata import entry_points
from types import ModuleType
from typing import Any

from autoserl.demo import Demonstration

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


def make_eval_env(task: str, **kwargs: Any):
    """The env to evaluate on: ``provider.make_eval_env`` where the provider has one (an env
    whose episodes depend only on their reset seeds, so an evaluation can be repeated from a
    checkpoint), else ``make_env``."""
    factory = getattr(provider(task), "make_eval_env", None)
    return factory(task, **kwargs) if factory is not None else make_env(task, **kwargs)


def load_demo(task: str, obs_mode: str = "state"):
    """The task's demonstration; ``obs_mode="image"`` with the wrist images the image-mode
    learner needs in its demo buffer."""
    module = provider(task)
    if obs_mode == "state":
        return module.load_demo(task)
    return _with_obs_mode(module.load_demo, task, obs_mode)


def make_planner(task: str, env):
    """The task's motion planner for the intervention moves (``provider.make_planner``), or
    ``None`` when the provider has none (the interventions then follow straight paths)."""
    factory = getattr(provider(task), "make_planner", None)
    return factory(task, env) if factory is not None else None


def record_demos(task: str, n: int, seed: int, obs_mode: str = "state"):
    """``n`` demonstrations: the shipped one for ``n == 1``, else the provider's recordings
    (seeds ``seed, seed + 1, ...``)."""
    module = provider(task)
    if n == 1:
        return [load_demo(task, obs_mode)]
    record = getattr(module, "record_demos", None)
    if record is None:
        raise ValueError(f"task {task!r} ships one demonstration and cannot record {n}; pass "
                         f"demo files with --demo")
    if obs_mode == "state":
        return list(record(task, n, seed))
    return list(_with_obs_mode(record, task, obs_mode, n, seed))


def run_demos(config: Mapping[str, Any], obs_mode: str | None = None) -> list[Demonstration]:
    """The demonstrations a run config (``run_config.json``) trains from: its ``demo_files``,
    else the task's :func:`record_demos` with the run's ``num_demos`` and seed. The first drove
    the run's interventions. ``obs_mode`` defaults to the run's; a reader that needs only the
    poses passes ``"state"`` and renders nothing."""
    if config.get("demo_files"):
        return [Demonstration.load(p) for p in config["demo_files"]]
    return record_demos(config["task"], config["num_demos"], config["train"]["seed"],
                        obs_mode=obs_mode or config.get("obs_mode", "state"))


def physics(task: str, env_options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The simulator settings ``make_env(task, **env_options)`` resolves that set one cell of
    the task apart from another (PhysX's contact manifolds, for the benchmark): a run config
    records them, so a run keeps its physics when a task's default changes. Empty where the
    provider has no ``physics``."""
    factory = getattr(provider(task), "physics", None)
    return dict(factory(task, **dict(env_options or {}))) if factory is not None else {}


def run_physics(config: Mapping[str, Any]) -> dict[str, Any]:
    """The physics a run config's env is built with: its ``physics``; for a config written
    before run configs recorded it, the provider's ``unrecorded_physics`` (what the task ran
    with then). Empty for a robot run and for a provider without either."""
    if config.get("robot"):
        return {}
    if "physics" in config:
        return dict(config["physics"] or {})
    module = provider(config["task"])
    factory = getattr(module, "unrecorded_physics", None) or getattr(module, "physics", None)
    if factory is None:
        return {}
    return dict(factory(config["task"], **dict(config.get("env_options") or {})))


def run_env_kwargs(config: Mapping[str, Any]) -> dict[str, Any]:
    """The keyword arguments ``make_env(config["task"], ...)`` builds a run config's cell with:
    its observation mode, its physics (:func:`run_physics`) and its ``env_options``."""
    return {"obs_mode": config.get("obs_mode", "state"), **run_physics(config),
            **dict(config.get("env_options") or {})}


def check_env_options(task: str, factory: Callable[..., Any], options: Mapping[str, Any],
                      supplied: Iterable[str] = ()) -> None:
    """Raise a ``ValueError`` naming every key of ``options`` that ``factory`` does not take as a
    keyword, with the ones it does; ``supplied`` are the parameters ``make_env`` fills itself.

    Providers call this before building the env rather than turning the constructor's
    ``TypeError`` into bad input: a ``TypeError`` raised inside a working constructor is a bug and
    must surface as one, not as a complaint about the user's options."""
    params = inspect.signature(factory).parameters.values()
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return
    valid = sorted(p.name for p in params
                   if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
                   and p.name not in set(supplied) | {"self"})
    unknown = sorted(set(options) - set(valid))
    if unknown:
        names = ", ".join(repr(name) for name in unknown)
        raise ValueError(f"make_env({task!r}): unknown option{'s' * (len(unknown) > 1)} {names}; "
                         f"valid options: {', '.join(valid)}")


def _with_obs_mode(fn, task: str, obs_mode: str, *args: Any):
    try:
        return fn(task, *args, obs_mode=obs_mode)
    except TypeError as exc:
        if "obs_mode" not in str(exc):
            raise
        raise ValueError(f"the provider of {task!r} gives no {obs_mode!r} demonstrations; record "
                         f"one in that mode and pass it with --demo") from None
