"""A simulated compliant arm behind the :class:`~real.interfaces.Arm` interface.

It integrates the commanded target the way an impedance controller does: the TCP approaches the
latest target with a first-order lag (``time_constant``) and a speed limit, in real (or injected)
time, so the env's 10 Hz loop, reset path, safety clip and fault handling run against it exactly
as against a robot. An optional floor plane (``floor_z``) stops the TCP and reports the contact
force as the wrench.

Faults are injected with :meth:`SimArm.inject`: a call that is slow (``latency``), that times out
(``timeout``: waits ``duration`` then raises :class:`DriverTimeout`), that hangs (``hang``: blocks
until :meth:`SimArm.release` or ``duration``), that raises (``exception``) or that finds the link
gone (``disconnect``). Every command, stop and recovery is logged with its time.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from autoserl.pose import (
    action_between,
    normalize_quat,
    rotation_distance,
    slerp,
    translation_distance,
)
from real.interfaces import Arm, ArmState, ConnectionLost, DriverTimeout, NotConnected

__all__ = ["ArmFault", "SimArm", "SimArmConfig"]

FAULT_KINDS = ("latency", "timeout", "hang", "exception", "disconnect")
METHODS = ("tcp_pose", "tcp_vel", "tcp_wrench", "read_state", "move_to", "recover_errors")


@dataclass
class ArmFault:
    """Make the ``after_calls``-th next call of ``method`` misbehave (``count`` times)."""

    kind: str
    method: str = "read_state"
    after_calls: int = 0
    duration: float = 0.05
    count: int = 1

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"fault kind must be one of {FAULT_KINDS}, got {self.kind!r}")
        if self.method not in METHODS:
            raise ValueError(f"fault method must be one of {METHODS}, got {self.method!r}")


@dataclass
class SimArmConfig:
    initial_pose: np.ndarray = field(
        default_factory=lambda: np.array([0.5, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0]))
    time_constant: float = 0.02  # s, the compliant controller's lag toward its target
    max_speed: float = 0.5  # m/s
    max_rot_speed: float = 2.0  # rad/s
    floor_z: float | None = None  # a rigid plane the TCP cannot pass below
    contact_stiffness: float = 2000.0  # N/m, reported as +z force while pressed into the floor
    wrench_noise: float = 0.0  # N, Gaussian, on every reading
    seed: int = 0


class SimArm(Arm):
    """See the module docstring. ``clock`` defaults to ``time.monotonic``."""

    name = "sim arm"

    def __init__(self, config: SimArmConfig | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.config = config or SimArmConfig()
        self.clock = clock
        self._lock = threading.RLock()
        self._release = threading.Event()
        self._connected = False
        self._pose = normalize_pose(self.config.initial_pose)
        self._target = self._pose.copy()
        self._vel = np.zeros(6)
        self._force = 0.0
        self._t = clock()
        self._rng = np.random.default_rng(self.config.seed)
        self._faults: list[ArmFault] = []
        self._calls = {m: 0 for m in METHODS}
        self.commands: list[tuple[float, np.ndarray]] = []
        self.stop_times: list[float] = []
        self.recoveries: list[float] = []
        self.fault_log: list[tuple[float, str, str]] = []  # (time, method, kind) as injected
        self.moving = False

    # --- connection --------------------------------------------------------------------------

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        with self._lock:
            self._connected = True
            self._t = self.clock()

    def disconnect(self) -> None:
        self.stop()
        self._release.set()
        self._connected = False

    # --- faults ------------------------------------------------------------------------------

    def inject(self, fault: ArmFault) -> None:
        self._release.clear()
        self._faults.append(fault)

    def release(self) -> None:
        """Let a hanging call return."""
        self._release.set()

    def _enter(self, method: str) -> None:
        if not self._connected:
            raise NotConnected(f"{self.name} is not connected")
        n = self._calls[method]
        self._calls[method] = n + 1
        for fault in list(self._faults):
            if fault.method != method or fault.after_calls > 0:
                if fault.method == method:
                    fault.after_calls -= 1
                continue
            fault.count -= 1
            if fault.count <= 0:
                self._faults.remove(fault)
            self.fault_log.append((self.clock(), method, fault.kind))
            self._misbehave(fault, method)

    def _misbehave(self, fault: ArmFault, method: str) -> None:
        # Never holds the lock while misbehaving: stop() must get through meanwhile.
        if fault.kind == "latency":
            time.sleep(fault.duration)
        elif fault.kind == "timeout":
            time.sleep(fault.duration)
            raise DriverTimeout(f"{self.name}: {method} timed out after {fault.duration} s "
                                f"(injected)")
        elif fault.kind == "hang":
            self._release.wait(fault.duration)
            raise DriverTimeout(f"{self.name}: {method} hung (injected)")
        elif fault.kind == "exception":
            raise RuntimeError(f"{self.name}: {method} failed (injected)")
        elif fault.kind == "disconnect":
            self._connected = False
            raise ConnectionLost(f"{self.name}: connection lost during {method} (injected)")

    # --- the integrator ----------------------------------------------------------------------

    def _advance(self) -> None:
        now = self.clock()
        dt = max(0.0, now - self._t)
        self._t = now
        if dt == 0.0:
            return
        cfg = self.config
        start = self._pose
        alpha = 1.0 - np.exp(-dt / cfg.time_constant)
        goal_pos = start[:3] + alpha * (self._target[:3] - start[:3])
        step = goal_pos - start[:3]
        limit = cfg.max_speed * dt
        if np.linalg.norm(step) > limit:
            step *= limit / np.linalg.norm(step)
        angle = float(rotation_distance(start, self._target))
        frac = alpha
        if angle * alpha > cfg.max_rot_speed * dt:
            frac = cfg.max_rot_speed * dt / angle
        pos = start[:3] + step
        force = 0.0
        if cfg.floor_z is not None:
            if self._target[2] < cfg.floor_z:
                force = cfg.contact_stiffness * (cfg.floor_z - self._target[2])
            pos[2] = max(pos[2], cfg.floor_z)
        quat = slerp(start[3:], self._target[3:], min(1.0, frac)) if angle > 0 else start[3:]
        new = np.concatenate([pos, quat])
        self._vel = action_between(start, new, (1.0, 1.0)) / dt
        self._pose = new
        self._force = force
        self.moving = bool(translation_distance(new, self._target) > 1e-6
                           or rotation_distance(new, self._target) > 1e-6)

    # --- Arm -----------------------------------------------------------------------------------

    def read_state(self) -> ArmState:
        self._enter("read_state")
        with self._lock:
            self._advance()
            wrench = np.zeros(6)
            wrench[2] = self._force
            if self.config.wrench_noise:
                wrench += self._rng.normal(0.0, self.config.wrench_noise, 6)
            return ArmState(self._pose.copy(), self._vel.copy(), wrench)

    def tcp_pose(self) -> np.ndarray:
        self._enter("tcp_pose")
        with self._lock:
            self._advance()
            return self._pose.copy()

    def tcp_vel(self) -> np.ndarray:
        self._enter("tcp_vel")
        with self._lock:
            self._advance()
            return self._vel.copy()

    def tcp_wrench(self) -> np.ndarray:
        self._enter("tcp_wrench")
        with self._lock:
            self._advance()
            wrench = np.zeros(6)
            wrench[2] = self._force
            return wrench

    def move_to(self, pose: np.ndarray) -> None:
        self._enter("move_to")
        pose = np.asarray(pose, dtype=np.float64)
        if pose.shape != (7,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"{self.name}: move_to needs 7 finite numbers, got {pose!r}")
        with self._lock:
            self._advance()
            self._target = normalize_pose(pose)
            self.commands.append((self.clock(), self._target.copy()))

    def stop(self) -> None:
        with self._lock:
            self._advance()
            self._target = self._pose.copy()
            self._vel = np.zeros(6)
            self.moving = False
            self.stop_times.append(self.clock())

    def recover_errors(self) -> None:
        self._enter("recover_errors")
        with self._lock:
            self.recoveries.append(self.clock())

    # --- test helpers --------------------------------------------------------------------------

    @property
    def target(self) -> np.ndarray:
        return self._target.copy()

    def place(self, pose: np.ndarray) -> None:
        """Teleport the TCP (and its target) to ``pose``: a hand-guided move between episodes."""
        with self._lock:
            self._pose = normalize_pose(pose)
            self._target = self._pose.copy()
            self._vel = np.zeros(6)


def normalize_pose(pose) -> np.ndarray:
    pose = np.asarray(pose, dtype=np.float64).copy()
    pose[3:] = normalize_quat(pose[3:])
    return pose
