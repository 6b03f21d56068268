"""Gymnasium wrapper that puts :class:`AutoIntervention` between the policy and the env."""

from __future__ import annotations

from typing import Any, Callable

import gymnasium as gym
import numpy as np

from autoserl.intervention.controller import AutoIntervention


def tcp_pose_from_obs(obs: dict) -> np.ndarray:
    """The DESIGN.md observation keeps the TCP pose at ``obs["state"]["tcp_pose"]``."""
    try:
        return np.asarray(obs["state"]["tcp_pose"], dtype=np.float64)
    except (KeyError, TypeError, IndexError):
        raise KeyError(
            "the observation has no obs['state']['tcp_pose']; the env must follow the DESIGN.md "
            "observation contract or the wrapper needs a pose_fn") from None


class InterventionWrapper(gym.Wrapper):
    """Executes the intervention's action instead of the policy's whenever it intervenes.

    ``info`` gains ``"intervention"`` (``"none" | "window" | "recovery"``), ``"intervene_action"``
    (the executed action, only when it is not the policy's), ``"intervention_event"``,
    ``"demo_index"`` (``cpoint``: the demo pose nearest to the TCP before the step, negative on
    a start connector) and, at the end of an episode, ``"episode_interventions"`` (step counts
    per kind) and ``"interventions_active"``. With ``enabled=False`` (evaluation) it never
    intervenes.

    The episode is closed on the controller with the env's ``info["success"]`` when the episode
    terminates or is truncated; that applies the termination rule.
    """

    def __init__(
        self,
        env: gym.Env,
        controller: AutoIntervention,
        enabled: bool = True,
        pose_fn: Callable[[Any], np.ndarray] = tcp_pose_from_obs,
    ):
        super().__init__(env)
        self.controller = controller
        self.enabled = enabled
        self.pose_fn = pose_fn
        self._last_obs: Any = None
        self._episode_open = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        prefix = info.get("reference_prefix") if isinstance(info, dict) else None
        self.controller.reset(prefix)
        self._last_obs = obs
        self._episode_open = True
        info = dict(info)
        info["intervention"] = "none"
        return obs, info

    def step(self, action):
        if self._last_obs is None:
            raise RuntimeError("call reset() before step()")
        executed = np.asarray(action, dtype=np.float32)
        kind, event, demo_index = "none", "", None
        if self.enabled:
            decision = self.controller.step(self.pose_fn(self._last_obs))
            kind, event = decision.kind, decision.event
            demo_index = decision.cpoint - self.controller.reference.offset
            if decision.action is not None:
                executed = decision.action
        obs, reward, terminated, truncated, info = self.env.step(executed)
        self._last_obs = obs
        info = dict(info)
        info["intervention"] = kind
        info["intervention_event"] = event
        if demo_index is not None:
            info["demo_index"] = int(demo_index)
        if kind != "none":
            info["intervene_action"] = executed
        if (terminated or truncated) and self._episode_open and self.enabled:
            stats = self.controller.episode
            info["episode_interventions"] = {
                "window": stats.window_steps, "recovery": stats.recovery_steps,
                "total": stats.intervention_steps, "recoveries": stats.recoveries,
            }
            info["termination_fired"] = self.controller.end_episode(bool(info.get("success")))
            self._episode_open = False
        info["interventions_active"] = self.enabled and self.controller.active
        return obs, reward, terminated, truncated, info

    def state_dict(self) -> dict:
        return self.controller.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.controller.load_state_dict(state)
