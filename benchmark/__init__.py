"""AutoSERL's simulated benchmark: the tasks, their demos, the methods and the experiments.

``benchmark.make_env``, ``benchmark.load_demo`` and ``benchmark.TASKS`` (DESIGN.md names) are
imported lazily from :mod:`benchmark.envs`, so ``import benchmark`` stays cheap (ManiSkill takes
seconds to import).
"""

from __future__ import annotations

__all__ = ["TASKS", "load_demo", "make_env", "make_eval_env", "make_planner", "scene_description"]


def __getattr__(name: str):
    if name in __all__:
        from benchmark import envs

        return getattr(envs, name)
    raise AttributeError(f"module 'benchmark' has no attribute {name!r}")
