"""Franka Panda / FR3 and the Franka Hand through ``franky-control``.

The arm runs franky's Cartesian impedance tracker: a C++ 1 kHz loop pulls the TCP toward an
equilibrium pose that :meth:`FrankaArm.move_to` updates at 10 Hz, so contact stays compliant
(SERL's controller, without ROS). Stiffness, damping and the error clip that bounds the spring
force come from :class:`FrankaConfig`. franky's ``Affine`` takes xyz + quaternion **xyzw**, the
project's order, so the pose needs no reordering at this boundary.

``franky`` is imported when the arm connects; without it the error names the pip package
(``franky-control``, built per robot firmware). ``franky-sim`` is a MuJoCo server that speaks the
robot's protocol: ``FrankaConfig(hostname=..., realtime=False)`` connects to it.

Wrench: ``O_F_ext_hat_K``, the estimated external wrench at the stiffness frame in the base frame
(franka's sign: the force the robot applies to the environment is positive).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from real.interfaces import (
    Arm,
    ArmState,
    ConnectionLost,
    DriverError,
    DriverTimeout,
    Gripper,
    NotConnected,
    require_package,
)

__all__ = ["FrankaArm", "FrankaConfig", "FrankaGripper", "FrankaGripperConfig"]

# Franka's documented limits for the Cartesian impedance gains.
MAX_TRANSLATIONAL_STIFFNESS = 3000.0
MAX_ROTATIONAL_STIFFNESS = 300.0


@dataclass(frozen=True)
class FrankaConfig:
    """Args:
        hostname: the robot's FCI address (IP or name); no default on purpose.
        stiffness_translation: N/m (SERL ~2000 for insertion; 1000 is a gentle start).
        stiffness_rotation: N·m/rad.
        damping: ``None`` for critical damping, or 6 values ``[x, y, z, rx, ry, rz]``.
        translational_error_clip: m per axis; bounds the spring force at
            ``stiffness × clip`` when the target is far (a jam never pushes harder).
        rotational_error_clip: rad per axis.
        force_threshold / torque_threshold: franky's collision reflex thresholds (N, N·m).
        realtime: ``False`` for franky-sim or a non-RT kernel (``RealtimeConfig.Ignore``).
    """

    hostname: str
    stiffness_translation: float = 1000.0
    stiffness_rotation: float = 60.0
    damping: tuple[float, ...] | None = None
    translational_error_clip: float = 0.02
    rotational_error_clip: float = 0.1
    force_threshold: float = 30.0
    torque_threshold: float = 20.0
    realtime: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.hostname, str) or not self.hostname:
            raise ValueError(
                f"franka hostname must be the robot's address, got {self.hostname!r}")
        if not 0 < self.stiffness_translation <= MAX_TRANSLATIONAL_STIFFNESS:
            raise ValueError(
                f"franka stiffness_translation must be in (0, {MAX_TRANSLATIONAL_STIFFNESS}] N/m, "
                f"got {self.stiffness_translation}")
        if not 0 < self.stiffness_rotation <= MAX_ROTATIONAL_STIFFNESS:
            raise ValueError(f"franka stiffness_rotation must be in (0, "
                             f"{MAX_ROTATIONAL_STIFFNESS}] N·m/rad, got {self.stiffness_rotation}")
        if self.damping is not None:
            d = np.asarray(self.damping, dtype=np.float64)
            if d.shape != (6,) or np.any(d < 0) or not np.all(np.isfinite(d)):
                raise ValueError(f"franka damping must be None (critical) or 6 values >= 0, "
                                 f"got {self.damping!r}")
        if not 0 < self.translational_error_clip <= 0.1:
            raise ValueError(f"franka translational_error_clip must be in (0, 0.1] m, got "
                             f"{self.translational_error_clip}")
        if not 0 < self.rotational_error_clip <= 0.5:
            raise ValueError(f"franka rotational_error_clip must be in (0, 0.5] rad, got "
                             f"{self.rotational_error_clip}")


class FrankaArm(Arm):
    """The arm through franky's ``CartesianImpedanceTracker``; see the module docstring."""

    name = "Franka arm"

    def __init__(self, config: FrankaConfig, franky_module=None):
        self.config = config
        self._franky = franky_module
        self._robot = None
        self._tracker = None
        self._lock = threading.RLock()

    # --- connection --------------------------------------------------------------------------

    @property
    def is_connected(self) -> bool:
        return self._robot is not None

    def connect(self) -> None:
        if self._robot is not None:
            return
        franky = self._franky or require_package("franky", "franky-control")
        self._franky = franky
        rt = franky.RealtimeConfig.Enforce if self.config.realtime else franky.RealtimeConfig.Ignore
        with self._errors("connect"):
            robot = franky.Robot(self.config.hostname,
                                 default_torque_threshold=self.config.torque_threshold,
                                 default_force_threshold=self.config.force_threshold,
                                 realtime_config=rt)
            robot.recover_from_errors()
        self._robot = robot

    def disconnect(self) -> None:
        self.stop()
        self._robot = None

    # --- error translation -------------------------------------------------------------------

    def _errors(self, what: str):
        arm = self

        class _Translate:
            def __enter__(self):
                return self

            def __exit__(self, exc_type, exc, tb):
                if exc is None or isinstance(exc, DriverError):
                    return False
                franky = arm._franky
                net = getattr(franky, "NetworkException", ())
                ctrl = getattr(franky, "ControlException", ())
                if net and isinstance(exc, net):
                    raise ConnectionLost(f"{arm.name} at {arm.config.hostname}: {what}: {exc}"
                                         ) from exc
                if isinstance(exc, TimeoutError):
                    raise DriverTimeout(f"{arm.name}: {what} timed out: {exc}") from exc
                if ctrl and isinstance(exc, ctrl):
                    raise DriverError(f"{arm.name}: the robot aborted the motion during {what} "
                                      f"(reflex or limit): {exc}") from exc
                if isinstance(exc, Exception) and type(exc).__module__.startswith("franky"):
                    raise DriverError(f"{arm.name}: {what}: {exc}") from exc
                return False

        return _Translate()

    def _robot_or_raise(self):
        if self._robot is None:
            raise NotConnected(f"{self.name} at {self.config.hostname} is not connected")
        return self._robot

    def _ensure_tracker(self):
        """Start the impedance tracker if none runs (after connect, a stop or a reflex)."""
        if self._tracker is not None and self._tracker.is_running:
            return self._tracker
        franky = self._franky
        c = self.config
        kwargs = dict(
            translational_stiffness=c.stiffness_translation,
            rotational_stiffness=c.stiffness_rotation,
            translational_error_clip=np.full(3, c.translational_error_clip),
            rotational_error_clip=np.full(3, c.rotational_error_clip),
        )
        if c.damping is not None:
            kwargs["damping"] = np.asarray(c.damping, dtype=np.float64)
        self._tracker = franky.CartesianImpedanceTracker(self._robot_or_raise(), **kwargs)
        return self._tracker

    # --- Arm -----------------------------------------------------------------------------------

    def read_state(self) -> ArmState:
        robot = self._robot_or_raise()
        with self._errors("read_state"):
            state = robot.state
            ee = robot.current_pose.end_effector_pose
            twist = robot.current_cartesian_velocity.end_effector_twist
            pose = np.concatenate([np.asarray(ee.translation), np.asarray(ee.quaternion)])
            vel = np.concatenate([np.asarray(twist.linear), np.asarray(twist.angular)])
            wrench = np.asarray(state.O_F_ext_hat_K, dtype=np.float64)
        return ArmState(pose.astype(np.float64), vel.astype(np.float64), wrench)

    def tcp_pose(self) -> np.ndarray:
        robot = self._robot_or_raise()
        with self._errors("tcp_pose"):
            ee = robot.current_pose.end_effector_pose
            return np.concatenate([np.asarray(ee.translation), np.asarray(ee.quaternion)])

    def tcp_vel(self) -> np.ndarray:
        return self.read_state().tcp_vel

    def tcp_wrench(self) -> np.ndarray:
        return self.read_state().tcp_wrench

    def move_to(self, pose: np.ndarray) -> None:
        pose = np.asarray(pose, dtype=np.float64)
        with self._lock, self._errors("move_to"):
            tracker = self._ensure_tracker()
            tracker.set_target(self._franky.Affine(pose[:3], pose[3:]))

    def set_stiffness(self, translation: float, rotation: float) -> None:
        """Change the gains on the fly (smoothed by franky)."""
        with self._lock, self._errors("set_stiffness"):
            self._ensure_tracker().set_gains(translational_stiffness=translation,
                                             rotational_stiffness=rotation)

    def stop(self) -> None:
        tracker, self._tracker = self._tracker, None
        if tracker is None:
            return
        try:
            tracker.stop()  # ramps to a damping-only law and waits for the arm to rest
        except Exception:  # a faulted controller is already stopped; stop() must not raise
            pass

    def recover_errors(self) -> None:
        robot = self._robot_or_raise()
        with self._errors("recover_errors"):
            if robot.has_errors:
                robot.recover_from_errors()


