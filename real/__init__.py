"""Real robots for AutoSERL: drivers, the real-robot env, lab configs, demo recording.

* :mod:`real.interfaces` — ``Arm``, ``Gripper``, ``Hand``, ``Camera``, ``Teleop`` and the typed
  errors (``DriverTimeout``, ``ConnectionLost``, ``ProtocolError``, ``MissingDriverPackage``).
* Drivers: :mod:`real.franka` (franky-control), :mod:`real.ur5` (ur-rtde), :mod:`real.inspire`
  (RS-485 serial and Modbus TCP), :mod:`real.realsense` (pyrealsense2), :mod:`real.spacemouse`
  (pyspacemouse). Hardware SDKs are imported only when a driver connects
  (``pip install 'autoserl[robots]'``).
* :class:`real.env.RealRobotEnv` — the DESIGN.md env contract over the drivers.
* :mod:`real.config` — one validated TOML/JSON file per robot and task (``real/configs/``).
* :mod:`real.demo` — record / replay the demonstration, suggest recover points.
* :mod:`real.fakes` — a simulated arm, a fake Inspire hand on a pseudo-terminal and on a
  loopback Modbus server, and in-memory devices, for tests without hardware.
"""

from real.config import ConfigError, RealConfig, load_config, parse_config
from real.env import EnvSettings, RealRobotEnv, RegionSuccess
from real.interfaces import (
    Arm,
    Camera,
    ConnectionLost,
    DriverError,
    DriverTimeout,
    Gripper,
    Hand,
    MissingDriverPackage,
    ProtocolError,
    Teleop,
)
from real.safety import RobotFault, SafetyError, UnsafeActionError

__all__ = [
    "Arm",
    "Camera",
    "ConfigError",
    "ConnectionLost",
    "DriverError",
    "DriverTimeout",
    "EnvSettings",
    "Gripper",
    "Hand",
    "MissingDriverPackage",
    "ProtocolError",
    "RealConfig",
    "RealRobotEnv",
    "RegionSuccess",
    "RobotFault",
    "SafetyError",
    "Teleop",
    "UnsafeActionError",
    "load_config",
    "parse_config",
]
