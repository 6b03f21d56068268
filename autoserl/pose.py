"""Pose maths shared by the library, the simulated tasks and the real drivers.

Conventions (DESIGN.md, "Poses and actions"):

* A **pose** is a ``(7,)`` float64 array: position xyz in metres, then a unit quaternion in
  **xyzw** order (scipy's order), expressed in the robot's base frame.
* An **action** is a ``(6,)`` float32 array in ``[-1, 1]``: a normalized delta pose. With
  ``action_scale = (s_t, s_r)`` the target position is ``position + a[:3] * s_t`` and the target
  rotation is ``Exp(a[3:] * s_r) · R`` (a rotation vector in the base frame, applied on the left).

Everything here is plain numpy so it costs microseconds per call; scipy is only used by the tests
as an independent reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = [
    "ActionScale",
    "SafetyBox",
    "action_between",
    "apply_action",
    "compose",
    "identity_pose",
    "inverse",
    "normalize_quat",
    "quat_conjugate",
    "quat_from_rotvec",
    "quat_multiply",
    "quat_to_rotvec",
    "rotation_distance",
    "slerp",
    "slerp_path",
    "translation_distance",
]

_EPS = 1e-12


@dataclass(frozen=True)
class ActionScale:
    """Metres and radians that a normalized action component of 1 stands for.

    Franka tasks use ``(0.01, 0.06)``, UR5 tasks ``(0.005, 0.05)`` (paper appendix).
    """

    translation: float
    rotation: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.translation) and self.translation > 0):
            raise ValueError(f"action_scale translation must be > 0 m, got {self.translation!r}")
        if not (np.isfinite(self.rotation) and self.rotation > 0):
            raise ValueError(f"action_scale rotation must be > 0 rad, got {self.rotation!r}")

    @classmethod
    def of(cls, scale: "ActionScale | Sequence[float]") -> "ActionScale":
        if isinstance(scale, ActionScale):
            return scale
        s_t, s_r = (float(v) for v in scale)
        return cls(s_t, s_r)


# --- quaternions (xyzw) ------------------------------------------------------------------------


def normalize_quat(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` of xyzw quaternions (rotation ``b`` first, then ``a``)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """Exponential map: rotation vector (axis × angle, rad) → unit quaternion xyzw."""
    rotvec = np.asarray(rotvec, dtype=np.float64)
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(x/2)/x → 1/2 as x → 0; the Taylor form keeps small rotations exact.
    small = angle < 1e-6
    k = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / np.where(small, 1.0, angle))
    return np.concatenate([rotvec * k, np.cos(half)], axis=-1)


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Logarithm map: unit quaternion xyzw → rotation vector with angle in ``[0, π]``."""
    q = normalize_quat(q)
    q = np.where(q[..., 3:4] < 0, -q, q)  # same rotation, shortest angle
    xyz, w = q[..., :3], np.clip(q[..., 3:4], -1.0, 1.0)
    s = np.linalg.norm(xyz, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, w)
    small = s < 1e-9
    # np.where evaluates both branches; the unused one may overflow for degenerate input.
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        k = np.where(small, 2.0 / np.where(w == 0, 1.0, w), angle / np.where(small, 1.0, s))
    return xyz * k


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad, in ``[0, π]``) of the rotation taking ``a`` to ``b``.

    Read off the relative quaternion with ``atan2``, not as ``2·arccos(|a·b|)``: the arccos form
    is ill-conditioned near 0, and on float32 quaternions (SAPIEN's poses) its error is as large as
    the angle up to about 0.03°. ``atan2`` is scale-free, so unnormalized input is fine too.
    """
    rel = quat_multiply(quat_conjugate(a), b)
    return 2.0 * np.arctan2(np.linalg.norm(rel[..., :3], axis=-1), np.abs(rel[..., 3]))


# --- poses -------------------------------------------------------------------------------------


def identity_pose() -> np.ndarray:
    return np.array([0, 0, 0, 0, 0, 0, 1], dtype=np.float64)


def _check_pose(pose: np.ndarray, name: str = "pose") -> np.ndarray:
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape[-1] != 7:
        raise ValueError(f"{name} must have 7 values (xyz + quaternion xyzw), got {pose.shape}")
    return pose


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a ∘ b``: pose ``b`` (given in frame ``a``) expressed in ``a``'s parent frame."""
    a, b = _check_pose(a, "a"), _check_pose(b, "b")
    pos = a[..., :3] + _rotate(a[..., 3:], b[..., :3])
    return np.concatenate([pos, normalize_quat(quat_multiply(a[..., 3:], b[..., 3:]))], axis=-1)


def inverse(pose: np.ndarray) -> np.ndarray:
    pose = _check_pose(pose)
    q_inv = quat_conjugate(pose[..., 3:])
    return np.concatenate([-_rotate(q_inv, pose[..., :3]), q_inv], axis=-1)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vector(s) ``v`` by quaternion(s) ``q`` (xyzw)."""
    u, w = q[..., :3], q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def translation_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray | float:
    """Euclidean distance (m) between the positions of two poses (or arrays of poses)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return np.linalg.norm(a[..., :3] - b[..., :3], axis=-1)


def rotation_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray | float:
    """Geodesic angle (rad) between the orientations of two poses."""
    return quat_angle(np.asarray(a)[..., 3:], np.asarray(b)[..., 3:])


def same_position(a: np.ndarray, b: np.ndarray, atol: float = 1e-9) -> bool:
    """Whether the positions of two poses agree to ``atol`` on every axis."""
    a, b = _check_pose(a, "a"), _check_pose(b, "b")
    return bool(np.all(np.abs(a[:3] - b[:3]) <= atol))


def same_pose(a: np.ndarray, b: np.ndarray, atol: float = 1e-9) -> bool:
    """Whether two poses agree to ``atol`` in every component, ``q`` and ``-q`` being the same
    orientation (a clip that rebuilds the quaternion may return either sign)."""
    a, b = _check_pose(a, "a"), _check_pose(b, "b")
    if float(a[3:] @ b[3:]) < 0.0:
        a = np.concatenate([a[:3], -a[3:]])
    return bool(np.allclose(a, b, rtol=0.0, atol=atol))


def slerp(q0: np.ndarray, q1: np.ndarray, t: float | np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of xyzw quaternions along the shorter arc."""
    q0, q1 = normalize_quat(q0), normalize_quat(q1)
    if np.dot(q0, q1) < 0:
        q1 = -q1
    delta = quat_to_rotvec(quat_multiply(q1, quat_conjugate(q0)))
    t = np.asarray(t, dtype=np.float64)[..., None]
    return normalize_quat(quat_multiply(quat_from_rotvec(delta * t), q0))


def slerp_path(start: np.ndarray, goal: np.ndarray, n: int) -> np.ndarray:
    """``n`` poses from ``start`` (excluded) to ``goal`` (included): lerp xyz, slerp rotation."""
    if n < 1:
        raise ValueError(f"a path needs at least one step, got n={n}")
    start, goal = _check_pose(start, "start"), _check_pose(goal, "goal")
    t = np.arange(1, n + 1, dtype=np.float64) / n
    pos = start[:3] + t[:, None] * (goal[:3] - start[:3])
    return np.concatenate([pos, slerp(start[3:], goal[3:], t)], axis=-1)


# --- normalized delta actions ------------------------------------------------------------------


def action_between(pose: np.ndarray, target: np.ndarray, scale: ActionScale | Sequence[float]):
    """Unclipped normalized action that takes ``pose`` exactly to ``target``.

    The inverse of :func:`apply_action`. Components may exceed 1 when the target is farther than
    one step; see :func:`autoserl.intervention.moves.limit_action` for the direction-preserving
    limit the interventions use.
    """
    scale = ActionScale.of(scale)
    pose, target = _check_pose(pose), _check_pose(target, "target")
    d_pos = (target[:3] - pose[:3]) / scale.translation
    d_rot = quat_to_rotvec(quat_multiply(target[3:], quat_conjugate(pose[3:]))) / scale.rotation
    return np.concatenate([d_pos, d_rot])


def apply_action(
    pose: np.ndarray, action: np.ndarray, scale: ActionScale | Sequence[float]
) -> np.ndarray:
    """Target pose of normalized ``action`` taken at ``pose`` (DESIGN.md action contract)."""
    scale = ActionScale.of(scale)
    pose = _check_pose(pose)
    action = np.asarray(action, dtype=np.float64)
    if action.shape != (6,):
        raise ValueError(f"action must have shape (6,), got {action.shape}")
    pos = pose[:3] + action[:3] * scale.translation
    quat = quat_multiply(quat_from_rotvec(action[3:] * scale.rotation), pose[3:])
    return np.concatenate([pos, normalize_quat(quat)])


# --- the one safety box ------------------------------------------------------------------------


@dataclass(frozen=True)
class SafetyBox:
    """The workspace every commanded target is clipped to, sim and real alike.

    Ranges are relative to the ``reset_pose`` (paper Tables A.2 and A.3): translation in the base
    frame, rotation as the rotation vector of ``R · R_reset⁻¹`` (base frame, the same side the
    action applies rotations on), clipped per axis. The ranges are small (≤ 0.0225 rad), where the
    rotation vector's components are the roll/pitch/yaw offsets a reader expects.
    """

    reset_pose: np.ndarray
    translation_low: np.ndarray
    translation_high: np.ndarray
    rotation_low: np.ndarray
    rotation_high: np.ndarray

    def __post_init__(self) -> None:
        fields = {
            "reset_pose": (self.reset_pose, 7),
            "translation_low": (self.translation_low, 3),
            "translation_high": (self.translation_high, 3),
            "rotation_low": (self.rotation_low, 3),
            "rotation_high": (self.rotation_high, 3),
        }
        for name, (value, size) in fields.items():
            arr = np.asarray(value, dtype=np.float64).reshape(-1)
            if arr.shape != (size,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"SafetyBox.{name} must be {size} finite numbers, got {value!r}")
            object.__setattr__(self, name, arr)
        if np.any(self.translation_low > self.translation_high):
            raise ValueError("SafetyBox translation_low must be <= translation_high on every axis")
        if np.any(self.rotation_low > self.rotation_high):
            raise ValueError("SafetyBox rotation_low must be <= rotation_high on every axis")
        object.__setattr__(self, "reset_pose", np.concatenate(
            [self.reset_pose[:3], normalize_quat(self.reset_pose[3:])]))

    @classmethod
    def symmetric_rotation(
        cls,
        reset_pose: np.ndarray,
        translation_low: Sequence[float],
        translation_high: Sequence[float],
        rotation_range: float,
    ) -> "SafetyBox":
        r = float(rotation_range)
        return cls(reset_pose, np.asarray(translation_low), np.asarray(translation_high),
                   np.full(3, -r), np.full(3, r))

    def relative(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Offset of ``pose`` from the reset pose: (translation, rotation vector)."""
        pose = _check_pose(pose)
        rel_t = pose[:3] - self.reset_pose[:3]
        rel_r = quat_to_rotvec(quat_multiply(pose[3:], quat_conjugate(self.reset_pose[3:])))
        return rel_t, rel_r

    def contains(self, pose: np.ndarray, tol: float = 1e-9) -> bool:
        rel_t, rel_r = self.relative(pose)
        return bool(
            np.all(rel_t >= self.translation_low - tol)
            and np.all(rel_t <= self.translation_high + tol)
            and np.all(rel_r >= self.rotation_low - tol)
            and np.all(rel_r <= self.rotation_high + tol)
        )

    def clip(self, pose: np.ndarray) -> np.ndarray:
        """The nearest pose inside the box (per axis); non-finite input is refused."""
        pose = _check_pose(pose)
        if not np.all(np.isfinite(pose)):
            raise ValueError(f"refusing to clip a non-finite pose: {pose}")
        rel_t, rel_r = self.relative(pose)
        rel_t = np.clip(rel_t, self.translation_low, self.translation_high)
        rel_r = np.clip(rel_r, self.rotation_low, self.rotation_high)
        quat = quat_multiply(quat_from_rotvec(rel_r), self.reset_pose[3:])
        return np.concatenate([self.reset_pose[:3] + rel_t, normalize_quat(quat)])
