"""Recording the one demonstration by teleoperation, replaying it, and suggesting its recover
points from the wrench and the progress into the target. These are the library functions behind
``autoserl record-demo`` and ``autoserl replay-demo``; they never prompt: confirmation belongs to
the command, before or after the run.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from autoserl.demo import Demonstration
from autoserl.errors import OperatorError
from real.interfaces import Teleop

__all__ = [
    "DemoAborted",
    "RecoverPointSuggestion",
    "ReplayLog",
    "record_demonstration",
    "replay_demonstration",
    "suggest_recover_points",
]


class DemoAborted(OperatorError, RuntimeError):
    """The operator aborted the demonstration, or it ended without success."""


def _stack(observations: list[dict]) -> dict[str, Any]:
    def rec(items: list[Any]):
        if isinstance(items[0], dict):
            return {k: rec([it[k] for it in items]) for k in items[0]}
        return np.stack([np.asarray(it) for it in items])

    return rec(observations)


def record_demonstration(env, teleop: Teleop, *, task: str, robot: str,
                         max_steps: int | None = None, idle_threshold: float = 1e-3,
                         recover_points: tuple[int, int] | None = None,
                         on_step: Callable[[int, dict], None] | None = None,
                         metadata: dict | None = None) -> Demonstration:
    """Teleoperate one successful episode through ``env`` and return it as a Demonstration.

    Each step reads ``teleop.action()`` and executes it with ``env.step`` — the same safety clip,
    period and faults as training. Idle steps before the operator first moves are executed but
    not recorded. The episode must end in success (the key or predicate the env uses; the
    teleop device's success button works when it is the env's key source); an abort or the
    step limit raises :class:`DemoAborted`. Recover points default to
    :func:`suggest_recover_points` on the recorded wrench.
    """
    obs, _ = env.reset()
    poses, actions, wrenches, observations, rewards = [], [], [], [obs], []
    limit = max_steps or getattr(getattr(env, "settings", None), "max_steps", 300)
    started = False
    info: dict = {}
    for step in range(limit):
        action = np.clip(np.asarray(teleop.action(), dtype=np.float32), -1.0, 1.0)
        if not started and np.max(np.abs(action)) <= idle_threshold:
            obs, _, terminated, truncated, info = env.step(np.zeros(6, dtype=np.float32))
            observations = [obs]
            if terminated or truncated:
                break
            continue
        started = True
        poses.append(np.asarray(obs["state"]["tcp_pose"], dtype=np.float64))
        wrenches.append(np.asarray(obs["state"]["tcp_wrench"], dtype=np.float64))
        actions.append(action)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        rewards.append(reward)
        if on_step is not None:
            on_step(step, info)
        if terminated or truncated:
            break
    if not info.get("success"):
        why = "aborted by the operator" if info.get("aborted") else "ended without success"
        raise DemoAborted(f"the demonstration {why} after {len(actions)} recorded steps")
    if len(actions) < 2:
        raise DemoAborted("the demonstration has fewer than 2 recorded steps")
    poses_a = np.asarray(poses)
    if recover_points is None:
        recover_points = suggest_recover_points(poses_a, np.asarray(wrenches)).recover_points
    meta = {"task": task, "robot": robot, "recorder": "teleop", **(metadata or {})}
    scale = env.scale
    return Demonstration(
        tcp_poses=poses_a, actions=np.asarray(actions), recover_points=recover_points,
        action_scale=(scale.translation, scale.rotation), observations=_stack(observations),
        rewards=np.asarray(rewards, dtype=np.float32), metadata=meta)


@dataclass
class ReplayLog:
    """What a replay measured: ``poses[i]`` before ``actions[i]``, the wrench there, the
    reached pose after the last action, and whether the env reported success."""

    poses: np.ndarray
    wrenches: np.ndarray
    final_pose: np.ndarray
    success: bool

    def per_step_lines(self) -> list[str]:
        return [f"{i:4d}  z={p[2]:+.4f} m  |F|={np.linalg.norm(w[:3]):6.2f} N  "
                f"F=({w[0]:+6.2f}, {w[1]:+6.2f}, {w[2]:+6.2f})"
                for i, (p, w) in enumerate(zip(self.poses, self.wrenches))]


def replay_demonstration(env, demo: Demonstration) -> ReplayLog:
    """Reset, then execute the demo's actions open loop, recording pose and wrench per step."""
    obs, _ = env.reset()
    poses, wrenches = [], []
    info: dict = {}
    for action in demo.actions:
        poses.append(np.asarray(obs["state"]["tcp_pose"], dtype=np.float64))
        wrenches.append(np.asarray(obs["state"]["tcp_wrench"], dtype=np.float64))
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    return ReplayLog(np.asarray(poses), np.asarray(wrenches),
                     np.asarray(obs["state"]["tcp_pose"], dtype=np.float64),
                     bool(info.get("success")))


