"""Per-step cost of the intervention controller on a 300-point demo.

Run: ``python -m benchmark.speed_intervention [--steps N]``. Prints microseconds per
``AutoIntervention.step`` call for the situations a training run meets: following the demo (no
intervention), a standing robot pulled along by the window, and a jam that triggers recovery.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from autoserl.demo import Demonstration
from autoserl.intervention import AutoIntervention, InterventionConfig
from autoserl.pose import action_between, apply_action


def helix_demo(n: int = 300, scale=(0.01, 0.06)) -> Demonstration:
    """A 300-pose demo: a descending helix that ends in a straight insertion."""
    t = np.linspace(0.0, 1.0, n)
    pos = np.stack([0.03 * np.cos(6 * t) * (1 - t), 0.03 * np.sin(6 * t) * (1 - t),
                    0.15 * (1 - t) - 0.01], axis=1)
    poses = np.concatenate([pos, np.tile([1.0, 0, 0, 0], (n, 1))], axis=1)
    actions = np.zeros((n, 6), dtype=np.float32)
    actions[:-1] = np.clip([action_between(a, b, scale) for a, b in zip(poses[:-1], poses[1:])],
                           -1, 1)
    return Demonstration(poses, actions, recover_points=(200, 260), action_scale=scale)


def time_scenario(demo: Demonstration, poses_fn, steps: int) -> float:
    ctl = AutoIntervention(demo, InterventionConfig(termination=False))
    ctl.reset()
    pose = demo.tcp_poses[0].copy()
    t0 = time.perf_counter()
    for i in range(steps):
        d = ctl.step(pose)
        pose = poses_fn(i, pose, d)
        if i % 300 == 299:
            ctl.reset()
            pose = demo.tcp_poses[0].copy()
    return (time.perf_counter() - t0) / steps * 1e6


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=30_000)
    args = parser.parse_args(argv)
    demo = helix_demo()
    scale = demo.action_scale

    def follow(i, pose, d):
        return demo.tcp_poses[min(i % 300 + 1, len(demo) - 1)]

    def stand(i, pose, d):
        return apply_action(pose, d.action, scale) if d.action is not None else pose

    jam = demo.tcp_poses[230].copy()
    jam[0] += 0.004

    def jammed(i, pose, d):
        return apply_action(pose, d.action, scale) if d.kind == "recovery" else jam

    print(f"AutoIntervention.step on a {len(demo)}-point demo, {args.steps} steps per scenario")
    print(f"{'scenario':<28}{'µs/step':>10}")
    for name, fn in [("following the demo", follow), ("standing (window moves)", stand),
                     ("jammed (recoveries)", jammed)]:
        print(f"{name:<28}{time_scenario(demo, fn, args.steps):>10.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
