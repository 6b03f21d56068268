"""The single demonstration AutoSERL learns from, with its two recover points.

Contract (DESIGN.md, "Demonstration"): ``actions[i]`` was executed at ``tcp_poses[i]`` and the demo
succeeded after ``actions[N-1]``. Optional ``observations`` hold ``N + 1`` entries per key
(``observations[i]`` was seen before ``actions[i]``, the last one after the final action) so the
demo enters the demo buffer as ordinary transitions; optional ``rewards`` hold ``N``.

The file is one ``.npz`` archive written atomically, holding no pickled objects: arrays plus a
JSON header with the format name and version, so a foreign or newer file is refused clearly.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from autoserl.atomic import atomic_savez
from autoserl.pose import ActionScale

FORMAT_NAME = "autoserl-demonstration"
FORMAT_VERSION = 1
_QUAT_TOL = 1e-3
_OBS_PREFIX = "obs/"


def _nested_items(obs: Mapping[str, Any], prefix: str = "") -> dict[str, np.ndarray]:
    flat: dict[str, np.ndarray] = {}
    for key, value in obs.items():
        if "/" in key:
            raise ValueError(f"observation key {key!r} must not contain '/'")
        if isinstance(value, Mapping):
            flat.update(_nested_items(value, f"{prefix}{key}/"))
        else:
            flat[f"{prefix}{key}"] = np.asarray(value)
    return flat


def _unflatten(flat: Mapping[str, np.ndarray]) -> dict[str, Any]:
    nested: dict[str, Any] = {}
    for path, value in flat.items():
        node = nested
        *parents, leaf = path.split("/")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return nested


@dataclass
class Demonstration:
    """One demonstrated episode and its recover points.

    Args:
        tcp_poses: ``(N, 7)`` TCP poses (xyz + quaternion xyzw, base frame), ``N >= 2``.
        actions: ``(N, 6)`` normalized delta actions in ``[-1, 1]``.
        recover_points: ``(rp0, rp1)`` indices, ``0 <= rp0 < rp1 < N``: a safe pre-contact pose and
            a pose of stable, engaged contact.
        action_scale: ``(s_t, s_r)`` metres and radians per unit action.
        observations: optional nested dict of arrays with ``N + 1`` entries each.
        rewards: optional ``(N,)`` rewards.
        metadata: free-form JSON-serialisable information (task, robot, recorder, ...).

    Raises:
        ValueError: on any inconsistent field, with a message naming the field and the fix.
    """

    tcp_poses: np.ndarray
    actions: np.ndarray
    recover_points: tuple[int, int]
    action_scale: tuple[float, float] = (0.01, 0.06)
    observations: dict[str, Any] | None = None
    rewards: np.ndarray | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.tcp_poses = np.array(self.tcp_poses, dtype=np.float64)
        self.actions = np.array(self.actions, dtype=np.float32)
        self._validate_trajectory()
        self._validate_recover_points()
        scale = ActionScale.of(self.action_scale)
        self.action_scale = (scale.translation, scale.rotation)
        if self.rewards is not None:
            self.rewards = np.array(self.rewards, dtype=np.float32).reshape(-1)
            if self.rewards.shape != (len(self),):
                raise ValueError(
                    f"rewards must have shape ({len(self)},), one per action, "
                    f"got {self.rewards.shape}")
            if not np.all(np.isfinite(self.rewards)):
                raise ValueError("rewards contain NaN or inf")
        if self.observations is not None:
            self._validate_observations()
        try:
            json.dumps(self.metadata)
        except TypeError as exc:
            raise ValueError(f"metadata must be JSON-serialisable: {exc}") from None

    # --- validation ----------------------------------------------------------------------------

    def _validate_trajectory(self) -> None:
        poses, actions = self.tcp_poses, self.actions
        if poses.ndim != 2 or poses.shape[1] != 7:
            raise ValueError(
                f"tcp_poses must have shape (N, 7) (xyz + quaternion xyzw), got {poses.shape}")
        if actions.ndim != 2 or actions.shape[1] != 6:
            raise ValueError(
                f"actions must have shape (N, 6) (normalized delta pose), got {actions.shape}")
        if len(poses) < 2:
            raise ValueError(f"a demonstration needs at least 2 poses, got {len(poses)}")
        if len(actions) != len(poses):
            raise ValueError(
                f"tcp_poses and actions must have the same length N (actions[i] is executed at "
                f"tcp_poses[i]), got {len(poses)} poses and {len(actions)} actions")
        for name, arr in (("tcp_poses", poses), ("actions", actions)):
            bad = ~np.isfinite(arr).all(axis=1)
            if bad.any():
                raise ValueError(f"{name} contain NaN or inf at rows {np.flatnonzero(bad)[:10]}")
        norms = np.linalg.norm(poses[:, 3:], axis=1)
        bad = np.abs(norms - 1.0) > _QUAT_TOL
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"tcp_poses quaternions must be unit length (xyzw); row {i} has norm "
                f"{norms[i]:.4f} ({int(bad.sum())} rows bad). Normalize them before saving.")
        self.tcp_poses[:, 3:] /= norms[:, None]
        if np.abs(actions).max() > 1.0 + 1e-6:
            i = int(np.argmax(np.abs(actions).max(axis=1)))
            raise ValueError(
                f"actions must lie in [-1, 1] (normalized by action_scale); row {i} is "
                f"{actions[i].tolist()}")

    def _validate_recover_points(self) -> None:
        try:
            rp0, rp1 = (int(v) for v in self.recover_points)
        except (TypeError, ValueError):
            raise ValueError(
                f"recover_points must be two integers (rp0, rp1), got {self.recover_points!r}"
            ) from None
        n = len(self.tcp_poses)
        if rp0 >= rp1:
            raise ValueError(
                f"recover_points need rp0 < rp1 (rp0 before contact, rp1 at engaged contact), "
                f"got rp0={rp0}, rp1={rp1}")
        if rp0 < 0 or rp1 >= n:
            raise ValueError(
                f"recover_points index out of range: need 0 <= rp0 < rp1 < N={n}, "
                f"got rp0={rp0}, rp1={rp1}")
        self.recover_points = (rp0, rp1)

    def _validate_observations(self) -> None:
        flat = _nested_items(self.observations)
        if not flat:
            raise ValueError("observations is an empty dict; pass None for no observations")
        for key, value in flat.items():
            if value.shape[:1] != (len(self) + 1,):
                raise ValueError(
                    f"observations[{key!r}] must have N + 1 = {len(self) + 1} entries (one before "
                    f"each action and one after the last), got shape {value.shape}")
            if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
                raise ValueError(f"observations[{key!r}] contain NaN or inf")
        self.observations = _unflatten(flat)

    # --- accessors -----------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.tcp_poses)

    @property
    def rp0(self) -> int:
        return self.recover_points[0]

    @property
    def rp1(self) -> int:
        return self.recover_points[1]

    @property
    def positions(self) -> np.ndarray:
        return self.tcp_poses[:, :3]

    def with_recover_points(self, rp0: int, rp1: int) -> "Demonstration":
        """A copy with other recover points (validated)."""
        return Demonstration(
            tcp_poses=self.tcp_poses, actions=self.actions, recover_points=(rp0, rp1),
            action_scale=self.action_scale, observations=self.observations, rewards=self.rewards,
            metadata=dict(self.metadata))

    # --- storage -------------------------------------------------------------------------------

    def save(self, path: str | os.PathLike) -> Path:
        """Write the demo to ``path`` (``.npz``) atomically: a crash never leaves half a file."""
        header = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "recover_points": list(self.recover_points),
            "action_scale": list(self.action_scale),
            "metadata": self.metadata,
            "has_rewards": self.rewards is not None,
        }
        arrays: dict[str, np.ndarray] = {
            "header": np.frombuffer(json.dumps(header).encode(), dtype=np.uint8),
            "tcp_poses": self.tcp_poses,
            "actions": self.actions,
        }
        if self.rewards is not None:
            arrays["rewards"] = self.rewards
        if self.observations is not None:
            for key, value in _nested_items(self.observations).items():
                arrays[_OBS_PREFIX + key] = value
        return atomic_savez(path, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Demonstration":
        """Read a demo written by :meth:`save`; ``ValueError`` names what is wrong with the file."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"demonstration file not found: {path}")
        with open(path, "rb") as fh:
            magic = fh.read(6)
        if magic == b"\x93NUMPY":
            raise ValueError(f"{path} holds a bare array, not an AutoSERL demonstration archive")
        if not magic.startswith(b"PK"):
            raise ValueError(
                f"{path} is not a readable AutoSERL demonstration: not an .npz archive "
                f"(record one with Demonstration.save or `autoserl-bench demo record`)")
        try:
            archive = np.load(path, allow_pickle=False)
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise ValueError(
                f"{path} is not a readable AutoSERL demonstration (.npz written by "
                f"Demonstration.save): {exc}") from None
        with archive:
            if "header" not in archive.files:
                raise ValueError(
                    f"{path} is an .npz archive but not an AutoSERL demonstration "
                    f"(no header; it holds {sorted(archive.files)[:8]})")
            try:
                header = json.loads(archive["header"].tobytes().decode())
            except (ValueError, UnicodeDecodeError) as exc:
                raise ValueError(f"{path}: the demonstration header is corrupt ({exc})") from None
            if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
                raise ValueError(f"{path} is not an AutoSERL demonstration (format "
                                 f"{header.get('format') if isinstance(header, dict) else None!r})")
            version = header.get("version")
            if version != FORMAT_VERSION:
                raise ValueError(
                    f"{path} uses demonstration format version {version!r}; this AutoSERL reads "
                    f"version {FORMAT_VERSION}. Re-record the demo or upgrade autoserl.")
            missing = [k for k in ("tcp_poses", "actions") if k not in archive.files]
            if missing:
                raise ValueError(f"{path}: the demonstration lacks {missing}")
            try:
                observations = {
                    key[len(_OBS_PREFIX):]: archive[key]
                    for key in archive.files if key.startswith(_OBS_PREFIX)
                }
                return cls(
                    tcp_poses=archive["tcp_poses"],
                    actions=archive["actions"],
                    recover_points=tuple(header["recover_points"]),
                    action_scale=tuple(header["action_scale"]),
                    observations=_unflatten(observations) if observations else None,
                    rewards=archive["rewards"] if header.get("has_rewards") else None,
                    metadata=header.get("metadata", {}),
                )
            except KeyError as exc:
                raise ValueError(f"{path}: the demonstration header lacks {exc}") from None
            except ValueError as exc:
                raise ValueError(f"{path}: invalid demonstration: {exc}") from None
