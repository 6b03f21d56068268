"""The simulated tasks, one file each (ManiSkill 3 on SAPIEN, CPU physics).

``TASK_CLASSES`` maps a DESIGN.md task name to ``"module:Class"``; classes import lazily (ManiSkill
takes seconds to import), see :func:`task_class`.
"""

from __future__ import annotations

import importlib

__all__ = ["TASK_CLASSES", "task_class"]

TASK_CLASSES: dict[str, str] = {
    "plug_insertion": "benchmark.tasks.plug_insertion:PlugInsertionTask",
    "usb_insertion": "benchmark.tasks.usb_insertion:UsbInsertionTask",
    "tape_hanging": "benchmark.tasks.tape_hanging:TapeHangingTask",
    "hanger_hanging": "benchmark.tasks.hanger_hanging:HangerHangingTask",
    "spoon_hanging": "benchmark.tasks.spoon_hanging:SpoonHangingTask",
    "drawer_opening": "benchmark.tasks.drawer_opening:DrawerOpeningTask",
}


def task_class(name: str):
    """The ManiSkill task class of ``name``; ``ValueError`` lists the valid names."""
    try:
        target = TASK_CLASSES[name]
    except KeyError:
        raise ValueError(
            f"unknown task {name!r}; valid tasks: {', '.join(sorted(TASK_CLASSES))}") from None
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)
