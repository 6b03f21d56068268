"""UR5 (e-Series or CB3) through ``ur-rtde``: a ``servoL`` thread at ~125 Hz interpolating toward
each 10 Hz target.

:meth:`UR5Arm.move_to` only records the new target. The servo thread, every ``1/servo_hz`` s,
commands the pose that lies a fraction ``(t - t_target) / control_period`` of the way from where
the previous interpolation stood to the new target (lerp for position, slerp for rotation), also
capped by ``max_speed`` / ``max_rot_speed``, so the robot moves smoothly between targets and
arrives as the next one comes in. Without a new target for ``target_timeout`` the thread stops
servoing (``servoStop``) and the arm rests where it is; the next ``move_to`` resumes from the
measured pose.

ur-rtde speaks poses as ``[x, y, z, rx, ry, rz]`` (a rotation vector); the conversion to the
project's xyz + quaternion xyzw happens here and nowhere else (:func:`pose_to_ur`,
:func:`ur_to_pose`). The wrench is ``getActualTCPForce()`` (base frame), or in the TCP frame
with ``wrench_frame="tcp"``.

``rtde_control`` / ``rtde_receive`` / ``dashboard_client`` are imported at connect; without them
the error names the pip package (``ur-rtde``). Tests pass fake interface factories.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from autoserl.pose import (
    normalize_quat,
    quat_conjugate,
    quat_from_rotvec,
    quat_to_rotvec,
    rotation_distance,
    slerp,
)
from real.interfaces import (
    Arm,
    ArmState,
    ConnectionLost,
    DriverError,
    NotConnected,
    require_package,
)

__all__ = ["UR5Arm", "UR5Config", "pose_to_ur", "ur_to_pose"]

log = logging.getLogger(__name__)


def pose_to_ur(pose: np.ndarray) -> list[float]:
    """xyz + quaternion xyzw → ur-rtde ``[x, y, z, rx, ry, rz]`` (rotation vector, rad)."""
    pose = np.asarray(pose, dtype=np.float64)
    return [*pose[:3].tolist(), *quat_to_rotvec(normalize_quat(pose[3:])).tolist()]


def ur_to_pose(ur_pose) -> np.ndarray:
    """ur-rtde ``[x, y, z, rx, ry, rz]`` → xyz + quaternion xyzw."""
    v = np.asarray(ur_pose, dtype=np.float64)
    if v.shape != (6,):
        raise DriverError(f"UR pose must have 6 values, got {v.shape}")
    return np.concatenate([v[:3], quat_from_rotvec(v[3:])])


@dataclass(frozen=True)
class UR5Config:
    """Args:
        ip: the controller's address; no default on purpose.
        servo_hz: servoL rate (the UR's RTDE runs at 125 Hz on CB3, 500 Hz on e-Series).
        control_period: the env's period (s) over which each target is interpolated.
        lookahead_time: servoL smoothing, 0.03–0.2 s.
        gain: servoL proportional gain, 100–2000.
        max_speed / max_rot_speed: caps on the interpolated motion (m/s, rad/s).
        stop_deceleration: servoStop deceleration (m/s²).
        target_timeout: no target for this long stops servoing (s).
        wrench_frame: ``"base"`` or ``"tcp"``.
    """

    ip: str
    servo_hz: float = 125.0
    control_period: float = 0.1
    lookahead_time: float = 0.1
    gain: float = 300.0
    max_speed: float = 0.25
    max_rot_speed: float = 1.0
    stop_deceleration: float = 2.0
    target_timeout: float = 0.5
    wrench_frame: str = "base"

    def __post_init__(self) -> None:
        if not isinstance(self.ip, str) or not self.ip:
            raise ValueError(f"UR5 ip must be the controller's address, got {self.ip!r}")
        checks = {
            "servo_hz": 10 <= self.servo_hz <= 500,
            "control_period": 0 < self.control_period <= 1,
            "lookahead_time": 0.03 <= self.lookahead_time <= 0.2,
            "gain": 100 <= self.gain <= 2000,
            "max_speed": 0 < self.max_speed <= 1.0,
            "max_rot_speed": 0 < self.max_rot_speed <= 3.0,
            "stop_deceleration": 0 < self.stop_deceleration <= 10,
            "target_timeout": self.target_timeout > 0,
            "wrench_frame": self.wrench_frame in ("base", "tcp"),
        }
        ranges = {"servo_hz": "10…500 Hz", "control_period": "(0, 1] s",
                  "lookahead_time": "0.03…0.2 s", "gain": "100…2000",
                  "max_speed": "(0, 1] m/s", "max_rot_speed": "(0, 3] rad/s",
                  "stop_deceleration": "(0, 10] m/s²", "target_timeout": "> 0 s",
                  "wrench_frame": "'base' or 'tcp'"}
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"UR5 {name} must be {ranges[name]}, got {getattr(self, name)!r}")


def _default_control(ip: str):
    return require_package("rtde_control", "ur-rtde").RTDEControlInterface(ip)


def _default_receive(ip: str):
    return require_package("rtde_receive", "ur-rtde").RTDEReceiveInterface(ip)


def _default_dashboard(ip: str):
    client = require_package("dashboard_client", "ur-rtde").DashboardClient(ip)
    client.connect()
    return client


class UR5Arm(Arm):
    """See the module docstring. Factories ``(ip) -> interface`` are injectable for tests."""

    name = "UR5 arm"

    def __init__(self, config: UR5Config, *,
                 control_factory: Callable[[str], Any] = _default_control,
                 receive_factory: Callable[[str], Any] = _default_receive,
                 dashboard_factory: Callable[[str], Any] | None = _default_dashboard,
                 clock: Callable[[], float] = time.monotonic):
        self.config = config
        self._control_factory = control_factory
        self._receive_factory = receive_factory
        self._dashboard_factory = dashboard_factory
        self.clock = clock
        self._rc = None
        self._rr = None
        self._lock = threading.Lock()  # guards the target fields and every _rc call
        self._target: np.ndarray | None = None
        self._from: np.ndarray | None = None
        self._t_target = 0.0
        self._servoing = False
        self._stop_request = threading.Event()
        self._quit = threading.Event()
        self._thread: threading.Thread | None = None
        self._thread_error: BaseException | None = None
        self._last_command: np.ndarray | None = None
        self.ticks = 0

    # --- connection --------------------------------------------------------------------------

    @property
    def is_connected(self) -> bool:
        return self._rc is not None and self._rr is not None

    def connect(self) -> None:
        if self.is_connected:
            return
        try:
            self._rr = self._receive_factory(self.config.ip)
            self._rc = self._control_factory(self.config.ip)
        except ImportError:
            raise
        except Exception as exc:
            self._rc = self._rr = None
            raise ConnectionLost(
                f"cannot connect to the UR5 at {self.config.ip} over RTDE: {exc} (is the robot "
                f"on, in remote control, and the IP right?)") from exc
        self._quit.clear()
        self._thread_error = None
        self._thread = threading.Thread(target=self._servo_loop, name="ur5-servoL", daemon=True)
        self._thread.start()

    def disconnect(self) -> None:
        self.stop()
        self._quit.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        for iface in (self._rc, self._rr):
            if iface is None:
                continue
            for method in ("stopScript", "disconnect"):
                try:
                    getattr(iface, method, lambda: None)()
                except Exception as exc:
                    log.warning("UR5 %s failed: %r", method, exc)
        self._rc = self._rr = None

    def _check(self):
        if not self.is_connected:
            raise NotConnected(f"{self.name} at {self.config.ip} is not connected")
        if self._thread_error is not None:
            raise ConnectionLost(f"{self.name}: the servo thread stopped: "
                                 f"{self._thread_error!r}") from self._thread_error
        if hasattr(self._rr, "isConnected") and not self._rr.isConnected():
            raise ConnectionLost(f"{self.name} at {self.config.ip}: RTDE receive link lost")

    # --- the servo thread ----------------------------------------------------------------------

    def interpolated(self, now: float) -> np.ndarray | None:
        """The pose the servo thread commands at time ``now`` (None when not servoing)."""
        if self._target is None or self._from is None:
            return None
        c = self.config
        frac = np.clip((now - self._t_target) / c.control_period, 0.0, 1.0)
        pos = self._from[:3] + frac * (self._target[:3] - self._from[:3])
        quat = slerp(self._from[3:], self._target[3:], frac)
        return np.concatenate([pos, quat])

    def _servo_loop(self) -> None:
        period = 1.0 / self.config.servo_hz
        last = None
        next_tick = self.clock()
        try:
            while not self._quit.is_set():
                now = self.clock()
                with self._lock:
                    if self._stop_request.is_set() or (
                            self._servoing and now - self._t_target > self.config.target_timeout):
                        if self._servoing:
                            self._rc.servoStop(self.config.stop_deceleration)
                        self._servoing = False
                        self._target = self._from = None
                        self._stop_request.clear()
                        last = None
                    elif self._servoing:
                        cmd = self.interpolated(now)
                        if last is not None:
                            cmd = _cap_step(last, cmd, self.config.max_speed * period,
                                            self.config.max_rot_speed * period)
                        self._rc.servoL(pose_to_ur(cmd), 0.0, 0.0, period,
                                        self.config.lookahead_time, self.config.gain)
                        last = cmd
                        self._last_command = cmd
                        self.ticks += 1
                next_tick += period
                delay = next_tick - self.clock()
                if delay > 0:
                    self._quit.wait(delay)
                else:
                    next_tick = self.clock()
        except BaseException as exc:  # surfaced by the next API call
            self._thread_error = exc
            try:
                self._rc.servoStop(self.config.stop_deceleration)
            except Exception:
                pass

    # --- Arm -----------------------------------------------------------------------------------

    def read_state(self) -> ArmState:
        self._check()
        try:
            pose = ur_to_pose(self._rr.getActualTCPPose())
            vel = np.asarray(self._rr.getActualTCPSpeed(), dtype=np.float64)
            wrench = np.asarray(self._rr.getActualTCPForce(), dtype=np.float64)
        except DriverError:
            raise
        except Exception as exc:
            raise ConnectionLost(f"{self.name}: reading the state failed: {exc}") from exc
        if self.config.wrench_frame == "tcp":
            wrench = np.concatenate([_rotate_inv(pose[3:], wrench[:3]),
                                     _rotate_inv(pose[3:], wrench[3:])])
        return ArmState(pose, vel, wrench)

    def tcp_pose(self) -> np.ndarray:
        return self.read_state().tcp_pose

    def tcp_vel(self) -> np.ndarray:
        return self.read_state().tcp_vel

    def tcp_wrench(self) -> np.ndarray:
        return self.read_state().tcp_wrench

    def move_to(self, pose: np.ndarray) -> None:
        self._check()
        pose = np.asarray(pose, dtype=np.float64)
        now = self.clock()
        with self._lock:
            if self._servoing and self._target is not None:
                start = self.interpolated(now)  # continue from where the interpolation stands
            else:
                start = ur_to_pose(self._rr.getActualTCPPose())
            self._from = start
            self._target = np.concatenate([pose[:3], normalize_quat(pose[3:])])
            self._t_target = now
            self._servoing = True
            self._stop_request.clear()

    def stop(self) -> None:
        """Ask the servo thread to ``servoStop`` at its next tick (≤ one servo period)."""
        if self._rc is None:
            return
        self._stop_request.set()
        if self._thread is None or not self._thread.is_alive():
            try:
                self._rc.servoStop(self.config.stop_deceleration)
            except Exception as exc:
                log.warning("UR5 servoStop failed: %r", exc)
            return
        deadline = time.monotonic() + 5.0 / self.config.servo_hz
        while self._stop_request.is_set() and time.monotonic() < deadline:
            time.sleep(0.5 / self.config.servo_hz)

    def recover_errors(self) -> None:
        """Unlock a protective stop and restart the control script when it is not running."""
        self._check()
        protective = bool(getattr(self._rr, "isProtectiveStopped", lambda: False)())
        if protective and self._dashboard_factory is not None:
            dash = self._dashboard_factory(self.config.ip)
            try:
                dash.closeSafetyPopup()
                dash.unlockProtectiveStop()
            finally:
                getattr(dash, "disconnect", lambda: None)()
        if not bool(getattr(self._rc, "isProgramRunning", lambda: True)()):
            self._rc.reuploadScript()

    @property
    def servoing(self) -> bool:
        return self._servoing


def _cap_step(last: np.ndarray, cmd: np.ndarray, max_t: float, max_r: float) -> np.ndarray:
    d = cmd[:3] - last[:3]
    n = float(np.linalg.norm(d))
    pos = last[:3] + (d * (max_t / n) if n > max_t else d)
    ang = float(rotation_distance(last, cmd))
    quat = slerp(last[3:], cmd[3:], max_r / ang) if ang > max_r else cmd[3:]
    return np.concatenate([pos, quat])


def _rotate_inv(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Express base-frame vector ``v`` in the frame of rotation ``q`` (xyzw)."""
    qc = quat_conjugate(q)
    u, w = qc[:3], qc[3]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)
