"""What the three hanging tasks share (tape, spoon, hanger): the wall hook, threading the held
object's aperture (its hole, or the hanger curve's inside) over the hook's upturned tip, and the
success test "the aperture rests on the hook's curved region".

Geometry (:mod:`benchmark.assets.ur5_shapes`): the hook's bar sticks out of the wall toward the
robot (world ``-x``) and curves up into a tip at its free end; the held object is a flat body in
the world's ``y–z`` plane whose aperture axis is world ``x``. Threading = moving the aperture along
``+x`` over the tip (the aperture must surround the bar and the tip, a 8 × 20 mm column), then
lowering it onto the bar behind the tip: the tip then keeps it from sliding off.

Measures (hook frame, :meth:`HangingTask.hanging_state`, from the held object's pose):

* ``x`` of the aperture's plane, ``dy`` its centre's offset from the bar's axis, ``rim`` the
  height of its top rim above the bar's top face;
* ``progress`` (m): once the bar runs through the aperture (``|dy|`` within the aperture's
  half-width less the bar's, the aperture spanning the bar's section), how far the aperture's back
  face is past the tip's front face (``0`` touching it, about ``bar_width + thickness`` when fully
  behind the tip); before that, minus the aperture centre's distance from the threading entry (in
  front of the tip at the column's mid-height).

Success (checked at every control step, once the object has settled): the aperture's plane lies on
the seat (``seat_x[0] + thickness / 2 <= x <= seat_x[1] - thickness / 2``: behind the curve's
start, in front of the wall), the bar inside it laterally (``|dy| <= aperture_half_width -
bar_width / 2``), its top rim resting on the bar (``-rest_below <= rim <= rest_above``: from
0.5 mm below — PhysX's contact slop — to 1 mm above the bar's top face, where a faceted curve
touches the bar's edges), and the TCP nearly still (under ``settle_speed`` = 5 mm/s): the object
has come to rest on the hook.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from benchmark.demos.expert import Leg
from benchmark.demos.recover_points import RecoverPointRules
from benchmark.tasks.ur5_base import HAND_DOWN, UR5Task

__all__ = ["HangingTask"]


class HangingTask(UR5Task):
    """Base of the hanging tasks (see the module docstring)."""

    seat_target: ClassVar[float] = -0.02  # the aperture plane's x on the seat at the goal (m)
    goal_rim: ClassVar[float] = 0.0  # the top rim above the bar's top at the goal pose (m)
    rest_below: ClassVar[float] = 0.0005
    rest_above: ClassVar[float] = 0.001
    settle_speed: ClassVar[float] = 0.005  # m/s
    entry_gap: ClassVar[float] = 0.008  # the expert's hover in front of the tip (m)

    # --- geometry -----------------------------------------------------------------------------

    @classmethod
    def _aperture(cls) -> tuple[np.ndarray, np.ndarray, float]:
        held, _ = cls.assets()
        g = held.geometry
        return g.array("aperture_center"), g.array("aperture_size"), float(g["thickness"])

    @classmethod
    def _hook(cls):
        return cls.assets()[1].geometry

    @classmethod
    def column_center(cls) -> float:
        """Mid-height of the column the aperture must surround to pass the tip (hook frame)."""
        hook = cls._hook()
        return 0.5 * (float(hook["tip_top"]) - float(hook["bar_width"]))

    @classmethod
    def goal_tcp_pose(cls) -> np.ndarray:
        """Aperture plane at ``seat_target`` on the seat, centred on the bar, top rim
        ``goal_rim`` above the bar's top, at the nominal hand orientation."""
        centre, size, _ = cls._aperture()
        hook_xyz = np.asarray(cls.fixture_xyz)
        target = hook_xyz + [cls.seat_target, 0.0, cls.goal_rim - size[1] / 2]
        # the object's axes are the world's at HAND_DOWN: aperture centre = held origin + centre
        held_pose = np.array([*(target - centre), 0.0, 0.0, 0.0, 1.0])
        tcp = cls.tcp_pose_for(held_pose)
        tcp[3:] = HAND_DOWN
        return tcp

    @classmethod
    def entry_offset(cls) -> np.ndarray:
        """The threading entry relative to the goal TCP pose: the aperture's back face
        ``entry_gap`` in front of the tip, its centre at the column's mid-height."""
        centre, size, t = cls._aperture()
        hook = cls._hook()
        x = float(hook["tip_front_x"]) - t / 2 - cls.entry_gap
        z = cls.column_center()
        return np.array([x - cls.seat_target, 0.0, z - (cls.goal_rim - size[1] / 2)])

    @classmethod
    def expert_legs(cls) -> tuple[Leg, ...]:
        """A person's plan: over toward the robot side of the tip while coming down, down to the
        entry (pause, line up), thread over the tip, settle onto the seat."""
        e = cls.entry_offset()
        above = (float(e[0]) + 0.006, 0.004, float(e[2]) + 0.05)
        return (
            Leg(above, speed=0.5, pause=2, tolerance=0.004),
            Leg((float(e[0]), 0.0, float(e[2]) + 0.012), speed=0.35, pause=2, tolerance=0.002),
            Leg(tuple(float(v) for v in e), speed=0.25, pause=4, tolerance=0.0008),
            Leg((0.0, 0.0, float(e[2])), speed=0.25, pause=2, tolerance=0.0008),
            Leg((0.0, 0.0, -0.003), speed=0.15, until_success=True, max_steps=60),
        )

    @classmethod
    def recover_point_rules(cls) -> RecoverPointRules:
        """``rp1``: the aperture wholly behind the tip (progress at least bar width + thickness:
        its front face past the tip's inner face), threaded for good; ``rp0``: the last pause at
        least 12 mm from the threading entry with no contact (the hover above the entry)."""
        _, _, t = cls._aperture()
        w = float(cls._hook()["bar_width"])
        return RecoverPointRules(engage_depth=w + t, clearance=0.012)

    @classmethod
    def success_region(cls) -> dict[str, Any]:
        hook = cls._hook()
        centre, size, t = cls._aperture()
        return {"kind": "aperture on the hook's seat", "seat_x": list(hook["seat_x"]),
                "thickness": t, "aperture_size": size.tolist(),
                "rim_band": [-cls.rest_below, cls.rest_above],
                "settle_speed": cls.settle_speed}

    # --- evaluation ---------------------------------------------------------------------------

    def _after_reconfigure(self, options):
        super()._after_reconfigure(options)
        centre, size, t = self._aperture()
        hook = self._hook()
        self._centre, self._half = centre, 0.5 * size
        self._thickness = t
        self._w = float(hook["bar_width"])
        self._tip_front = float(hook["tip_front_x"])
        self._seat = [float(v) for v in hook["seat_x"]]
        self._entry = np.array([self._tip_front - t / 2, 0.0, self.column_center()])
        self._hook_xyz = np.asarray(self.fixture_xyz, dtype=np.float64)
        self._evaluation = self._evaluate_now()

    def hanging_state(self) -> dict[str, float]:
        """``x``, ``dy``, ``rim`` and ``progress`` of the aperture (see the module docstring)."""
        T = self._held_component.entity_pose.to_transformation_matrix()
        c = T[:3, :3] @ self._centre + T[:3, 3] - self._hook_xyz  # hook frame (axes = world)
        half_y, half_z = self._half
        rim = float(c[2] + half_z)
        dy = float(c[1])
        threaded = (abs(dy) <= half_y - self._w / 2 + 0.001 and rim > -0.001
                    and c[2] - half_z < -self._w)
        back = float(c[0] + self._thickness / 2)
        if threaded and back > self._tip_front - 0.03:
            progress = back - self._tip_front
        else:
            progress = -float(np.linalg.norm(c - self._entry))
        return {"x": float(c[0]), "dy": dy, "rim": rim, "progress": progress}

    def _evaluate_now(self) -> dict[str, Any]:
        s = self.hanging_state()
        t = self._thickness
        on_seat = self._seat[0] + t / 2 <= s["x"] <= self._seat[1] - t / 2
        inside = abs(s["dy"]) <= self._half[0] - self._w / 2
        resting = -self.rest_below <= s["rim"] <= self.rest_above
        settled = self.tcp_speed() < self.settle_speed
        s["success"] = bool(on_seat and inside and resting and settled)
        return s

    def evaluation_info(self) -> dict[str, Any]:
        e = self._evaluation
        return {"success": e["success"], "progress": e["progress"], "aperture_x": e["x"],
                "aperture_dy": e["dy"], "rim_height": e["rim"]}
