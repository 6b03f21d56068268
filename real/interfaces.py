"""Driver interfaces shared by every robot, hand, gripper and camera (and their fakes).

The pattern is LeRobot's: each device is an object with ``connect / disconnect / is_connected``,
usable as a context manager, raising typed errors. Real drivers and test fakes implement the same
abstract classes, so :class:`real.env.RealRobotEnv` cannot tell them apart.

Conventions: poses are ``(7,)`` float64, xyz in metres + quaternion **xyzw**, in the robot's base
frame (DESIGN.md); velocities ``(6,)`` (m/s, rad/s), wrenches ``(6,)`` (N, N·m). Drivers convert to
their SDK's representation (rotation vectors for ur-rtde, ``Affine`` for franky) at their own
boundary and nowhere else.
"""

from __future__ import annotations

import abc
import importlib
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np

from autoserl.errors import OperatorError

__all__ = [
    "Arm",
    "ArmState",
    "Camera",
    "ConnectionLost",
    "Device",
    "DriverError",
    "DriverTimeout",
    "Gripper",
    "Hand",
    "MissingDriverPackage",
    "NotConnected",
    "ProtocolError",
    "Teleop",
    "require_package",
]


# --- errors ------------------------------------------------------------------------------------


class DriverError(OperatorError, RuntimeError):
    """Base of every driver failure; the env stops the arm before it propagates."""


class DriverTimeout(DriverError, TimeoutError):
    """A device did not answer within its deadline."""


class ConnectionLost(DriverError, ConnectionError):
    """The link to a device went away (cable, network, controller shutdown)."""


class ProtocolError(DriverError):
    """A device answered with a frame that fails validation (checksum, length, echo)."""


class NotConnected(DriverError):
    """A device method was called before ``connect()`` or after ``disconnect()``."""


class MissingDriverPackage(OperatorError, ImportError):
    """The SDK a driver needs is not installed; the message names the pip package."""


def require_package(module: str, pip_name: str, extra: str | None = "robots") -> ModuleType:
    """Import a hardware SDK lazily, or fail with the exact install command."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        hint = f"pip install {pip_name}"
        if extra:
            hint += f"  (or: pip install 'autoserl[{extra}]')"
        raise MissingDriverPackage(
            f"this driver needs the Python package {pip_name!r} (module {module!r}), which is not "
            f"importable: {exc}. Install it with: {hint}") from exc


# --- devices -----------------------------------------------------------------------------------


class Device(abc.ABC):
    """Something with a connection. ``with device:`` connects and always disconnects."""

    name: str = "device"

    @abc.abstractmethod
    def connect(self) -> None: ...

    @abc.abstractmethod
    def disconnect(self) -> None: ...

    @property
    @abc.abstractmethod
    def is_connected(self) -> bool: ...

    def _require_connected(self) -> None:
        if not self.is_connected:
            raise NotConnected(f"{self.name} is not connected; call connect() first")

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.disconnect()


class ArmState(NamedTuple):
    """One consistent reading of the arm."""

    tcp_pose: np.ndarray  # (7,) xyz + xyzw
    tcp_vel: np.ndarray  # (6,) m/s, rad/s (base frame)
    tcp_wrench: np.ndarray  # (6,) N, N·m


class Arm(Device):
    """A compliant Cartesian arm: ``move_to`` sets the equilibrium target and returns at once.

    ``move_to`` must never block for a motion to finish: the env calls it once per 10 Hz period
    and the driver's own loop (franky's impedance controller, the UR5 ``servoL`` thread, the fake
    arm's integrator) tracks the target between calls. ``stop()`` must be safe to call from any
    thread, at any time, any number of times, and must not raise for a device that is already
    stopped or disconnected: it is the first thing every fault path calls.
    """

    name = "arm"

    @abc.abstractmethod
    def tcp_pose(self) -> np.ndarray: ...

    @abc.abstractmethod
    def tcp_vel(self) -> np.ndarray: ...

    @abc.abstractmethod
    def tcp_wrench(self) -> np.ndarray: ...

    def read_state(self) -> ArmState:
        """Pose, velocity and wrench; drivers with one state packet override this."""
        return ArmState(self.tcp_pose(), self.tcp_vel(), self.tcp_wrench())

    @abc.abstractmethod
    def move_to(self, pose: np.ndarray) -> None:
        """Set the compliant target pose (already clipped to the safety box by the caller)."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop moving now: hold the current pose (or engage the brakes)."""

    @abc.abstractmethod
    def recover_errors(self) -> None:
        """Clear recoverable controller errors (reflexes, protective stops) so motion can resume."""


class Gripper(Device):
    """A parallel gripper; ``position`` is the opening normalized to ``[0, 1]`` (1 = open)."""

    name = "gripper"

    @abc.abstractmethod
    def position(self) -> float: ...

    @abc.abstractmethod
    def move(self, opening: float) -> None:
        """Move to a normalized opening (0 closed … 1 open), gripping with the configured force."""

    def open(self) -> None:
        self.move(1.0)

    def close(self) -> None:
        self.move(0.0)

    def stop(self) -> None:
        """Stop the fingers (holding what they hold); default: nothing to do."""


class Hand(Device):
    """A six-actuator hand (Inspire RH56): per-finger values in ``0 … 1000``, 1000 = open."""

    name = "hand"
    n_actuators = 6

    @abc.abstractmethod
    def set_angles(self, angles) -> None: ...

    @abc.abstractmethod
    def angles(self) -> np.ndarray: ...

    @abc.abstractmethod
    def set_forces(self, forces) -> None: ...

    @abc.abstractmethod
    def forces(self) -> np.ndarray: ...

    @abc.abstractmethod
    def set_speeds(self, speeds) -> None: ...

    @abc.abstractmethod
    def errors(self) -> np.ndarray: ...

    @abc.abstractmethod
    def clear_errors(self) -> None: ...

    def normalized_angles(self) -> np.ndarray:
        """The observation's ``hand (6)``: angles divided by 1000 (1 = open)."""
        return np.asarray(self.angles(), dtype=np.float64) / 1000.0

    def stop(self) -> None:
        """Hold the current angles (write back what is read); default: nothing to do."""


class Camera(Device):
    """A colour camera whose ``read()`` returns the newest processed frame, uint8 H×W×3 RGB."""

    name = "camera"

    @abc.abstractmethod
    def read(self) -> np.ndarray: ...


class Teleop(Device):
    """A teleoperation device: a normalized 6-D action and button events.

    ``action()`` returns the DESIGN.md action, ``(6,)`` float32 in ``[-1, 1]``. ``poll()``
    returns one pending event, ``"success"`` or ``"abort"``, or ``None``; it never blocks, so a
    teleop device doubles as the env's key source.
    """

    name = "teleop"

    @abc.abstractmethod
    def action(self) -> np.ndarray: ...

    def poll(self) -> str | None:
        return None

    def clear(self) -> None:
        """Drop pending events (the env calls this at every reset)."""
        while self.poll() is not None:
            pass
