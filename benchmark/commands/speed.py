"""``autoserl-bench speed TASK``: env steps per second in state mode and image mode.

Random actions in ``[-1, 1]``, episodes reset as they end (the reset time counts), one env in one
process; torch is limited to one thread, and PhysX runs on the calling thread (no worker
threads), so state mode uses one CPU core. Image mode renders the two wrist cameras (SAPIEN on
Vulkan; on a CPU-only machine through Mesa's lavapipe, which uses its own threads).
"""

from __future__ import annotations

import argparse
import os
import time


def register(subparsers: argparse._SubParsersAction) -> None:
    from benchmark.tasks import TASK_CLASSES

    parser = subparsers.add_parser("speed", help="measure env steps per second (state, image)")
    parser.add_argument("task", help=f"task ({', '.join(TASK_CLASSES)})")
    parser.add_argument("--steps", type=int, default=1000, help="state-mode steps to time")
    parser.add_argument("--image-steps", type=int, default=50, help="image-mode steps to time")
    parser.add_argument("--modes", default="state,image",
                        help="comma-separated modes to measure (state, image)")
    parser.add_argument("--seed", type=int, default=0)
    parser.set_defaults(func=run)


def measure(task: str, obs_mode: str, steps: int, seed: int = 0) -> dict:
    """``{"steps_per_s", "steps", "seconds", "make_s", "episodes"}`` for ``steps`` random steps."""
    import numpy as np

    from benchmark.envs import make_env

    t0 = time.perf_counter()
    env = make_env(task, obs_mode=obs_mode, seed=seed)
    make_s = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    try:
        env.reset()
        for _ in range(3):  # warm-up (first contact queries, caches)
            env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        env.reset()
        episodes = 1
        start = time.perf_counter()
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
            if terminated or truncated:
                env.reset()
                episodes += 1
        seconds = time.perf_counter() - start
    finally:
        env.close()
    return {"steps_per_s": steps / seconds, "steps": steps, "seconds": seconds,
            "make_s": make_s, "episodes": episodes}


def run(args: argparse.Namespace) -> int:
    import torch

    from benchmark.tasks import task_class

    task_class(args.task)  # unknown names: a clear error
    torch.set_num_threads(1)
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    for mode in modes:
        if mode not in ("state", "image"):
            raise ValueError(f"unknown mode {mode!r}; use state and/or image")
    cls = task_class(args.task)
    print(f"{args.task}: physics {cls.sim_freq} Hz, control {cls.control_freq} Hz "
          f"({cls.sim_freq // cls.control_freq} substeps per step), random actions, "
          f"{os.cpu_count()} CPUs visible")
    status = 0
    for mode in modes:
        steps = args.steps if mode == "state" else args.image_steps
        if mode == "image":
            from benchmark.tasks.contract import render_device_problem

            problem = render_device_problem()
            if problem is not None:
                print(f"  image: not measured: {problem}")
                status = 1
                continue
        r = measure(args.task, mode, steps, args.seed)
        print(f"  {mode:5s}: {r['steps_per_s']:8.1f} env steps/s  ({r['steps']} steps, "
              f"{r['episodes']} episodes, {r['seconds']:.1f} s; env made in {r['make_s']:.1f} s)")
    return status
