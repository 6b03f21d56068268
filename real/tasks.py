"""The six tasks' robots, safety ranges and action scales (DESIGN.md "Tasks"; paper Tables A.2,
A.3 and the appendix). A lab config may override every number; these are the defaults."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ACTION_SCALES", "ROBOTS", "TASKS", "TaskLimits"]

ROBOTS = ("franka", "ur5")

#: metres and radians per unit action, per robot
ACTION_SCALES = {"franka": (0.01, 0.06), "ur5": (0.005, 0.05)}


@dataclass(frozen=True)
class TaskLimits:
    robot: str
    translation_low: tuple[float, float, float]
    translation_high: tuple[float, float, float]
    rotation_range: float


TASKS = {
    "plug_insertion": TaskLimits("franka", (-0.03, -0.03, -0.16), (0.03, 0.03, 0.01), 0.01),
    "usb_insertion": TaskLimits("franka", (-0.03, -0.03, -0.16), (0.03, 0.03, 0.01), 0.01),
    "tape_hanging": TaskLimits("ur5", (-0.04, -0.04, -0.16), (0.04, 0.04, 0.01), 0.0225),
    "hanger_hanging": TaskLimits("ur5", (-0.04, -0.04, -0.21), (0.04, 0.04, 0.01), 0.0225),
    "spoon_hanging": TaskLimits("ur5", (-0.04, -0.04, -0.15), (0.04, 0.04, 0.01), 0.0225),
    "drawer_opening": TaskLimits("ur5", (-0.01, -0.035, -0.10), (0.01, 0.01, 0.04), 0.0225),
}
