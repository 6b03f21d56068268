"""Replay buffers over dict observations, the demo buffer, and the half/half batch sampler.

In the manner of Stable-Baselines3's ``DictReplayBuffer``: arrays preallocated for the whole
capacity (memory checked up front), a ring whose only moving state is ``pos`` and ``full``, and
samples returned as a typed :class:`Batch` of torch tensors.

Semantics (DESIGN.md):

* A transition is ``(obs, action, reward, next_obs, terminated, truncated)``. Only
  ``terminated`` (success) ends the bootstrap: ``Batch.masks = 1 − terminated``. Reaching the
  time limit sets ``truncated`` and is **not** terminal.
* :class:`DemoBuffer` starts with a demonstration's transitions (``observations[i]``,
  ``actions[i]``, ``rewards[i]``, ``observations[i + 1]``; the last one terminated, since the demo
  succeeded after its last action) and keeps them: its ring wraps around *after* them, so later
  intervention transitions never overwrite the demonstration.
* Intervention transitions go to both buffers and policy transitions to the replay buffer — that
  routing is the trainer's; :class:`MixedSampler` draws each batch half from each buffer.
* ``save``/``load`` write one ``.npz`` (no pickles) atomically: temp file, fsync, ``os.replace``,
  fsync of the directory. A process killed mid-save leaves the previous file intact.
"""

from __future__ import annotations

import json
import os
import warnings
import zipfile
from pathlib import Path
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np
import torch
from torch import Tensor

from autoserl.atomic import atomic_savez
from autoserl.demo import Demonstration
from autoserl.learner.spec import ObsSpec, flatten_obs, unflatten_obs

FORMAT_NAME = "autoserl-replay-buffer"
FORMAT_VERSION = 1
_OBS, _NEXT = "obs/", "next_obs/"


class Batch(NamedTuple):
    """A batch of ``B`` transitions as torch tensors on the learner's device."""

    observations: dict[str, Any]
    """Nested like the env's observations: ``observations["state"]["tcp_pose"]`` is ``(B, 7)``
    float32; images ``(B, H, W, 3)`` uint8."""
    actions: Tensor
    """``(B, A)`` float32, the executed actions."""
    rewards: Tensor
    """``(B,)`` float32."""
    next_observations: dict[str, Any]
    """Same layout as ``observations``."""
    terminated: Tensor
    """``(B,)`` float32, 1.0 where the episode ended in a terminal state (success)."""
    truncated: Tensor
    """``(B,)`` float32, 1.0 where the time limit cut the episode (not terminal; informational)."""

    @property
    def masks(self) -> Tensor:
        """The bootstrap mask ``1 − terminated``: truncation does not stop bootstrapping."""
        return 1.0 - self.terminated

    @property
    def size(self) -> int:
        return int(self.actions.shape[0])


def _available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux ``MemAvailable``), or ``None``."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


