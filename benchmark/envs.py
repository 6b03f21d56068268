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
import numpy as np

from autoserl.demo import Demonstration
from autoserl.tasks import check_env_options
from benchmark.demos import demo_path
from benchmark.tasks import TASK_CLASSES, task_class

__all__ = ["TASKS", "load_demo", "make_env", "make_eval_env", "physics", "record_demos",
           "scene_description", "unrecorded_physics"]

#: The tasks ``make_env`` builds, in DESIGN.md's order.
TASKS: tuple[str, ...] = tuple(TASK_CLASSES)

#: The physics a task ran with before run configs recorded it (``run_config.json``'s
#: ``physics``, from 2026-12-24), where that is not today's default: USB insertion had PhysX's
#: persistent contact manifolds on until commit 4c602b7.
UNRECORDED_PHYSICS: dict[str, dict[str, Any]] = {"usb_insertion": {"enable_pcm": True}}


def make_env(task: str, obs_mode: str = "state", seed: int | None = None,
             **options: Any) -> gym.Env:
    """The task ``task`` as a numpy, unbatched gymnasium env keeping the DESIGN.md contract
    (no intervention wrapper). ``obs_mode``: ``"state"`` or ``"image"``. ``seed`` seeds the first
    reset. Tasks: ``plug_insertion``, ``usb_insertion`` (Franka), ``tape_hanging``,
    ``hanger_hanging``, ``spoon_hanging``, ``drawer_opening`` (UR5 + Inspire hand).
    ``options`` go to :class:`benchmark.tasks.contract.InsertionEnv` (``imperfections``,
    ``noise``, ``jitter``, ``positional_variation``, ``position_range``, ``max_episode_steps``,
    ``image_size``, ``render_backend``, ``render_mode``, ``planner``, ``reference_start``,
    ``deterministic_resets``, ``clutter``, ``enable_pcm``).

    ``clutter`` (default ``True``): the fixtures around the target — the outlet box's rim and
    neighbouring outlets, the USB hub's walls and neighbouring ports, the hook rack's other
    hooks, the cabinet's face frame (each task's docstring gives the sizes) — built from their
    CoACD parts and in the task's scene description; ``False`` gives exactly the scene without
    them. ``info["clutter_contact"]`` / ``info["clutter_contacts"]`` report touching them.

    ``imperfections`` — the real cell's imperfections, on by default (all but the command
    latency) and applied at every reset and step, evaluation included
    (:class:`benchmark.tasks.imperfections.CellImperfections`; ``"off"``: the ideal cell, exactly
    as before they existed; ``"legacy"``: reset error and Gaussian noise only, the cell the
    shipped demos were recorded in; a dict changes single fields, e.g.
    ``{"grasp_variation": False}``):

    - ``reset_translation`` 2 mm, ``reset_rotation`` 0.5°: where a compliant arm returning home
      settles (uniform per axis; about a random axis).
    - ``sensor_noise``: Gaussian, 0.1 mm / 1 mrad on ``tcp_pose``, 1 mm/s / 0.01 rad/s on
      ``tcp_vel``, 0.5 N / 0.02 N·m on ``tcp_wrench`` (the Franka's torque-based wrench
      estimate), 0.005 on ``hand`` (5 of the Inspire hand's 1000 angle counts), 0.1 mm of width
      on ``gripper``.
    - ``wrench_drift``: a force-torque bias, 0.2 N / 0.005 N·m left after taring at each reset,
      then an Ornstein–Uhlenbeck drift of 0.3 N / 0.01 N·m RMS per minute (strain-gauge and
      joint-torque estimates drift a few tenths of a newton per minute as the arm warms),
      bounded at 1.5 N / 0.05 N·m.
    - ``command_latency`` 0 s (off): seconds before a commanded target reaches the impedance
      controller; ``0.1`` is one control period (the target commanded at step ``t`` drives the
      arm from step ``t + 1``, the first step holds the start). Off because it must match the
      demonstration's: the shipped demos were recorded with none, and the recovery replays
      their actions open loop — measured, 20 ms already leaves the plug's replay 18 mm short
      and the interventions at 8/20 on the plug; record demos with it on to use it.
    - ``grasp_variation`` (Franka Hand) / ``hand_grasp_variation`` (Inspire hand): the held
      object's seat in the hand, re-drawn every episode (the grasp's fixed joint moves; success
      is evaluated on the object's true pose): ±1 mm along the pads, ±0.5 mm along the
      approach axis, ±1° about the closing axis for the parallel gripper (a part picked again
      from a tray or jig with a millimetre of play; the pads centre it across them, not along
      them); ±1.5 mm across the palm,
      ±1 mm along the approach axis, ±2° about it for the five-finger hand (a power grasp
      seats an object within its fingers' compliance).

    ``noise=False`` makes every reading exact, ``jitter=False`` removes the reset error (the
    older switches, applied on top of ``imperfections``).

    Raises:
        ValueError: an unknown task (the message lists the valid names) or option.
        RuntimeError: ``obs_mode="image"`` without a render device (the message says how to
            install one).
    """
    cls = task_class(task)
    from benchmark.tasks.contract import InsertionEnv

    check_env_options(task, InsertionEnv.__init__, options,
                      supplied=("task_cls", "obs_mode", "seed"))
    return InsertionEnv(cls, obs_mode=obs_mode, seed=seed, **options)


