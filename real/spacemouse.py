"""3Dconnexion SpaceMouse teleoperation through ``pyspacemouse`` (for recording the demo).

A background thread reads the device (non-blocking) and keeps the newest state; ``action()``
maps it to the DESIGN.md action: deadzone, per-axis sign and order (the device's axes rarely match
the robot's base frame), gains, clipped to ``[-1, 1]``. Button presses become events for the
env's reward: by default the left button (0) means success, the right (1) abort.

``pyspacemouse`` is imported at connect (pip package ``pyspacemouse``; it needs ``hidapi``).
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from real.interfaces import ConnectionLost, NotConnected, Teleop, require_package

__all__ = ["SpaceMouseConfig", "SpaceMouseTeleop", "map_axes"]

AXES = ("x", "y", "z", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class SpaceMouseConfig:
    """Args:
        deadzone: readings with magnitude below this count as zero (0…0.5).
        translation_gain / rotation_gain: multiply the reading (then clip to [-1, 1]).
        axis_order: which device axis (``x y z roll pitch yaw``) drives action component i.
        axis_signs: ±1 per action component.
        success_button / abort_button: button indices.
        device: a device name for ``pyspacemouse.open`` (None = first found).
    """

    deadzone: float = 0.05
    translation_gain: float = 1.0
    rotation_gain: float = 1.0
    axis_order: tuple[str, ...] = AXES
    axis_signs: tuple[float, ...] = (1, 1, 1, 1, 1, 1)
    success_button: int = 0
    abort_button: int = 1
    device: str | None = None
    poll_hz: float = 200.0

    def __post_init__(self) -> None:
        if not 0 <= self.deadzone < 0.5:
            raise ValueError(f"spacemouse deadzone must be in [0, 0.5), got {self.deadzone}")
        if sorted(self.axis_order) != sorted(AXES):
            raise ValueError(f"spacemouse axis_order must be a permutation of {AXES}, "
                             f"got {self.axis_order}")
        if len(self.axis_signs) != 6 or any(s not in (1, -1) for s in self.axis_signs):
            raise ValueError(f"spacemouse axis_signs must be six ±1, got {self.axis_signs}")
        if not (0 < self.translation_gain <= 10 and 0 < self.rotation_gain <= 10):
            raise ValueError("spacemouse gains must be in (0, 10]")
        if self.success_button == self.abort_button:
            raise ValueError("spacemouse success_button and abort_button must differ")


def map_axes(reading: dict[str, float] | Any, config: SpaceMouseConfig) -> np.ndarray:
    """Device reading (attributes or keys ``x … yaw``) → normalized action ``(6,)``."""
    get = (reading.get if isinstance(reading, dict) else lambda k, d=0.0: getattr(reading, k, d))
    raw = np.array([float(get(axis, 0.0)) for axis in config.axis_order])
    raw[np.abs(raw) < config.deadzone] = 0.0
    raw *= np.asarray(config.axis_signs, dtype=np.float64)
    raw[:3] *= config.translation_gain
    raw[3:] *= config.rotation_gain
    return np.clip(raw, -1.0, 1.0).astype(np.float32)


class SpaceMouseTeleop(Teleop):
    """See the module docstring. ``open_fn(config) -> device`` (with ``read()`` and ``close()``)
    is injectable for tests."""

    name = "SpaceMouse"

    def __init__(self, config: SpaceMouseConfig | None = None,
                 open_fn: Callable[[SpaceMouseConfig], Any] | None = None):
        self.config = config or SpaceMouseConfig()
        self._open_fn = open_fn
        self._device = None
        self._state = None
        self._buttons: list[int] = []
        self._events: collections.deque[str] = collections.deque()
        self._lock = threading.Lock()
        self._quit = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    @property
    def is_connected(self) -> bool:
        return self._device is not None

    def connect(self) -> None:
        if self._device is not None:
            return
        if self._open_fn is not None:
            device = self._open_fn(self.config)
        else:
            psm = require_package("pyspacemouse", "pyspacemouse")
            try:
                device = psm.open(device=self.config.device, nonblocking=True)
            except Exception as exc:
                raise ConnectionLost(f"cannot open the SpaceMouse: {exc} (is it plugged in, and "
                                     f"does this user have access to its hidraw device?)") from exc
        if device is None:
            raise ConnectionLost("no SpaceMouse found")
        self._device = device
        self._quit.clear()
        self._thread = threading.Thread(target=self._run, name="spacemouse", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        period = 1.0 / self.config.poll_hz
        while not self._quit.is_set():
            try:
                state = self._device.read()
            except Exception as exc:
                self.error = exc
                self._quit.wait(period)
                continue
            if state is not None:
                buttons = [int(b) for b in (getattr(state, "buttons", None) or [])]
                with self._lock:
                    for i, pressed in enumerate(buttons):
                        was = self._buttons[i] if i < len(self._buttons) else 0
                        if pressed and not was:
                            if i == self.config.success_button:
                                self._events.append("success")
                            elif i == self.config.abort_button:
                                self._events.append("abort")
                    self._buttons = buttons
                    self._state = state
            self._quit.wait(period)

    def action(self) -> np.ndarray:
        if self._device is None:
            raise NotConnected("the SpaceMouse is not connected")
        with self._lock:
            state = self._state
        if state is None:
            return np.zeros(6, dtype=np.float32)
        return map_axes(state, self.config)

    def poll(self) -> str | None:
        with self._lock:
            return self._events.popleft() if self._events else None

    def clear(self) -> None:
        with self._lock:
            self._events.clear()

    def disconnect(self) -> None:
        self._quit.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._device is not None:
            try:
                self._device.close()
            except Exception:
                pass
        self._device = None

    def wait_for_state(self, timeout: float = 1.0) -> bool:
        """True once the device has reported at least one state."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                if self._state is not None:
                    return True
            time.sleep(0.01)
        return False
