"""The simulated human of HIL-SERL: a scripted corrective teleoperator, a stand-in for a person.

It watches the robot like an operator at the SpaceMouse and takes over in the situations the
paper's §3.2 lists, after a human's reaction delay and within a limited attention budget:

* **drifting away** — the TCP is more than ``drift_distance`` from the demonstrated path: it
  steers back onto the path a few demo points ahead of the nearest one;
* **oscillating in a local optimum / jammed** — no progress along the demonstration for
  ``stall_steps`` steps: it backs off ``backoff`` demo points and re-approaches along the demo.

It hands control back once the correction is done (within ``handback_distance`` or blocked), or
when its attention budget for the episode runs out. Its steps are reported like the library's
interventions (``info["intervention"] = "human"``, ``info["intervene_action"]``), so the shared
trainer stores them in both buffers. This is a model of a person, not a person: it is never
tired, never late beyond ``reaction_steps``, and only knows the demonstration.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from autoserl.demo import Demonstration
from autoserl.intervention.moves import Move
from autoserl.pose import ActionScale

__all__ = ["HumanConfig", "SimulatedHuman"]


@dataclass
class HumanConfig:
    reaction_steps: int = 3  # 0.3 s at 10 Hz between seeing the problem and acting
    attention_steps: int = 60  # intervention steps the person gives per episode
    drift_distance: float = 0.03  # m from the demonstrated path
    stall_steps: int = 20  # steps without progress along the demo
    backoff: int = 10  # demo points to back off before re-approaching
    lookahead: int = 3  # demo points ahead of the nearest one when steering back
    handback_distance: float = 0.003  # m


class SimulatedHuman(gym.Wrapper):
    def __init__(self, env: gym.Env, demo: Demonstration, config: HumanConfig | None = None):
        super().__init__(env)
        self.demo = demo
        self.config = config or HumanConfig()
        self.scale = ActionScale.of(demo.action_scale)
        self.positions = demo.positions
        self._reset_episode()

    def _reset_episode(self) -> None:
        self.move: Move | None = None
        self.pending: tuple[str, int] | None = None  # (situation, steps until acting)
        self.used = 0
        self.best = 0
        self.since_progress = 0
        self.stats = {"total": 0, "drift": 0, "stall": 0, "takeovers": 0}

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._reset_episode()
        self.obs = obs
        return obs, info

    def _situation(self, pose: np.ndarray) -> str | None:
        d = np.linalg.norm(self.positions - pose[:3], axis=1)
        nearest = int(np.argmin(d))
        if nearest > self.best:
            self.best, self.since_progress = nearest, 0
        else:
            self.since_progress += 1
        if d[nearest] > self.config.drift_distance:
            return "drift"
        if self.since_progress >= self.config.stall_steps:
            return "stall"
        return None

    def _start_move(self, situation: str, pose: np.ndarray) -> None:
        cfg = self.config
        poses = self.demo.tcp_poses
        if situation == "drift":
            nearest = int(np.argmin(np.linalg.norm(self.positions - pose[:3], axis=1)))
            goal = min(nearest + cfg.lookahead, len(poses) - 1)
            path = poses[goal:goal + 1]
        else:
            back = max(0, self.best - cfg.backoff)
            path = poses[back:min(self.best + cfg.lookahead, len(poses) - 1) + 1]
        self.move = Move(path, self.scale, cfg.handback_distance, 0.0005, 0.005)
        self.since_progress = 0
        self.stats["takeovers"] += 1

    def step(self, action):
        pose = np.asarray(self.obs["state"]["tcp_pose"], dtype=np.float64)
        situation = self._situation(pose)
        if self.move is None and self.pending is None and situation is not None \
                and self.used < self.config.attention_steps:
            self.pending = (situation, self.config.reaction_steps)
        if self.pending is not None and self.move is None:
            kind, wait = self.pending
            if wait <= 0:
                self._start_move(kind, pose)
                self.pending = None
                self._kind = kind
            else:
                self.pending = (kind, wait - 1)
        executed = None
        if self.move is not None and self.used < self.config.attention_steps:
            executed = self.move.next_action(pose)
            if executed is None:
                self.move = None
        elif self.move is not None:
            self.move = None  # attention spent: hand back
        if executed is not None:
            action = executed
            self.used += 1
            self.stats["total"] += 1
            self.stats[self._kind] += 1
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.obs = obs
        info = dict(info)
        info["intervention"] = "human" if executed is not None else "none"
        if executed is not None:
            info["intervene_action"] = np.asarray(executed, dtype=np.float32)
        if terminated or truncated:
            info["episode_interventions"] = {"total": self.stats["total"],
                                             "window": 0, "recovery": 0,
                                             "recoveries": self.stats["takeovers"]}
        return obs, reward, terminated, truncated, info
