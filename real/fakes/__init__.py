"""Fakes behind the real driver interfaces, for tests and for trying the stack without hardware.

Nothing here is imported by the drivers; tests and ``RealRobotEnv`` users pick them explicitly.
"""

from real.fakes.arm import ArmFault, SimArm, SimArmConfig
from real.fakes.devices import FakeCamera, FakeGripper, FakeHand, ScriptedTeleop
from real.fakes.inspire import FakeInspireModbusServer, FakeInspireSerialHand, InspireHandModel

__all__ = [
    "ArmFault",
    "FakeCamera",
    "FakeGripper",
    "FakeHand",
    "FakeInspireModbusServer",
    "FakeInspireSerialHand",
    "InspireHandModel",
    "ScriptedTeleop",
    "SimArm",
    "SimArmConfig",
]