def make_eval_env(task: str, obs_mode: str = "state", seed: int | None = None,
                  **options: Any) -> gym.Env:
    """:func:`make_env` with ``deterministic_resets=True`` unless ``options`` say otherwise: the
    PhysX scene is rebuilt at every reset, so an evaluation episode depends only on its reset
    seed and the policy, not on the episodes played before it or on another env stepping in
    the same process. Measured on plug insertion: one policy on the same 50 reset seeds scored
    20/50 in its training run's final evaluation and 11/50 evaluated again from the checkpoint,
    on envs built without it. The rebuild costs about 0.2 s a reset."""
    options.setdefault("deterministic_resets", True)
    return make_env(task, obs_mode=obs_mode, seed=seed, **options)


def physics(task: str, **options: Any) -> dict[str, Any]:
    """The simulator settings that tell two cells of ``task`` apart and that ``make_env(task,
    **options)`` gets, resolved: ``enable_pcm`` (PhysX's persistent contact manifolds; each
    task has its default, the option of that name overrides it). ``make_env(task,
    **physics(task, **options), **options)`` builds the same cell as ``make_env(task,
    **options)``, whatever the task's defaults become later."""
    pcm = options.get("enable_pcm")
    return {"enable_pcm": bool(task_class(task).enable_pcm if pcm is None else pcm)}


def unrecorded_physics(task: str, **options: Any) -> dict[str, Any]:
    """:func:`physics` for a run config written before run configs recorded it: the task's
    defaults of that time (:data:`UNRECORDED_PHYSICS`), under the run's own options."""
    return physics(task, **{**UNRECORDED_PHYSICS.get(task, {}), **options})


def load_demo(task: str, obs_mode: str = "state") -> Demonstration:
    """The shipped demonstration of ``task`` (with its recover points and observations).

    ``obs_mode="image"`` adds the wrist images the image-mode learner needs: the shipped demo
    holds state observations only (images would be ~10 MB each), so it is recorded again by the
    same scripted expert, seed and cell (the recording is deterministic) with the cameras on —
    about a minute on the CPU renderer — and checked to take exactly the shipped actions."""
    task_class_name = TASK_CLASSES.get(task)
    if task_class_name is None:
        raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(sorted(TASK_CLASSES))}")
    path = demo_path(task)
    if not path.is_file():
        raise ValueError(f"no demonstration shipped for {task!r} at {path}; record one with "
                         f"`autoserl-bench demo record {task}`")
    shipped = Demonstration.load(path)
    if obs_mode == "state":
        return shipped
    if obs_mode != "image":
        raise ValueError(f"obs_mode must be 'state' or 'image', got {obs_mode!r}")
    from benchmark.demos.record import record_demo

    meta = shipped.metadata
    options = dict(meta.get("env_options", {}))
    options.setdefault("imperfections", "legacy")  # the cell the shipped demos come from
    demo = record_demo(task, seed=meta.get("seed"), obs_mode="image", **options)
    if len(demo) != len(shipped) or not np.allclose(demo.actions, shipped.actions, atol=1e-6):
        raise RuntimeError(f"{task}: recording the shipped demo again with images did not "
                           f"reproduce it ({len(demo)} vs {len(shipped)} steps); record an image "
                           f"demo with `autoserl-bench demo record {task} --images` and pass it "
                           f"with --demo")
    return demo


def scene_description(task: str, clutter: bool = True):
    """The engine-neutral scene of ``task`` as an :class:`autoserl.scene.SceneDescription`
    (fixtures — with the clutter around the target unless ``clutter=False`` —, held object and
    grasp, hand; success region and safety box in ``metadata``)."""
    return task_class(task).scene_description(clutter=clutter)


def record_demos(task: str, n: int, seed: int, obs_mode: str = "state"
                 ) -> list[Demonstration]:
    """``n`` demonstrations of ``task`` by the scripted expert, seeds ``seed, seed + 1, ...``
    (for the baselines that start from several demos; ~5 s each in state mode)."""
    task_class(task)
    from benchmark.demos.record import record_demo

    return [record_demo(task, seed=seed + i, obs_mode=obs_mode) for i in range(int(n))]


def make_planner(task: str, env: gym.Env, seed: int | None = 0):
    """The OMPL planner of ``task`` (its scene description, its env's safety box) that the
    trainer hands the interventions."""
    from benchmark.recovery_planning import make_planner as build

    return build(task, env, seed=seed)
