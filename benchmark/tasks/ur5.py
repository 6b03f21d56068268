"""The UR5 + Inspire hand of the hanging and drawer tasks: one ManiSkill agent, the URDF of
:mod:`benchmark.assets.ur5`, holding the task's object, driven by the same Cartesian impedance
controller as the Franka (:class:`benchmark.tasks.franka.CartesianImpedanceController`) at the UR5
action scale (0.005 m, 0.05 rad per unit, paper appendix).

Grasp: the fixed-joint weld of :mod:`benchmark.tasks.holding` (the documented fallback for a
physical grasp): the object is welded to the ``tcp`` link in front of the palm, the fingers are
driven to a closed pose around it (:data:`GRASP_FINGERS`) and kept there by stiff PD drives. All
collisions inside the articulation are off (``disable_self_collisions``), so the fingers never
push on the welded object and never pollute the wrench; fingers, palm and arm still collide with
the scene. A fingers-only grasp of these objects was not attempted: the weld is the same ideal
grasp the Franka tasks use, and it never slips under contact.

Hand observation: :meth:`HoldingUR5.hand_angles`, the six actuated joints in the real hand's
register order (little, ring, middle, index, thumb bend, thumb rotation), normalized like the real
hand's angle registers (``angle / 1000``): 1 open, 0 fully closed.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import sapien
from mani_skill.agents.base_agent import BaseAgent, Keyframe

from autoserl.pose import SafetyBox
from benchmark.assets.ur5 import ARM_JOINTS, HAND_ACTIVE_JOINTS, hand_source, resolved_urdf
from benchmark.tasks.franka import CartesianImpedanceConfig, HeldObject
from benchmark.tasks.holding import HoldingAgentMixin, build_holding_articulation

__all__ = ["GRASP_FINGERS", "HoldingUR5", "TCP_LINK", "holding_ur5"]

TCP_LINK = "tcp"
# Closed-around-the-object pose of the actuated hand joints (rad), in HAND_ACTIVE_JOINTS order.
GRASP_FINGERS = (-0.9, -0.9, -0.9, -0.9, -0.3, -1.1)
# A comfortable UR5 configuration with the hand pointing down 45 cm in front of the base,
# palm toward +x, elbow up (the IK seed of every reset).
REST_ARM = (2.87, -1.74, 1.40, -1.24, -1.57, 2.87)


def _mimic_table() -> dict[str, tuple[str, float, float]]:
    """``joint -> (leader, multiplier, offset)`` from the hand's URDF ``<mimic>`` tags."""
    table = {}
    for joint in ET.parse(hand_source()).getroot().iter("joint"):
        mimic = joint.find("mimic")
        if mimic is not None:
            table[joint.get("name")] = (mimic.get("joint"), float(mimic.get("multiplier", 1)),
                                        float(mimic.get("offset", 0)))
    return table


class HoldingUR5(HoldingAgentMixin, BaseAgent):
    """UR5 + Inspire RH56 right hand holding a task's object (see the module docstring).

    Not registered by itself: :func:`holding_ur5` makes one subclass per task, carrying the
    object, the action scale and the task's safety box.
    """

    uid = "autoserl_holding_ur5"
    disable_self_collisions = True
    held: HeldObject
    controller_config: CartesianImpedanceConfig
    keyframes = dict(rest=Keyframe(qpos=np.zeros(0), pose=sapien.Pose()))
    arm_joint_names = list(ARM_JOINTS)
    hand_stiffness = 5.0  # N·m/rad on every hand joint (holds the finger pose against contact)
    hand_damping = 0.05
    hand_force_limit = 2.0
    # Rotor inertia on every joint (kg·m²): the hand's links are a few grams with principal
    # moments down to 0 (the thumb's base), which PhysX cannot integrate when the arm accelerates;
    # real finger and arm drives carry far more reflected inertia than this.
    hand_armature = 1e-4
    arm_armature = 0.05

    def _load_articulation(self, initial_pose=None):
        build_holding_articulation(self, resolved_urdf(), TCP_LINK, self.held, initial_pose,
                                   decorate=self._add_arm_visuals)

    def _add_arm_visuals(self, builder) -> None:
        """The arm's collision cylinders as grey visuals, when the scene can render."""
        if not self.scene.can_render():
            return
        material = sapien.render.RenderMaterial(base_color=[0.7, 0.72, 0.75, 1.0])
        for link in builder.link_builders:
            for record in list(link.collision_records):
                if record.type == "cylinder":
                    link.add_cylinder_visual(record.pose, record.radius, record.length,
                                             material=material)

    def _after_init(self):
        super()._after_init()  # HoldingAgentMixin: the controller and the held link
        robot = self.robot._objs[0]
        names = [self._bare(j.name) for j in robot.active_joints]
        self.arm_indices = np.array([names.index(n) for n in ARM_JOINTS])
        self.hand_indices = np.array([names.index(n) for n in HAND_ACTIVE_JOINTS])
        self.finger_qpos = self._finger_pose(names)
        for joint, name, target in zip(robot.active_joints, names, self.finger_qpos):
            if name in ARM_JOINTS:
                joint.set_armature([self.arm_armature])
                continue
            joint.set_armature([self.hand_armature])
            joint.set_drive_property(self.hand_stiffness, self.hand_damping,
                                     self.hand_force_limit, "force")
            joint.set_drive_target(float(target))
        lower = np.array([robot.active_joints[i].limit[0][0] for i in self.hand_indices])
        self._hand_closed = lower  # every actuated joint closes toward its lower limit, open at 0

    def _bare(self, name: str) -> str:
        """A joint's URDF name (ManiSkill may prefix the articulation's name)."""
        for known in (*ARM_JOINTS, *_mimic_table(), *HAND_ACTIVE_JOINTS):
            if name.endswith(known):
                return known
        return name

    def _finger_pose(self, names: list[str]) -> np.ndarray:
        """Joint positions of every active joint for the grasp pose (arm entries 0)."""
        q = dict(zip(HAND_ACTIVE_JOINTS, GRASP_FINGERS))
        mimic = _mimic_table()
        for _ in range(3):  # mimic chains are at most two deep (thumb IP -> MCP -> CMC pitch)
            for joint, (leader, mult, off) in mimic.items():
                if leader in q:
                    q[joint] = mult * q[leader] + off
        return np.array([q.get(n, 0.0) if n not in ARM_JOINTS else 0.0 for n in names])

    def hand_angles(self) -> np.ndarray:
        """The six actuated finger angles normalized like the real hand's registers: 1 open,
        0 closed (:data:`benchmark.assets.ur5.HAND_ACTIVE_JOINTS` order)."""
        q = self.robot._objs[0].qpos[self.hand_indices]
        return np.clip(1.0 - q / self._hand_closed, 0.0, 1.0)


def holding_ur5(uid: str, held: HeldObject, action_scale: tuple[float, float],
                safety_box: SafetyBox, **impedance) -> type[HoldingUR5]:
    """A :class:`HoldingUR5` subclass for one task (passed to ManiSkill as ``robot_uids``)."""
    config = CartesianImpedanceConfig(
        joint_names=list(ARM_JOINTS), tcp_link=TCP_LINK, action_scale=tuple(action_scale),
        safety_box=safety_box, **impedance)
    return type(f"HoldingUR5_{uid}", (HoldingUR5,),
                {"uid": uid, "held": held, "controller_config": config})
