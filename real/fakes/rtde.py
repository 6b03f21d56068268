"""Fake ur-rtde interfaces (``RTDEControlInterface`` / ``RTDEReceiveInterface`` /
``DashboardClient``) sharing one robot state, for testing :class:`real.ur5.UR5Arm` without a UR.

The fake robot goes exactly where each ``servoL`` puts it; every call is logged with its time.
"""

from __future__ import annotations

import threading
import time

import numpy as np

__all__ = ["FakeURRobot"]


class FakeURRobot:
    """One fake controller; ``control(ip)``, ``receive(ip)``, ``dashboard(ip)`` are the
    factories :class:`real.ur5.UR5Arm` takes."""

    def __init__(self, tcp_pose=(0.4, 0.0, 0.3, 3.14159, 0.0, 0.0)):
        self.lock = threading.Lock()
        self.tcp = list(map(float, tcp_pose))  # UR order: xyz + rotation vector
        self.force = [0.0] * 6
        self.servo_calls: list[tuple[float, list[float], tuple]] = []
        self.servo_stops: list[float] = []
        self.protective_stop = False
        self.program_running = True
        self.connected = True
        self.unlocks = 0
        self.reuploads = 0
        self.fail_servo = False

    # factories
    def control(self, ip: str):
        return _Control(self)

    def receive(self, ip: str):
        return _Receive(self)

    def dashboard(self, ip: str):
        return _Dashboard(self)


class _Control:
    def __init__(self, robot: FakeURRobot):
        self.r = robot

    def servoL(self, pose, speed, acceleration, t, lookahead, gain):
        if self.r.fail_servo:
            raise RuntimeError("RTDE control script is not running")
        with self.r.lock:
            self.r.servo_calls.append((time.monotonic(), list(pose), (t, lookahead, gain)))
            self.r.tcp = list(map(float, pose))
        return True

    def servoStop(self, a=10.0):
        self.r.servo_stops.append(time.monotonic())
        return True

    def isProgramRunning(self):
        return self.r.program_running

    def reuploadScript(self):
        self.r.reuploads += 1
        self.r.program_running = True
        return True

    def stopScript(self):
        self.r.program_running = False

    def disconnect(self):
        pass


class _Receive:
    def __init__(self, robot: FakeURRobot):
        self.r = robot

    def getActualTCPPose(self):
        with self.r.lock:
            return list(self.r.tcp)

    def getActualTCPSpeed(self):
        return [0.0] * 6

    def getActualTCPForce(self):
        return list(self.r.force)

    def isConnected(self):
        return self.r.connected

    def isProtectiveStopped(self):
        return self.r.protective_stop

    def disconnect(self):
        pass


class _Dashboard:
    def __init__(self, robot: FakeURRobot):
        self.r = robot

    def closeSafetyPopup(self):
        pass

    def unlockProtectiveStop(self):
        self.r.unlocks += 1
        self.r.protective_stop = False

    def disconnect(self):
        pass


def rotvec_close(a, b, tol=1e-6) -> bool:
    return bool(np.allclose(a, b, atol=tol))
