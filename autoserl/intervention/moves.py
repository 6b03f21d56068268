"""Closed-loop execution of a planned move: from poses to normalized actions."""

from __future__ import annotations

import numpy as np

from autoserl.pose import ActionScale, action_between, rotation_distance, translation_distance


def limit_action(action: np.ndarray) -> np.ndarray:
    """Scale ``action`` uniformly into ``[-1, 1]``: the step stays on the straight slerp path
    toward its target instead of being bent by per-axis clipping."""
    action = np.asarray(action, dtype=np.float64)
    peak = float(np.max(np.abs(action)))
    if peak > 1.0:
        action = action / peak
    return np.clip(action, -1.0, 1.0).astype(np.float32)


class Move:
    """Follows ``path`` (``(K, 7)``, last pose the goal) until within ``th1`` of the goal or
    blocked.

    Each step aims at the next waypoint from the pose actually reached, so a lagging compliant arm
    catches up instead of drifting. *Blocked* means the last step of this move moved the TCP less
    than ``blocked_translation`` **and** ``blocked_rotation``: a goal the robot cannot reach (a
    plug jammed on the socket face) ends the move instead of holding the episode.
    """

    def __init__(
        self,
        path: np.ndarray,
        scale: ActionScale,
        th1: float,
        blocked_translation: float,
        blocked_rotation: float,
        settle_tolerance: float | None = None,
        max_settle_steps: int = 10,
    ):
        path = np.asarray(path, dtype=np.float64)
        if path.ndim != 2 or path.shape[1] != 7 or len(path) == 0:
            raise ValueError(f"a move needs a (K, 7) path with K >= 1, got {path.shape}")
        self.path = path
        self.scale = scale
        self.th1 = th1
        self.blocked_translation = blocked_translation
        self.blocked_rotation = blocked_rotation
        self.settle_tolerance = settle_tolerance
        self.max_settle_steps = max_settle_steps
        self.settle_steps = 0
        self.waypoint = 0
        self.last_pose: np.ndarray | None = None
        self.steps = 0
        self.outcome = ""  # "reached" | "blocked" once finished

    @property
    def goal(self) -> np.ndarray:
        return self.path[-1]

    def reached(self, pose: np.ndarray) -> bool:
        return float(translation_distance(pose, self.goal)) < self.th1

    def blocked(self, pose: np.ndarray) -> bool:
        if self.last_pose is None:
            return False
        return (float(translation_distance(pose, self.last_pose)) < self.blocked_translation
                and float(rotation_distance(pose, self.last_pose)) < self.blocked_rotation)

    def next_action(self, pose: np.ndarray) -> np.ndarray | None:
        """The action for this step, or ``None`` once the move is over (see ``outcome``)."""
        if self.reached(pose):
            # A settling move (the one an open-loop replay starts from) goes on from th1 until
            # it is within settle_tolerance: a compliant arm reaching th1 at full speed is still
            # moving and a millimetre off, more than an insertion's clearance.
            tol = self.settle_tolerance
            if (tol is None or float(translation_distance(pose, self.goal)) < tol
                    or self.settle_steps >= self.max_settle_steps):
                self.outcome = "reached"
                return None
            self.settle_steps += 1
            self.waypoint = len(self.path) - 1
        elif self.blocked(pose):
            self.outcome = "blocked"
            return None
        target = self.path[self.waypoint]
        self.waypoint = min(self.waypoint + 1, len(self.path) - 1)
        self.last_pose = np.array(pose, dtype=np.float64)
        self.steps += 1
        return limit_action(action_between(pose, target, self.scale))

    def state_dict(self) -> dict:
        return {
            "path": self.path.tolist(),
            "waypoint": self.waypoint,
            "last_pose": None if self.last_pose is None else self.last_pose.tolist(),
            "steps": self.steps,
            "settle_tolerance": self.settle_tolerance,
            "settle_steps": self.settle_steps,
        }

    @classmethod
    def from_state_dict(cls, state: dict, scale: ActionScale, th1: float,
                        blocked_translation: float, blocked_rotation: float) -> "Move":
        move = cls(np.asarray(state["path"]), scale, th1, blocked_translation, blocked_rotation,
                   settle_tolerance=state.get("settle_tolerance"))
        move.settle_steps = int(state.get("settle_steps", 0))
        move.waypoint = int(state["waypoint"])
        move.last_pose = None if state["last_pose"] is None else np.asarray(state["last_pose"])
        move.steps = int(state["steps"])
        return move
