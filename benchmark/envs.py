"""``make_env`` / ``load_demo``: the simulated tasks under the DESIGN.md names.

Example::

    import benchmark
    env = benchmark.make_env("plug_insertion", obs_mode="state", seed=0)
    obs, info = env.reset()
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    demo = benchmark.load_demo("plug_insertion")   # autoserl.demo.Demonstration
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from autoserl.demo import Demonstration
from benchmark.demos import demo_path
from benchmark.tasks import TASK_CLASSES, task_class

__all__ = ["TASKS", "load_demo", "make_env", "record_demos", "scene_description"]

#: The tasks ``make_env`` builds, in DESIGN.md's order.
TASKS: tuple[str, ...] = tuple(TASK_CLASSES)


def make_env(task: str, obs_mode: str = "state", seed: int | None = None,
             **options: Any) -> gym.Env:
    """The task ``task`` as a numpy, unbatched gymnasium env keeping the DESIGN.md contract
    (no intervention wrapper). ``obs_mode``: ``"state"`` or ``"image"``. ``seed`` seeds the first
    reset. Tasks: ``plug_insertion``, ``usb_insertion`` (Franka), ``tape_hanging``,
    ``hanger_hanging``, ``spoon_hanging``, ``drawer_opening`` (UR5 + Inspire hand).
    ``options`` go to :class:`benchmark.tasks.contract.InsertionEnv` (``noise``,
    ``jitter``, ``positional_variation``, ``position_range``, ``max_episode_steps``,
    ``image_size``, ``render_backend``, ``render_mode``, ``planner``, ``reference_start``).

    Raises:
        ValueError: an unknown task (the message lists the valid names) or option.
        RuntimeError: ``obs_mode="image"`` without a render device (the message says how to
            install one).
    """
    cls = task_class(task)
    from benchmark.tasks.contract import InsertionEnv

    try:
        return InsertionEnv(cls, obs_mode=obs_mode, seed=seed, **options)
    except TypeError as exc:
        raise ValueError(f"make_env({task!r}): {exc}") from None


def load_demo(task: str) -> Demonstration:
    """The shipped demonstration of ``task`` (with its recover points and observations)."""
    task_class_name = TASK_CLASSES.get(task)
    if task_class_name is None:
        raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(sorted(TASK_CLASSES))}")
    path = demo_path(task)
    if not path.is_file():
        raise ValueError(f"no demonstration shipped for {task!r} at {path}; record one with "
                         f"`autoserl-bench demo record {task}`")
    return Demonstration.load(path)


def scene_description(task: str):
    """The engine-neutral scene of ``task`` as an :class:`autoserl.scene.SceneDescription`
    (fixtures, held object and grasp, hand; success region and safety box in ``metadata``)."""
    return task_class(task).scene_description()


def record_demos(task: str, n: int, seed: int) -> list[Demonstration]:
    """``n`` demonstrations of ``task`` by the scripted expert, seeds ``seed, seed + 1, ...``
    (for the baselines that start from several demos; ~5 s each)."""
    task_class(task)
    from benchmark.demos.record import record_demo

    return [record_demo(task, seed=seed + i) for i in range(int(n))]


def make_planner(task: str, env: gym.Env, seed: int | None = 0):
    """The OMPL planner of ``task`` (its scene description, its env's safety box) that the
    trainer hands the interventions."""
    from benchmark.recovery_planning import make_planner as build

    return build(task, env, seed=seed)
