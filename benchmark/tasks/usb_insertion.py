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

    **Clutter** (``assets/usb_hub``, CoACD parts; on by default, ``clutter=False`` removes it):
    the port sits in a hub — housing walls 10 mm thick around a 132 × 84 mm bay (inner faces at
    x = ±66, y = ±42 mm), 30 mm above the port's face, and the neighbouring ports at x = ±48 mm
    (blocks like the target's, flush with its face), each with a USB stick plugged in (18 × 9
    mm, 50 mm above the face; inner faces at x = ±33 mm). The demo's fingers and plug pass 15 mm
    from it at the closest; a stray of 2.3 cm along ±y or 2.7 cm along ±x touches it.
    ``info["clutter_contact"]`` / ``info["clutter_contacts"]`` count touching it.

    **Physics:** PhysX's persistent contact manifolds are off for this task (``enable_pcm``; the
    env option ``enable_pcm=True`` turns them back on): with them a phantom contact could lock the
    plug on the opening's edge.

    **Success Conditions:**
    - the shell is fully inserted: its end at least 11 mm deep (of 12 mm: within
      ``seat_tolerance`` = 1 mm of the body resting on the port's face) and within 1 mm of the
      opening's axis (``lateral_tolerance``).
    """

    task_name = "usb_insertion"
    grasp_height = 0.015
    # PhysX's persistent contact manifolds made a phantom contact 11.7 mm deep when the shell's
    # tip rested on the opening's edge (0.2 mm in, 0.5-4 mm off the axis), its push balanced
    # by another contact's: the plug stayed there for good, three full-action pulls (1 cm
    # targets) moving it 0.01 mm. It
    # came in 12 of one policy's 50 evaluation episodes, none without them; the demo replays
    # either way (tests/test_tasks_insertion.py, docs/results/phantom_contacts/).
    enable_pcm = False