@dataclass(frozen=True)
class FrankaGripperConfig:
    """The Franka Hand: ``speed`` m/s, grasp ``force`` N; openings are normalized to [0, 1]."""

    hostname: str
    speed: float = 0.05
    force: float = 20.0

    def __post_init__(self) -> None:
        if not 0 < self.speed <= 0.2:
            raise ValueError(f"gripper speed must be in (0, 0.2] m/s, got {self.speed}")
        if not 0 < self.force <= 70:
            raise ValueError(f"gripper force must be in (0, 70] N, got {self.force}")


class FrankaGripper(Gripper):
    name = "Franka gripper"

    def __init__(self, config: FrankaGripperConfig, franky_module=None):
        self.config = config
        self._franky = franky_module
        self._gripper = None

    @property
    def is_connected(self) -> bool:
        return self._gripper is not None

    def connect(self) -> None:
        franky = self._franky or require_package("franky", "franky-control")
        self._franky = franky
        try:
            self._gripper = franky.Gripper(self.config.hostname)
        except Exception as exc:
            raise ConnectionLost(f"{self.name} at {self.config.hostname}: {exc}") from exc

    def disconnect(self) -> None:
        self._gripper = None

    def position(self) -> float:
        if self._gripper is None:
            raise NotConnected(f"{self.name} is not connected")
        g = self._gripper
        return float(np.clip(g.width / max(g.max_width, 1e-6), 0.0, 1.0))

    def move(self, opening: float) -> None:
        if self._gripper is None:
            raise NotConnected(f"{self.name} is not connected")
        if not 0.0 <= opening <= 1.0:
            raise ValueError(f"gripper opening must be in [0, 1], got {opening}")
        width = opening * self._gripper.max_width
        if opening == 0.0:  # closing is a grasp: hold with force whatever the object's width
            self._gripper.grasp_async(0.0, self.config.speed, self.config.force,
                                      epsilon_outer=1.0)
        else:
            self._gripper.move_async(width, self.config.speed)

    def stop(self) -> None:
        pass  # stopping the fingers would release the grasp force; hold what is held
