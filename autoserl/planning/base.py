"""The planner interface the interventions call, and the straight-line fallback."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from autoserl.pose import ActionScale, rotation_distance, slerp_path, translation_distance


@dataclass
class PlanResult:
    """Outcome of one planning query.

    ``poses`` is ``(K, 7)``: the waypoints after the start, the last one the goal, with no step
    larger than the action scale. On failure ``poses`` is ``None`` and ``reason`` says why
    (never an exception into the training loop).
    """

    poses: np.ndarray | None
    reason: str = ""
    planning_time: float = 0.0
    extras: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.poses is not None


@runtime_checkable
class Planner(Protocol):
    """Plans a path of TCP poses from ``start`` to ``goal`` (both ``(7,)``, xyzw)."""

    def plan(self, start: np.ndarray, goal: np.ndarray) -> PlanResult: ...


def steps_needed(start: np.ndarray, goal: np.ndarray, scale: ActionScale) -> int:
    """Fewest steps that keep every step within one action in translation and rotation."""
    n_t = float(translation_distance(start, goal)) / scale.translation
    n_r = float(rotation_distance(start, goal)) / scale.rotation
    return max(1, int(np.ceil(max(n_t, n_r) - 1e-9)))


class StraightLinePlanner:
    """The straight slerp path, each step within the action scale; never fails."""

    def __init__(self, action_scale: ActionScale | tuple[float, float]):
        self.action_scale = ActionScale.of(action_scale)

    def plan(self, start: np.ndarray, goal: np.ndarray) -> PlanResult:
        n = steps_needed(start, goal, self.action_scale)
        return PlanResult(poses=slerp_path(start, goal, n), reason="")
