"""What the four UR5 + Inspire hand tasks share (hanging: :mod:`benchmark.tasks.hanging`; drawer:
:mod:`benchmark.tasks.drawer_opening`): the agent (:mod:`benchmark.tasks.ur5`), the fixture built
from its CoACD convex parts, the nominal hand orientation and grasp, the reset pose from the goal,
the hand observation, the scene description and the wrist cameras. Everything robot-neutral (the
reset by IK with the arm's repeatability, the safety box, the wrench, the readings) is
:class:`benchmark.tasks.base.HoldingTask`, shared with the Franka insertion tasks.

Frames: the UR5's base is the world origin. At the nominal orientation :data:`HAND_DOWN` the
fingers point down (TCP ``z`` = world ``-z``) and the palm faces world ``+x`` (TCP ``y``), toward
the fixture; the held object's axes are then the world's (its grasp is :data:`HAND_DOWN` again,
a half turn, so object frame = world axes at the nominal pose).

Physics: 250 Hz as the insertion tasks (the millimetre-scale clearances of the spoon's slot and
the hanger's curve around the hook), 10 Hz control, UR5 action scale 0.005 m / 0.05 rad. The
solver runs 8 position iterations (the Franka tasks 15): the arm + hand articulation has 30 links
and PhysX's step was 80 % of an env step at 15 (about 110 env steps/s); at 8 it is about 180,
and the demos, the stuck cases and the recoveries behave the same (re-recorded and re-tested).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import sapien
import sapien.physx as physx
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils

from autoserl.pose import compose, inverse
from autoserl.scene import ConvexBody, SceneDescription, box_part
from benchmark.tasks.base import HoldingTask, safety_box_metadata
from benchmark.tasks.franka import pose_to_sapien
from benchmark.tasks.ur5 import REST_ARM, HoldingUR5, holding_ur5

__all__ = ["HAND_DOWN", "UR5Task", "inspire_hand_body"]

# TCP z down, TCP y (palm normal) along world +x: a half turn about (1, 1, 0)/sqrt(2), xyzw.
HAND_DOWN = np.array([np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0])



def inspire_hand_body() -> ConvexBody:
    """The Inspire hand's collision geometry as boxes in the TCP frame, for the planner: the
    wrist flange, the palm and the closed fingers (from the RH56DFX-2LR meshes' bounds in the
    grasp pose; the TCP sits 40 mm in front of the palm, 190 mm out from the flange)."""
    return ConvexBody("inspire_hand", parts=[
        box_part((0.06, 0.06, 0.08), (0.0, -0.04, -0.15)),
        box_part((0.082, 0.054, 0.128), (0.001, -0.04, -0.066)),
        box_part((0.08, 0.03, 0.04), (0.0, -0.02, 0.0)),
    ])


class UR5Task(HoldingTask):
    """Base of the UR5 tasks (see the module docstring). A task sets its assets (through
    ``task_name`` and :data:`benchmark.assets.specs.TASK_ASSETS`), ``fixture_xyz``,
    :meth:`goal_tcp_pose`, ``start_offset`` (reset pose minus goal pose) and its evaluation."""

    robot_name: ClassVar[str] = "ur5_inspire_right"
    tcp_link_name: ClassVar[str] = "tcp"
    arm_dof: ClassVar[int] = 6
    end_effector_key: ClassVar[tuple[str, int]] = ("hand", 6)
    action_scale: ClassVar[tuple[float, float]] = (0.005, 0.05)
    translation_low: ClassVar[tuple[float, float, float]] = (-0.04, -0.04, -0.16)
    translation_high: ClassVar[tuple[float, float, float]] = (0.04, 0.04, 0.01)
    rotation_range: ClassVar[float] = 0.0225
    fixture_xyz: ClassVar[tuple[float, float, float]] = (0.5, 0.0, 0.15)
    start_offset: ClassVar[tuple[float, float, float]] = (0.0, 0.0, 0.15)
    # Two cameras on the hand's wrist, either side of the palm, looking at the held object.
    wrist_camera_link: ClassVar[str] = "right_hand_wrist_base_link"
    wrist_camera_eye: ClassVar[tuple[float, float, float]] = (0.08, -0.03, 0.10)
    wrist_camera_target: ClassVar[tuple[float, float, float]] = (0.0, 0.04, 0.26)
    wrist_camera_up: ClassVar[tuple[float, float, float]] = (0.0, 1.0, 0.0)
    solver_position_iterations: ClassVar[int] = 8
    fixture_friction: ClassVar[float] = 0.4
    held_friction: ClassVar[float] = 0.4
    fixture_color: ClassVar[tuple[float, float, float, float]] = (0.75, 0.75, 0.78, 1.0)
    held_color: ClassVar[tuple[float, float, float, float]] = (0.2, 0.4, 0.8, 1.0)

    # --- geometry (no simulator needed) -----------------------------------------------------

    @classmethod
    def fixture_pose(cls) -> np.ndarray:
        return np.array([*cls.fixture_xyz, 0.0, 0.0, 0.0, 1.0])

    @classmethod
    def grasp(cls) -> np.ndarray:
        """The held object's frame in the TCP frame: at the TCP, axes = world at HAND_DOWN."""
        return np.array([0.0, 0.0, 0.0, *HAND_DOWN])

    @classmethod
    def goal_tcp_pose(cls) -> np.ndarray:
        raise NotImplementedError

    @classmethod
    def inserted_tcp_pose(cls) -> np.ndarray:
        """The goal TCP pose (the name the contract env and the demo recorder read)."""
        return cls.goal_tcp_pose()

    @classmethod
    def reset_tcp_pose(cls) -> np.ndarray:
        pose = cls.goal_tcp_pose()
        pose[:3] += np.asarray(cls.start_offset)
        return pose

    @classmethod
    def held_pose_at(cls, tcp_pose: np.ndarray) -> np.ndarray:
        """Where the held object is when the TCP is at ``tcp_pose``."""
        return compose(np.asarray(tcp_pose, dtype=np.float64), cls.grasp())

    @classmethod
    def tcp_pose_for(cls, held_pose: np.ndarray) -> np.ndarray:
        """The TCP pose that puts the held object at ``held_pose``."""
        return compose(np.asarray(held_pose, dtype=np.float64), inverse(cls.grasp()))

    @classmethod
    def _make_agent_class(cls) -> type[HoldingUR5]:
        return holding_ur5(f"{cls.task_name}_ur5", cls.held_object(), cls.action_scale,
                           cls.safety_box())

    @classmethod
    def scene_fixtures(cls) -> list[ConvexBody]:
        _, fixture = cls.assets()
        return [ConvexBody(fixture.name, cls.fixture_pose(),
                           mesh_files=[str(p) for p in fixture.part_paths])]

    @classmethod
    def success_region(cls) -> dict[str, Any]:
        raise NotImplementedError

    @classmethod
    def scene_description(cls, clutter: bool = True) -> SceneDescription:
        """The engine-neutral scene of DESIGN.md: the fixture's CoACD parts at its pose, the
        clutter around it (unless ``clutter=False``), the held object with its grasp, the Inspire
        hand as boxes in the TCP frame; the success region, reset pose and safety box in
        ``metadata``."""
        held, _ = cls.assets()
        box = cls.safety_box()
        obj = ConvexBody(held.name, cls.grasp(), mesh_files=[str(p) for p in held.part_paths])
        return SceneDescription(
            fixtures=[*cls.scene_fixtures(), *([cls.clutter_body()] if clutter else [])],
            held_object=obj, end_effector=inspire_hand_body(),
            metadata={
                "task": cls.task_name,
                "source": f"benchmark.tasks ({cls.__name__})",
                "robot": "ur5 + inspire RH56DFX-2LR right hand, base at the origin; TCP link tcp",
                "reset_tcp_pose": cls.reset_tcp_pose().tolist(),
                "goal_tcp_pose": cls.goal_tcp_pose().tolist(),
                "success": cls.success_region(),
                "safety_box": safety_box_metadata(box),
            })

    # --- ManiSkill hooks ----------------------------------------------------------------------

    @property
    def _default_human_render_camera_configs(self):
        x, y, z = self.fixture_xyz
        pose = sapien_utils.look_at(eye=[x - 0.35, y + 0.35, z + 0.25], target=[x, y, z])
        return CameraConfig("render_camera", pose, 512, 512, fov=0.8, near=0.01, far=5.0)

    def _load_scene(self, options: dict):
        _, fixture = self.assets()
        material = physx.PhysxMaterial(self.fixture_friction, self.fixture_friction, 0.0)
        builder = self.scene.create_actor_builder()
        for path in fixture.part_paths:
            builder.add_convex_collision_from_file(str(path), material=material)
        if self.scene.can_render():
            builder.add_visual_from_file(str(fixture.source_mesh), material=(
                sapien.render.RenderMaterial(base_color=list(self.fixture_color))))
        builder.initial_pose = pose_to_sapien(self.fixture_pose())
        self.fixture = builder.build_static(name=fixture.name)
        self._load_clutter()

    @property
    def _default_sim_config(self):
        config = super()._default_sim_config
        config.scene_config.solver_position_iterations = self.solver_position_iterations
        return config

    def rest_arm_qpos(self) -> np.ndarray:
        return np.asarray(REST_ARM, dtype=np.float64)

    def _hand_qpos(self, qpos: np.ndarray) -> np.ndarray:
        # IK works on angles modulo 2π: bring the arm's joints into [-π, π) (inside the ±2π
        # limits, which PhysX would otherwise enforce with a kick)
        qpos[:self.arm_dof] = (qpos[:self.arm_dof] + np.pi) % (2 * np.pi) - np.pi
        qpos[self.arm_dof:] = self.agent.finger_qpos[self.arm_dof:]
        return qpos

    def end_effector_reading(self) -> np.ndarray:
        """``hand (6)``: the finger angles, 1 open, 0 closed (:meth:`HoldingUR5.hand_angles`)."""
        return self.agent.hand_angles()

    def end_effector_noise(self, noise) -> float:
        return noise.hand

    def evaluate(self) -> dict:
        import torch

        info = self.evaluation_info()
        return {k: torch.tensor([v]) for k, v in info.items()
                if isinstance(v, (bool, float, int))}

    def tcp_speed(self) -> float:
        return float(np.linalg.norm(self.tcp_velocity()[:3]))
