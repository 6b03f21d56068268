"""In-memory gripper, hand, camera and teleop fakes behind the real interfaces."""

from __future__ import annotations

import collections
import time
from typing import Callable, Iterable

import numpy as np

from real.interfaces import Camera, DriverTimeout, Gripper, Hand, NotConnected, Teleop

__all__ = ["FakeCamera", "FakeGripper", "FakeHand", "ScriptedTeleop"]


class _Connectable:
    _connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    def _check(self) -> None:
        if not self._connected:
            raise NotConnected(f"{self.name} is not connected")


class FakeGripper(_Connectable, Gripper):
    name = "fake gripper"

    def __init__(self, opening: float = 1.0):
        self._opening = float(opening)
        self.commands: list[float] = []

    def position(self) -> float:
        self._check()
        return self._opening

    def move(self, opening: float) -> None:
        self._check()
        if not 0.0 <= opening <= 1.0:
            raise ValueError(f"gripper opening must be in [0, 1], got {opening}")
        self._opening = float(opening)
        self.commands.append(self._opening)


class FakeHand(_Connectable, Hand):
    """A hand whose fingers reach their targets at once (the protocol fakes live elsewhere)."""

    name = "fake hand"

    def __init__(self):
        self._angles = np.full(6, 1000, dtype=np.int64)
        self._forces = np.zeros(6, dtype=np.int64)
        self._speeds = np.full(6, 1000, dtype=np.int64)
        self._errors = np.zeros(6, dtype=np.int64)
        self.commands: list[tuple[str, tuple[int, ...]]] = []

    def _set(self, what: str, values) -> np.ndarray:
        self._check()
        arr = np.rint(np.asarray(values, dtype=np.float64)).astype(np.int64)
        if arr.shape != (6,) or np.any((arr < 0) | (arr > 1000)):
            raise ValueError(f"hand {what} must be 6 values in 0…1000, got {values!r}")
        self.commands.append((what, tuple(arr.tolist())))
        return arr

    def set_angles(self, angles) -> None:
        self._angles = self._set("angles", angles)

    def angles(self) -> np.ndarray:
        self._check()
        return self._angles.copy()

    def set_forces(self, forces) -> None:
        self._set("forces", forces)

    def forces(self) -> np.ndarray:
        self._check()
        return self._forces.copy()

    def set_speeds(self, speeds) -> None:
        self._speeds = self._set("speeds", speeds)

    def errors(self) -> np.ndarray:
        self._check()
        return self._errors.copy()

    def clear_errors(self) -> None:
        self._check()
        self._errors[:] = 0


class FakeCamera(_Connectable, Camera):
    """Frames from ``frame_fn(t)`` (default: a moving gradient), already at the output size.

    ``stale_after`` seconds after connect the camera stops producing frames, so ``read()``
    raises :class:`DriverTimeout` like a real camera whose stream died.
    """

    name = "fake camera"

    def __init__(self, size: tuple[int, int] = (128, 128),
                 frame_fn: Callable[[float], np.ndarray] | None = None,
                 stale_after: float | None = None, clock: Callable[[], float] = time.monotonic):
        self.size = size
        self.frame_fn = frame_fn
        self.stale_after = stale_after
        self.clock = clock
        self._t0 = 0.0
        self.reads = 0

    def connect(self) -> None:
        super().connect()
        self._t0 = self.clock()

    def read(self) -> np.ndarray:
        self._check()
        t = self.clock() - self._t0
        if self.stale_after is not None and t > self.stale_after:
            raise DriverTimeout(f"{self.name}: no frame for {t - self.stale_after:.2f} s")
        self.reads += 1
        if self.frame_fn is not None:
            return np.asarray(self.frame_fn(t), dtype=np.uint8)
        h, w = self.size
        ramp = (np.arange(w)[None, :] + int(100 * t)) % 256
        frame = np.broadcast_to(ramp[:, :, None], (h, w, 3)).astype(np.uint8)
        return frame.copy()


class ScriptedTeleop(_Connectable, Teleop):
    """Actions from a sequence (then zeros) or a callable of the step index; events on demand."""

    name = "scripted teleop"

    def __init__(self, actions: Iterable[np.ndarray] | Callable[[int], np.ndarray] = (),
                 events: dict[int, str] | None = None):
        self._fn = actions if callable(actions) else None
        self._actions = None if callable(actions) else [np.asarray(a, np.float32)
                                                         for a in actions]
        self._events = dict(events or {})
        self._pending: collections.deque[str] = collections.deque()
        self.step = 0

    def action(self) -> np.ndarray:
        i = self.step
        self.step += 1
        if i in self._events:
            self._pending.append(self._events.pop(i))
        if self._fn is not None:
            return np.asarray(self._fn(i), dtype=np.float32)
        if i < len(self._actions):
            return self._actions[i]
        return np.zeros(6, dtype=np.float32)

    def press(self, event: str) -> None:
        self._pending.append(event)

    def poll(self) -> str | None:
        return self._pending.popleft() if self._pending else None

    def clear(self) -> None:
        self._pending.clear()
