"""USB insertion: a Franka inserts a USB-A plug into a port (paper §4, Fig. 6B)."""

from __future__ import annotations

from mani_skill.utils.registration import register_env

from benchmark.tasks.base import InsertionTask

__all__ = ["UsbInsertionTask"]


@register_env("AutoSERL-UsbInsertion-v1", max_episode_steps=300)
class UsbInsertionTask(InsertionTask):
    """
    **Task Description:**
    A Franka Panda holds a USB-A plug (``assets/usb_plug``: 16×8×22 mm body, 12.0×4.5 mm metal
    shell 12 mm long) pointing down and must insert it into a USB-A port lying face-up on a table
    (``assets/usb_port``: a 30×20×20 mm block with a blind 13.0×5.5 mm opening 14 mm deep, 0.5 mm
    clearance per side, collision-checked as its CoACD convex parts). The reset pose is 15 cm
    straight above the inserted pose; control is the 6-D normalized delta pose of DESIGN.md at
    10 Hz (0.01 m, 0.06 rad per unit), every target clipped to the paper's safety box
    (x, y ±0.03 m, z −0.16…+0.01 m, rotation ±0.01 rad per axis about the reset pose).

    **Grasp:** the plug is welded to the TCP by a fixed joint in the arm's articulation (it never
    slips under contact); the TCP sits 15 mm up the 22 mm body, so the finger pads end 5.75 mm
    above the port's face when the plug is seated. See :mod:`benchmark.tasks.franka`.

    **Randomizations:**
    - the reset TCP pose varies by the arm's repeatability: ±2 mm per axis, up to 0.5° about a
      random axis (the contract env adds sensor noise and the optional ±3 cm positional
      variation of §4.3).

    **Success Conditions:**
    - the shell is fully inserted: its end at least 11 mm deep (of 12 mm: within
      ``seat_tolerance`` = 1 mm of the body resting on the port's face) and within 1 mm of the
      opening's axis (``lateral_tolerance``).
    """

    task_name = "usb_insertion"
    grasp_height = 0.015