class ReplayBuffer:
    """A preallocated ring buffer of transitions over dict observations.

    Args:
        capacity: transitions held; the oldest is overwritten once full.
        obs_spec: the observation layout (:meth:`ObsSpec.from_observation` /
            :meth:`ObsSpec.from_space`). Floats are stored as float32, images as uint8.
        action_dim: action size (6 for the DESIGN.md delta pose).
        device: where :meth:`sample` puts its tensors.
        seed: seed of the buffer's own sampling generator (saved with the buffer).
        check_memory: refuse (``MemoryError``) a capacity whose arrays exceed the available
            memory, and warn above half of it.

    Moving state: ``pos`` (the next slot to write) and ``full``. ``wrap_to`` (0 here; the number
    of demonstration transitions in a :class:`DemoBuffer`) is where the ring restarts.
    """

    def __init__(self, capacity: int, obs_spec: ObsSpec, action_dim: int = 6, *,
                 device: str | torch.device = "cpu", seed: int | None = None,
                 check_memory: bool = True, _wrap_to: int = 0):
        if int(capacity) != capacity or capacity < 1:
            raise ValueError(f"capacity must be a positive integer, got {capacity!r}")
        if int(action_dim) != action_dim or action_dim < 1:
            raise ValueError(f"action_dim must be a positive integer, got {action_dim!r}")
        if not 0 <= _wrap_to < capacity:
            raise ValueError(f"the buffer's capacity {capacity} must exceed the {_wrap_to} "
                             f"transitions it keeps; raise capacity")
        self.capacity = int(capacity)
        self.obs_spec = obs_spec
        self.action_dim = int(action_dim)
        self.device = torch.device(device)
        self.wrap_to = int(_wrap_to)
        self.pos = 0
        self.full = False
        self._rng = np.random.default_rng(seed)
        if check_memory:
            self._check_memory()
        n = self.capacity
        self._obs = {p: np.zeros((n, *shape), dtype=dt) for p, shape, dt in obs_spec.fields}
        self._next_obs = {p: np.zeros((n, *shape), dtype=dt) for p, shape, dt in obs_spec.fields}
        self._actions = np.zeros((n, self.action_dim), dtype=np.float32)
        self._rewards = np.zeros(n, dtype=np.float32)
        self._terminated = np.zeros(n, dtype=np.float32)
        self._truncated = np.zeros(n, dtype=np.float32)

    # --- size and memory ---------------------------------------------------------------------

    @property
    def transition_nbytes(self) -> int:
        """Bytes one stored transition takes (obs and next_obs, action, reward, two flags)."""
        obs = sum(int(np.prod(shape)) * np.dtype(dt).itemsize
                  for _, shape, dt in self.obs_spec.fields)
        return 2 * obs + 4 * self.action_dim + 3 * 4

    @property
    def nbytes(self) -> int:
        return self.capacity * self.transition_nbytes

    def _check_memory(self) -> None:
        need, avail = self.nbytes, _available_memory()
        if avail is None:
            return
        if need > avail:
            raise MemoryError(
                f"a {type(self).__name__} of capacity {self.capacity} needs "
                f"{need / 2**30:.2f} GiB ({self.transition_nbytes} bytes per transition) but only "
                f"{avail / 2**30:.2f} GiB is available; lower the capacity")
        if need > avail // 2:
            warnings.warn(
                f"{type(self).__name__} of capacity {self.capacity} will use "
                f"{need / 2**30:.2f} GiB, over half of the {avail / 2**30:.2f} GiB available",
                ResourceWarning, stacklevel=3)

    @property
    def size(self) -> int:
        """Transitions currently held."""
        return self.capacity if self.full else self.pos

    def __len__(self) -> int:
        return self.size

    # --- writing -----------------------------------------------------------------------------

    def _flat_checked(self, obs: Mapping[str, Any], name: str) -> dict[str, Any]:
        flat = flatten_obs(obs)
        if flat.keys() != set(self.obs_spec.paths):
            missing = sorted(set(self.obs_spec.paths) - flat.keys())
            extra = sorted(flat.keys() - set(self.obs_spec.paths))
            raise ValueError(f"{name} does not match the buffer's observation layout: missing "
                             f"{missing}, unexpected {extra}")
        return flat

    def add(self, obs: Mapping[str, Any], action: Any, reward: float, next_obs: Mapping[str, Any],
            terminated: bool, truncated: bool = False) -> None:
        """Store one transition (unbatched numpy values, nested dict observations).

        ``terminated`` is the env's terminal flag (success); ``truncated`` the time limit's."""
        flat_obs = self._flat_checked(obs, "obs")
        flat_next = self._flat_checked(next_obs, "next_obs")
        action = np.asarray(action, dtype=np.float32)
        if action.shape != (self.action_dim,):
            raise ValueError(f"action must have shape ({self.action_dim},), got {action.shape}")
        i = self.pos
        for path, value in flat_obs.items():
            self._obs[path][i] = value
        for path, value in flat_next.items():
            self._next_obs[path][i] = value
        self._actions[i] = action
        self._rewards[i] = reward
        self._terminated[i] = bool(terminated)
        self._truncated[i] = bool(truncated)
        self._advance(1)

    def _advance(self, n: int) -> None:
        self.pos += n
        if self.pos >= self.capacity:
            self.pos = self.wrap_to
            self.full = True

    def _write_block(self, obs: Mapping[str, np.ndarray], next_obs: Mapping[str, np.ndarray],
                     actions: np.ndarray, rewards: np.ndarray, terminated: np.ndarray,
                     truncated: np.ndarray) -> None:
        """Write ``n`` transitions starting at ``pos`` (the caller ensures they fit)."""
        n = len(actions)
        i = self.pos
        if i + n > self.capacity:
            raise ValueError(f"{n} transitions do not fit at position {i} of {self.capacity}")
        for path in self.obs_spec.paths:
            self._obs[path][i:i + n] = obs[path]
            self._next_obs[path][i:i + n] = next_obs[path]
        self._actions[i:i + n] = actions
        self._rewards[i:i + n] = rewards
        self._terminated[i:i + n] = terminated
        self._truncated[i:i + n] = truncated
        self._advance(n)

    def stored_observations(self, path: str) -> np.ndarray:
        """The held observations of one field (``"state/tcp_pose"``), ``(size, ...)``, a view."""
        if path not in self._obs:
            raise KeyError(f"no observation field {path!r}; fields: {list(self.obs_spec.paths)}")
        return self._obs[path][:self.size]

    # --- sampling ----------------------------------------------------------------------------

    def sample_indices(self, n: int) -> np.ndarray:
        if self.size == 0:
            raise ValueError(f"cannot sample from an empty {type(self).__name__}")
        return self._rng.integers(0, self.size, size=n)

    def gather(self, indices: np.ndarray) -> dict[str, np.ndarray]:
        """The stored arrays at ``indices``, keyed ``obs/<path>``, ``next_obs/<path>``,
        ``actions``, ``rewards``, ``terminated``, ``truncated`` (numpy, for :func:`to_batch`)."""
        out = {_OBS + p: a.take(indices, axis=0) for p, a in self._obs.items()}
        out.update({_NEXT + p: a.take(indices, axis=0) for p, a in self._next_obs.items()})
        out["actions"] = self._actions.take(indices, axis=0)
        out["rewards"] = self._rewards.take(indices)
        out["terminated"] = self._terminated.take(indices)
        out["truncated"] = self._truncated.take(indices)
        return out

    def sample(self, n: int) -> Batch:
        """``n`` transitions drawn uniformly with replacement."""
        return to_batch(self.gather(self.sample_indices(n)), self.device)

    # --- storage -----------------------------------------------------------------------------

    def _header(self) -> dict[str, Any]:
        return {
            "format": FORMAT_NAME, "version": FORMAT_VERSION, "kind": type(self).__name__,
            "capacity": self.capacity, "pos": self.pos, "full": self.full,
            "wrap_to": self.wrap_to, "action_dim": self.action_dim,
            "obs_spec": self.obs_spec.to_dict(), "rng": self._rng.bit_generator.state,
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write the buffer (its filled part, ring position and sampling generator) to ``path``
        atomically. Returns the path written (``.npz`` appended if missing)."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        n = self.size
        arrays: dict[str, np.ndarray] = {
            "header": np.frombuffer(json.dumps(self._header()).encode(), dtype=np.uint8)}
        for p in self.obs_spec.paths:
            arrays[_OBS + p] = self._obs[p][:n]
            arrays[_NEXT + p] = self._next_obs[p][:n]
        for name in ("actions", "rewards", "terminated", "truncated"):
            arrays[name] = getattr(self, "_" + name)[:n]
        return atomic_savez(path, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike, *, device: str | torch.device = "cpu",
             check_memory: bool = True) -> "ReplayBuffer":
        """Read a buffer written by :meth:`save`: same capacity, contents, ``pos``/``full`` and
        sampling generator. ``ValueError`` names what is wrong with a foreign or damaged file."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"replay buffer file not found: {path}")
        try:
            archive = np.load(path, allow_pickle=False)
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise ValueError(f"{path} is not a readable AutoSERL replay buffer: {exc}") from None
        with archive:
            try:
                header = json.loads(archive["header"].tobytes().decode())
            except (KeyError, ValueError, UnicodeDecodeError) as exc:
                raise ValueError(f"{path}: no valid replay-buffer header ({exc})") from None
            if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
                raise ValueError(f"{path} is not an AutoSERL replay buffer")
            if header.get("version") != FORMAT_VERSION:
                raise ValueError(f"{path} uses replay-buffer format version "
                                 f"{header.get('version')!r}; this AutoSERL reads {FORMAT_VERSION}")
            if header.get("kind") != cls.__name__:
                raise ValueError(f"{path} holds a {header.get('kind')}, not a {cls.__name__}; "
                                 f"load it with {header.get('kind')}.load")
            buf = cls._from_header(header, device=device, check_memory=check_memory)
            n = buf.capacity if header["full"] else header["pos"]
            try:
                for p in buf.obs_spec.paths:
                    buf._obs[p][:n] = archive[_OBS + p]
                    buf._next_obs[p][:n] = archive[_NEXT + p]
                for name in ("actions", "rewards", "terminated", "truncated"):
                    getattr(buf, "_" + name)[:n] = archive[name]
            except (KeyError, ValueError, zipfile.BadZipFile, EOFError, OSError) as exc:
                raise ValueError(f"{path}: damaged replay-buffer contents ({exc})") from None
        buf.pos, buf.full = int(header["pos"]), bool(header["full"])
        buf._rng.bit_generator.state = header["rng"]
        return buf

    @classmethod
    def _from_header(cls, header: Mapping[str, Any], **kwargs: Any) -> "ReplayBuffer":
        return cls(header["capacity"], ObsSpec.from_dict(header["obs_spec"]),
                   header["action_dim"], _wrap_to=header["wrap_to"], **kwargs)


class DemoBuffer(ReplayBuffer):
    """The demo buffer: starts with one or more demonstrations' transitions and keeps them.

    Build it with :meth:`from_demonstrations`; add intervention transitions with :meth:`add`. Once
    full, the ring overwrites the oldest *added* transition, never a demonstration's."""

    @classmethod
    def from_demonstrations(cls, demos: Demonstration | Sequence[Demonstration], capacity: int, *,
                            obs_spec: ObsSpec | None = None, device: str | torch.device = "cpu",
                            seed: int | None = None, check_memory: bool = True) -> "DemoBuffer":
        """A buffer of ``capacity`` holding the transitions of ``demos`` first.

        Each demo needs ``observations`` (``N + 1`` per key). Rewards are the demo's, or 0 with
        1 on the last step when it has none; the last transition is terminated (the demo
        succeeded after its last action). ``obs_spec`` defaults to the first demo's layout."""
        if isinstance(demos, Demonstration):
            demos = [demos]
        demos = list(demos)
        if not demos:
            raise ValueError("from_demonstrations needs at least one demonstration")
        blocks = [_demo_block(d, i) for i, d in enumerate(demos)]
        spec = obs_spec or ObsSpec.from_observation(
            unflatten_obs({p: v[0] for p, v in blocks[0][0].items()}))
        n_demo = sum(len(b[2]) for b in blocks)
        if n_demo >= capacity:
            raise ValueError(f"capacity {capacity} must exceed the {n_demo} demonstration "
                             f"transitions (room is needed for intervention transitions)")
        action_dim = blocks[0][2].shape[1]
        buf = cls(capacity, spec, action_dim, device=device, seed=seed,
                  check_memory=check_memory, _wrap_to=n_demo)
        for i, (obs, next_obs, actions, rewards, terminated) in enumerate(blocks):
            if set(obs) != set(spec.paths):
                raise ValueError(
                    f"demonstration {i}'s observations {sorted(obs)} do not match the layout "
                    f"{list(spec.paths)}")
            buf._write_block(obs, next_obs, actions, rewards, terminated,
                             np.zeros_like(terminated))
        return buf

    @property
    def num_demo_transitions(self) -> int:
        """Transitions that came from the demonstrations (kept for good)."""
        return self.wrap_to


def _demo_block(demo: Demonstration, i: int) -> tuple[dict, dict, np.ndarray, np.ndarray,
                                                     np.ndarray]:
    if demo.observations is None:
        raise ValueError(f"demonstration {i} has no observations; the demo buffer needs them "
                         f"(record the demo with its observations)")
    flat = flatten_obs(demo.observations)
    obs = {p: np.asarray(v)[:-1] for p, v in flat.items()}
    next_obs = {p: np.asarray(v)[1:] for p, v in flat.items()}
    n = len(demo)
    if demo.rewards is not None:
        rewards = np.asarray(demo.rewards, dtype=np.float32)
    else:
        rewards = np.zeros(n, dtype=np.float32)
        rewards[-1] = 1.0
    terminated = np.zeros(n, dtype=np.float32)
    terminated[-1] = 1.0
    return obs, next_obs, np.asarray(demo.actions, dtype=np.float32), rewards, terminated


def to_batch(arrays: Mapping[str, np.ndarray], device: torch.device | str = "cpu") -> Batch:
    """Numpy arrays keyed as :meth:`ReplayBuffer.gather` returns them → a :class:`Batch`."""
    device = torch.device(device)
    non_blocking = device.type == "cuda"

    def t(a: np.ndarray) -> Tensor:
        return torch.from_numpy(np.ascontiguousarray(a)).to(device, non_blocking=non_blocking)

    obs = unflatten_obs({k[len(_OBS):]: t(v) for k, v in arrays.items() if k.startswith(_OBS)})
    nxt = unflatten_obs({k[len(_NEXT):]: t(v) for k, v in arrays.items() if k.startswith(_NEXT)})
    return Batch(obs, t(arrays["actions"]), t(arrays["rewards"]), nxt, t(arrays["terminated"]),
                 t(arrays["truncated"]))


class MixedSampler:
    """Draws each batch ``demo_fraction`` from the demo buffer and the rest from the replay
    buffer (SERL/RLPD: 128 + 128 of 256). Call it (or :meth:`sample`) for a :class:`Batch`;
    the demo half comes first."""

    def __init__(self, demo: ReplayBuffer, replay: ReplayBuffer, batch_size: int = 256,
                 demo_fraction: float = 0.5, device: str | torch.device | None = None):
        if demo.obs_spec != replay.obs_spec or demo.action_dim != replay.action_dim:
            raise ValueError("the demo and replay buffers hold different observation layouts "
                             "or action sizes")
        if not 0.0 <= demo_fraction <= 1.0:
            raise ValueError(f"demo_fraction must lie in [0, 1], got {demo_fraction}")
        self.demo, self.replay = demo, replay
        self.batch_size = int(batch_size)
        self.n_demo = int(round(self.batch_size * demo_fraction))
        self.n_replay = self.batch_size - self.n_demo
        self.device = torch.device(device) if device is not None else demo.device

    def sample(self) -> Batch:
        parts = []
        if self.n_demo:
            parts.append(self.demo.gather(self.demo.sample_indices(self.n_demo)))
        if self.n_replay:
            if self.replay.size == 0:
                raise ValueError("the replay buffer is empty: collect some transitions before "
                                 "updating (or use demo_fraction=1.0)")
            parts.append(self.replay.gather(self.replay.sample_indices(self.n_replay)))
        if len(parts) == 1:
            return to_batch(parts[0], self.device)
        return to_batch({k: np.concatenate([p[k] for p in parts]) for k in parts[0]}, self.device)

    __call__ = sample
