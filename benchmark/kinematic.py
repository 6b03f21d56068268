"""A kinematic stand-in for an insertion cell: pose + action → pose, with a socket face that jams.

This is not one of the six benchmark tasks. It is the smallest env that keeps the DESIGN.md
contract (dict observations, the normalized delta action, the shared safety box, 300-step episodes,
sparse reward) and reproduces the situations the interventions exist for, without a physics
engine: it drives the intervention tests and ``autoserl-bench interventions``.

Task description:
    A TCP holding a peg starts 15 cm above a hole in a flat face (the plane ``z = 0``). The peg
    must reach ``success_depth`` below the face.

Contact model:
    Above the face the TCP goes exactly where it is commanded. A peg that reaches the face more
    than ``hole_tolerance`` from the hole's axis stops on it; while it is pressed into the face it
    cannot slide either (static friction), so it stays jammed until a command lifts it. Inside
    the hole it moves freely along the axis and is held within the tolerance laterally.

Randomizations:
    ``start_offset`` (m, xyz) is added to the reset pose, e.g. a few millimetres to make an
    open-loop replay of the demo jam on the face.

Success condition:
    The TCP is inside the hole and at least ``success_depth`` below the face.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from autoserl.demo import Demonstration
from autoserl.pose import (
    ActionScale,
    SafetyBox,
    action_between,
    apply_action,
    slerp_path,
)
from autoserl.tasks import check_env_options

# Gripper pointing down: 180° about the base x axis (xyzw).
DOWN = np.array([1.0, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class KinematicCellConfig:
    """Geometry of the stand-in cell (Franka-like scale and safety box, paper Table A.2)."""

    start: tuple[float, float, float] = (0.0, 0.0, 0.15)
    hole_tolerance: float = 0.001
    success_depth: float = 0.008
    action_scale: tuple[float, float] = (0.01, 0.06)
    translation_low: tuple[float, float, float] = (-0.03, -0.03, -0.16)
    translation_high: tuple[float, float, float] = (0.03, 0.03, 0.01)
    rotation_range: float = 0.01
    max_steps: int = 300
    control_dt: float = 0.1
    contact_stiffness: float = 2000.0  # N/m, for the reported wrench while pressing the face


class KinematicInsertionEnv(gym.Env):
    """See the module docstring. Observations follow DESIGN.md: ``obs["state"]`` holds
    ``tcp_pose (7)``, ``tcp_vel (6)``, ``tcp_wrench (6)`` and ``gripper (1)``."""

    metadata = {"render_modes": []}

    def __init__(self, config: KinematicCellConfig | None = None,
                 start_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)):
        self.config = config or KinematicCellConfig()
        self.start_offset = np.asarray(start_offset, dtype=np.float64)
        self.scale = ActionScale.of(self.config.action_scale)
        self.reset_pose = np.concatenate([np.asarray(self.config.start), DOWN])
        self.safety_box = SafetyBox.symmetric_rotation(
            self.reset_pose, self.config.translation_low, self.config.translation_high,
            self.config.rotation_range)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        vec = lambda n: gym.spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)  # noqa: E731
        self.observation_space = gym.spaces.Dict({"state": gym.spaces.Dict({
            "tcp_pose": vec(7), "tcp_vel": vec(6), "tcp_wrench": vec(6), "gripper": vec(1)})})
        self.pose = self.reset_pose.copy()
        self._vel = np.zeros(6)
        self._force = 0.0
        self._steps = 0

    # --- contact model -----------------------------------------------------------------------

    def in_hole_column(self, position: np.ndarray) -> bool:
        return bool(np.linalg.norm(position[:2]) <= self.config.hole_tolerance + 1e-12)

    def _move(self, start: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, float]:
        """Where the peg ends up when commanded from ``start`` to ``target``, and the contact
        force (N) it presses into the face with."""
        if target[2] >= 0.0:
            if start[2] < 0.0:  # leaving the hole: it can only come straight up through it
                target = target.copy()
                if target[2] < 0.0 or not self.in_hole_column(target):
                    target[:2] = _clamp_xy(target[:2], self.config.hole_tolerance)
            return target, 0.0
        if start[2] < 0.0:  # inside the hole: free along the axis, held laterally
            out = target.copy()
            out[:2] = _clamp_xy(target[:2], self.config.hole_tolerance)
            return out, 0.0
        # Crossing the face from above: where does the segment meet z = 0?
        t = start[2] / (start[2] - target[2]) if start[2] > 0 else 0.0
        contact = start + t * (target - start)
        if self.in_hole_column(contact):
            out = target.copy()
            out[:2] = _clamp_xy(target[:2], self.config.hole_tolerance)
            return out, 0.0
        # Jammed on the face: stops at contact; pressing into it, static friction holds it.
        contact[2] = 0.0
        force = self.config.contact_stiffness * (-target[2])
        return contact, force

    # --- gymnasium API -----------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        offset = self.start_offset
        if options and "start_offset" in options:
            offset = np.asarray(options["start_offset"], dtype=np.float64)
        self.pose = self.reset_pose.copy()
        self.pose[:3] += offset
        self._vel = np.zeros(6)
        self._force = 0.0
        self._steps = 0
        return self._obs(), {"success": False}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (6,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be 6 finite numbers, got {action!r}")
        action = np.clip(action, -1.0, 1.0)
        target = self.safety_box.clip(apply_action(self.pose, action, self.scale))
        new_position, self._force = self._move(self.pose[:3], target[:3])
        new_pose = np.concatenate([new_position, target[3:]])
        self._vel = action_between(self.pose, new_pose, (1.0, 1.0)) / self.config.control_dt
        self.pose = new_pose
        self._steps += 1
        success = self.success
        truncated = (not success) and self._steps >= self.config.max_steps
        return self._obs(), float(success), success, truncated, {"success": success}

    @property
    def success(self) -> bool:
        p = self.pose[:3]
        return bool(self.in_hole_column(p) and p[2] <= -self.config.success_depth + 1e-9)

    def _obs(self) -> dict:
        wrench = np.zeros(6)
        wrench[2] = self._force
        return {"state": {
            "tcp_pose": self.pose.copy(), "tcp_vel": self._vel.copy(), "tcp_wrench": wrench,
            "gripper": np.ones(1)}}


def _clamp_xy(xy: np.ndarray, radius: float) -> np.ndarray:
    norm = float(np.linalg.norm(xy))
    return xy if norm <= radius else xy * (radius / norm)


# --- the scripted demonstration --------------------------------------------------------------


def record_demo(env: KinematicInsertionEnv | None = None, pause_steps: int = 6) -> Demonstration:
    """A human-like demo: a small detour on the way down, a pause above the hole, the insertion.

    Recover points: ``rp0`` the pause above the hole (2 cm above the face, pre-contact), ``rp1``
    the first pose 3 mm inside the hole (engaged: the peg cannot leave sideways any more).
    """
    env = env or KinematicInsertionEnv()
    obs, _ = env.reset(options={"start_offset": (0.0, 0.0, 0.0)})
    start = env.pose.copy()
    above = np.concatenate([[0.0, 0.0, 0.02], DOWN])
    detour = np.concatenate([[0.006, -0.004, 0.09], DOWN])
    inserted = np.concatenate([[0.0, 0.0, -env.config.success_depth - 0.001], DOWN])
    # A teleoperator moves at under half the top speed and slows down near the target.
    legs = [(detour, 0.45), (above, 0.4), (above, 0.0), (inserted, 0.25)]
    waypoints = []
    pose = start
    for goal, speed in legs:
        if speed == 0.0:
            waypoints += [goal] * pause_steps
            continue
        distance = np.linalg.norm(goal[:3] - pose[:3])
        n = max(1, int(np.ceil(distance / (speed * env.scale.translation))))
        waypoints += list(slerp_path(pose, goal, n))
        pose = goal
    poses, actions, observations = [], [], [obs]
    for goal in waypoints:
        a = np.clip(action_between(env.pose, goal, env.scale), -1.0, 1.0)
        poses.append(env.pose.copy())
        actions.append(a)
        obs, _, terminated, _, _ = env.step(a)
        observations.append(obs)
        if terminated:
            break
    if not env.success:
        raise RuntimeError("the scripted demo did not reach the inserted pose")
    poses = np.asarray(poses)
    z = poses[:, 2]
    rp0 = int(np.flatnonzero(np.isclose(z, 0.02, atol=1e-9))[0])
    rp1 = int(np.flatnonzero(z <= -0.003)[0])
    stacked = {"state": {k: np.stack([o["state"][k] for o in observations])
                         for k in observations[0]["state"]}}
    rewards = np.zeros(len(actions), dtype=np.float32)
    rewards[-1] = 1.0
    return Demonstration(
        tcp_poses=poses, actions=np.asarray(actions), recover_points=(rp0, rp1),
        action_scale=env.config.action_scale, observations=stacked, rewards=rewards,
        metadata={"task": "kinematic_insertion", "robot": "kinematic", "recorder": "scripted"})



# --- task provider (see autoserl.tasks) ------------------------------------------------------

TASKS = ("kinematic_insertion",)


def make_env(task: str = "kinematic_insertion", obs_mode: str = "state", seed: int | None = None,
             **options) -> KinematicInsertionEnv:
    """The kinematic cell under the task-provider interface (state observations only)."""
    if task not in TASKS:
        raise ValueError(f"unknown kinematic task {task!r}; this module provides {TASKS}")
    if obs_mode != "state":
        raise ValueError("the kinematic cell has state observations only (obs_mode='state')")
    check_env_options(task, KinematicInsertionEnv.__init__, options)
    env = KinematicInsertionEnv(**options)
    if seed is not None:
        env.reset(seed=seed)
    return env


def load_demo(task: str = "kinematic_insertion") -> Demonstration:
    make_env(task)  # validates the name
    return record_demo()


def record_demos(task: str, n: int, seed: int) -> list[Demonstration]:
    """``n`` demos of the scripted expert with different pause lengths (a human's variation)."""
    rng = np.random.default_rng(seed)
    return [record_demo(pause_steps=int(rng.integers(2, 10))) for _ in range(n)]
