"""How much of the task has the policy learned? Its success when it takes over along the demo.

An evaluation from the reset pose says only whether the policy does the whole task. A policy
trained under interventions may have learned the end of it and never the approach, because the
interventions always carried it there. A *takeover profile* tells these apart: for each demo index
``k``, every episode resets as the evaluation does, replays the demo's ``actions[:k]`` open loop
(as the safety recovery replays a segment), then the policy acts, deterministic and without
intervention, until success or the episode's end. ``k = 0`` is the evaluation itself.

The replay alone is the control: the same episodes with the policy replaced by zero actions
after ``k`` steps say what the replayed prefix achieves without the policy (the arm holds the last
target). A point where the policy succeeds and the control does not is a stretch of the task the
policy does itself.

``autoserl takeover RUN`` prints the profile of a run's checkpoint.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from autoserl.demo import Demonstration
from autoserl.evaluation import episode_seed, finite_mean, require_no_intervention

__all__ = ["TakeoverPoint", "default_takeover_indices", "takeover_profile"]


@dataclass
class TakeoverPoint:
    """Outcome of the episodes that hand over to the policy at demo index ``index``."""

    index: int
    episodes: int
    successes: int = 0
    #: the same episodes with zero actions after the replayed prefix
    control_successes: int = 0
    #: per episode, the task's ``info["progress"]`` (m) at the end (NaN for an env without it)
    final_progress: list[float] = field(default_factory=list)

    @property
    def mean_final_progress(self) -> float:
        return finite_mean(self.final_progress)

    def to_dict(self) -> dict:
        return {"index": self.index, "episodes": self.episodes, "successes": self.successes,
                "control_successes": self.control_successes,
                "mean_final_progress": (None if not np.isfinite(self.mean_final_progress)
                                        else round(self.mean_final_progress, 5))}

    def __str__(self) -> str:
        text = (f"from demo index {self.index:3d}: {self.successes}/{self.episodes} "
                f"(replay then zero actions: {self.control_successes}/{self.episodes})")
        if np.isfinite(self.mean_final_progress):
            text += f", final progress {self.mean_final_progress * 1000:.1f} mm"
        return text


def default_takeover_indices(demo: Demonstration) -> list[int]:
    """The reset, halfway to ``rp0``, ``rp0``, halfway to ``rp1``, ``rp1``: where the recovery's
    segment starts and ends, and the approach before it."""
    rp0, rp1 = demo.recover_points
    return sorted({0, rp0 // 2, rp0, (rp0 + rp1) // 2, rp1})


def _run_episode(env: Any, seed: int, prefix: np.ndarray,
                 policy: Callable[[Any], np.ndarray] | None) -> tuple[bool, float]:
    """One episode: ``prefix`` actions open loop, then ``policy`` (zeros if None)."""
    obs, _ = env.reset(seed=seed)
    info: dict = {}
    done = False
    for action in prefix:
        obs, _, terminated, truncated, info = env.step(np.asarray(action, dtype=np.float32))
        if terminated or truncated:
            done = True
            break
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    while not done:
        action = policy(obs) if policy is not None else zero
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    return bool(info.get("success")), float(info.get("progress", float("nan")))


def takeover_profile(
    policy: Callable[[Any], np.ndarray],
    env: Any,
    demo: Demonstration,
    indices: Sequence[int] | None = None,
    episodes: int = 20,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> list[TakeoverPoint]:
    """The policy's success when it takes over after ``demo.actions[:k]``, for each ``k`` in
    ``indices`` (default :func:`default_takeover_indices`), ``episodes`` episodes each, with the
    evaluation's per-episode reset seeds; plus the zero-action control of the same episodes.

    ``env`` must be an env without an enabled intervention wrapper (as for evaluation).
    ``progress(done, total)`` is called after each episode."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    require_no_intervention(env, "a takeover profile")
    n = len(demo.actions)
    indices = default_takeover_indices(demo) if indices is None else [int(k) for k in indices]
    bad = [k for k in indices if not 0 <= k <= n]
    if bad:
        raise ValueError(f"takeover indices must lie in 0..{n} (the demo has {n} actions), "
                         f"got {bad}")
    total, done = 2 * episodes * len(indices), 0
    points = []
    for k in indices:
        point = TakeoverPoint(k, episodes)
        prefix = demo.actions[:k]
        for ep in range(episodes):
            s = episode_seed(seed, ep)
            success, final = _run_episode(env, s, prefix, policy)
            point.successes += int(success)
            point.final_progress.append(final)
            point.control_successes += int(_run_episode(env, s, prefix, None)[0])
            done += 2
            if progress is not None:
                progress(done, total)
        points.append(point)
    return points
