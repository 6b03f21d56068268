"""A scripted expert that moves like a human teleoperator, for the insertion tasks.

It is not optimal on purpose (the paper's plug demo is 99 steps, a trained policy 54): it moves
at a third to a half of the top speed, takes a detour on the way down, hovers above the socket
for a moment, lines the plug up (correcting the reset jitter it sees in the observed pose, as a
person watching the plug would), pauses at the entry, then pushes the plug in slowly. A little
hand tremor (seeded Gaussian noise on every action) makes no two demos identical.

The expert is closed-loop on the observed TCP pose, the way a person steering a SpaceMouse
reacts to what the arm actually does; the recorded demo is nevertheless an ordinary open-loop
action sequence that replays to success from the same seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autoserl.pose import ActionScale, action_between

__all__ = ["HumanLikeExpert", "Leg"]


@dataclass(frozen=True)
class Leg:
    """Steer toward ``offset`` (m, from the inserted TCP pose, base frame) at ``speed`` (of the
    action scale per step), then hold for ``pause`` steps. A leg with ``until_success`` keeps
    pushing until the task reports success (or ``max_steps``)."""

    offset: tuple[float, float, float]
    speed: float
    pause: int = 0
    tolerance: float = 0.0015
    until_success: bool = False
    max_steps: int = 60


# The plan, relative to the inserted pose: a detour (with a pause), the hover ~4.5 cm up (the
# TCP; the tips 3.5 cm above the entry face) where the plug is lined up, the entry, the push.
DEFAULT_LEGS: tuple[Leg, ...] = (
    Leg((0.012, -0.009, 0.095), speed=0.4, pause=2, tolerance=0.003),
    Leg((0.004, -0.002, 0.055), speed=0.3),
    Leg((0.0, 0.0, 0.045), speed=0.2, pause=6, tolerance=0.0006),
    Leg((0.0, 0.0, 0.012), speed=0.2, pause=3, tolerance=0.0004),
    Leg((0.0, 0.0, -0.006), speed=0.12, until_success=True),
)


class HumanLikeExpert:
    """Produces one action per observation; ``done`` once the plan is through.

    Args:
        inserted_pose: the task's inserted TCP pose (7, xyzw) — where the plug goes.
        action_scale: metres and radians per unit action.
        legs: the plan (default :data:`DEFAULT_LEGS`).
        tremor: standard deviation of the noise added to each normalized action.
        seed: seeds the tremor.
    """

    def __init__(self, inserted_pose: np.ndarray, action_scale: tuple[float, float],
                 legs: tuple[Leg, ...] = DEFAULT_LEGS, tremor: float = 0.04, seed: int = 0):
        self.goal = np.asarray(inserted_pose, dtype=np.float64)
        self.scale = ActionScale.of(action_scale)
        self.legs = legs
        self.tremor = float(tremor)
        self.rng = np.random.default_rng(seed)
        self.leg = 0
        self.steps_in_leg = 0
        self.paused = 0

    @property
    def done(self) -> bool:
        return self.leg >= len(self.legs)

    def _target(self, leg: Leg) -> np.ndarray:
        target = self.goal.copy()
        target[:3] += np.asarray(leg.offset)
        return target

    def act(self, tcp_pose: np.ndarray, success: bool = False) -> np.ndarray:
        """The next action (6, float32 in [-1, 1]) at the observed ``tcp_pose``."""
        while not self.done:
            leg = self.legs[self.leg]
            target = self._target(leg)
            reached = np.linalg.norm(tcp_pose[:3] - target[:3]) < leg.tolerance
            if leg.until_success:
                if success or self.steps_in_leg >= leg.max_steps:
                    self._next_leg()
                    continue
                return self._toward(tcp_pose, target, leg.speed)
            if not reached and self.paused == 0 and self.steps_in_leg < leg.max_steps:
                return self._toward(tcp_pose, target, leg.speed)
            if self.paused < leg.pause:
                self.paused += 1
                return self._hold(tcp_pose, target)
            self._next_leg()
        return np.zeros(6, dtype=np.float32)

    def _next_leg(self) -> None:
        self.leg += 1
        self.steps_in_leg = 0
        self.paused = 0

    def _toward(self, pose: np.ndarray, target: np.ndarray, speed: float) -> np.ndarray:
        self.steps_in_leg += 1
        a = action_between(pose, target, self.scale)
        # A person slows down near the target: proportional inside one step, capped at `speed`;
        # sideways corrections keep their full size (centring the plug over the socket).
        lateral = np.clip(a[:2], -speed, speed)
        vertical = np.clip(a[2], -speed, speed)
        a[:3] = [lateral[0], lateral[1], vertical]
        a[3:] = np.clip(a[3:] * 0.5, -0.3, 0.3)  # orientation: a gentle correction
        # Tremor grows with speed: slow, careful motions are steadier.
        a += self.rng.normal(0.0, self.tremor * max(speed, 0.1) / 0.45, 6)
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def _hold(self, pose: np.ndarray, target: np.ndarray) -> np.ndarray:
        # Hovering: tiny corrections toward the target, plus tremor.
        a = np.clip(action_between(pose, target, self.scale) * 0.5, -0.1, 0.1)
        a += self.rng.normal(0.0, self.tremor * 0.5, 6)
        return np.clip(a, -1.0, 1.0).astype(np.float32)