@dataclass(frozen=True)
class RecoverPointSuggestion:
    rp0: int
    rp1: int
    contact_index: int | None
    reason: str

    @property
    def recover_points(self) -> tuple[int, int]:
        return (self.rp0, self.rp1)


def suggest_recover_points(tcp_poses: np.ndarray, wrenches: np.ndarray | None = None, *,
                           contact_force: float = 3.0, clearance: float = 0.01,
                           engage_depth: float = 0.003) -> RecoverPointSuggestion:
    """Recover points from a demo's poses and, when measured, its wrench (DESIGN.md).

    * contact: the first step whose force magnitude, minus its median over the first fifth of
      the demo (the sensor's bias), exceeds ``contact_force`` N for two steps running; without
      a wrench (or without contact) the last ``engage_depth`` + ``clearance`` of travel toward
      the final pose stands in for it;
    * ``rp0``: the last pose before contact at least ``clearance`` m from the contact pose — a
      safe, pre-contact point;
    * ``rp1``: the first pose after contact that has progressed ``engage_depth`` m further along
      the direction from the contact pose to the final pose — engaged, not the first touch —
      and never the last pose.
    """
    poses = np.asarray(tcp_poses, dtype=np.float64)
    n = len(poses)
    if n < 3:
        raise ValueError(f"need at least 3 poses to place recover points, got {n}")
    pos = poses[:, :3]
    final = pos[-1]
    contact = None
    reason = ""
    if wrenches is not None and len(wrenches):
        force = np.linalg.norm(np.asarray(wrenches, dtype=np.float64)[:, :3], axis=1)
        bias = float(np.median(force[: max(1, n // 5)]))
        above = (force - bias) > contact_force
        hits = np.flatnonzero(above[:-1] & above[1:])
        if hits.size:
            contact = int(hits[0])
            reason = (f"contact at step {contact}: |F| {force[contact]:.1f} N "
                      f"(bias {bias:.1f} N, threshold {contact_force} N)")
    if contact is None:
        remaining = np.linalg.norm(pos - final, axis=1)
        near = np.flatnonzero(remaining <= engage_depth + clearance)
        contact = int(near[0]) if near.size else n - 2
        reason = (f"no contact in the wrench; using the pose {engage_depth + clearance:.3f} m "
                  f"from the final pose (step {contact}) as contact")
    c = pos[contact]
    far = np.flatnonzero(np.linalg.norm(pos[:contact + 1] - c, axis=1) >= clearance)
    rp0 = int(far[-1]) if far.size else 0
    direction = final - c
    length = float(np.linalg.norm(direction))
    rp1 = None
    if length > 1e-9:
        progress = (pos - c) @ (direction / length)
        later = np.flatnonzero((np.arange(n) > contact) & (progress >= engage_depth))
        if later.size:
            rp1 = int(later[0])
    if rp1 is None:
        rp1 = min(contact + 1, n - 2)
    rp1 = min(rp1, n - 2)
    if rp1 <= rp0:
        rp1 = min(rp0 + 1, n - 1)
    if rp1 <= rp0:
        rp0 = max(0, rp1 - 1)
    return RecoverPointSuggestion(rp0, rp1, contact, reason)
