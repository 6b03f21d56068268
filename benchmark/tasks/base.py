"""The ManiSkill task classes the benchmark's tasks subclass.

:class:`HoldingTask` is what every task shares, whichever robot holds the object: the safety box,
the reset by IK with the arm's repeatability, the contact wrench and penetration, the numpy
readings. :class:`InsertionTask` is what the two Franka insertion tasks share; the UR5 tasks'
base is :class:`benchmark.tasks.ur5_base.UR5Task`.

An insertion task file only sets the class constants (which assets, where the TCP holds the
object, the docstring); everything else is here, once: the scene (a table, the fixture built
from its CoACD convex parts and the clutter around it, :meth:`HoldingTask._load_clutter`), the
agent (:mod:`benchmark.tasks.franka`), the episode initialisation, the success evaluation, the
contact wrench (and the clutter contacts) and the wrist cameras.

Frames: the robot's base is the world origin (identity), so "base frame" and "world frame" are
the same. Poses are xyz + quaternion **xyzw** (DESIGN.md); SAPIEN's wxyz appears only inside
:func:`benchmark.tasks.franka.pose_to_sapien` / ``sapien_to_pose``.

Physics: 250 Hz (25 substeps per 10 Hz control step), TGS solver, 15 position iterations,
contact offset 2 mm (ManiSkill's default 2 cm would make millimetre gaps touch early). 250 Hz is
the lowest rate, dividing into the 10 Hz control, at which a free plug goes fully into these
0.5 mm clearances in the platform notes' bare-PhysX measurement (100 Hz stopped it 0.5 mm in).
With the arm and its impedance drive here, an A/B of the closed-loop expert at 100, 250 and
500 Hz gave the same outcomes (in at ≤ 0.5 mm lateral error for the plug, ≤ 0.3 mm for the USB
plug, jammed from 0.7 mm; no interpenetration), so 250 Hz is a margin, kept for the notes' case;
it costs about half the speed of 100 Hz.

Episodes: ``_initialize_episode`` puts the arm at the start TCP pose by IK (pinocchio, seeded
with the nominal reset configuration); the scene is built once, not per episode (a rebuild costs
0.2 s: ``InsertionEnv(deterministic_resets=True)`` asks for it, see there).
"""

from __future__ import annotations

from functools import cached_property
from typing import Any, ClassVar

import numpy as np
import sapien
import sapien.physx as physx
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.structs.types import SceneConfig, SimConfig

from autoserl.pose import (
    SafetyBox,
    compose,
    inverse,
    normalize_quat,
    quat_from_rotvec,
    quat_multiply,
)
from autoserl.scene import ConvexBody, SceneDescription, box_part
from benchmark.assets import TASK_CLUTTER, Asset, insertion_state, load_asset, load_task_assets
from benchmark.assets.library import inserted_pose
from benchmark.tasks.franka import (
    FINGER_GAP,
    HeldObject,
    HoldingPanda,
    franka_hand_body,
    holding_panda,
    pose_to_sapien,
    sapien_to_pose,
)

__all__ = ["DOWN", "HoldingTask", "InsertionTask", "jittered", "sample_jitter"]

_ASSETS: dict[str, tuple[Asset, Asset]] = {}

# The TCP pointing down: 180° about the base x axis (xyzw); fingers close along the base y axis.
DOWN = np.array([1.0, 0.0, 0.0, 0.0])


def sample_jitter(rng: np.random.Generator, translation: float, rotation: float) -> tuple:
    """A uniform offset within ±``translation`` per axis and a rotation of at most ``rotation``
    rad about a random axis: the arm's reset repeatability."""
    dt = rng.uniform(-translation, translation, size=3)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return dt, axis * rng.uniform(0.0, rotation)


def jittered(pose: np.ndarray, dt: np.ndarray, drot: np.ndarray) -> np.ndarray:
    quat = normalize_quat(quat_multiply(quat_from_rotvec(drot), pose[3:]))
    return np.concatenate([pose[:3] + dt, quat])


def safety_box_metadata(box) -> dict[str, list[float]]:
    """A task's safety box as plain lists, for the scene description's metadata."""
    return {"translation_low": box.translation_low.tolist(),
            "translation_high": box.translation_high.tolist(),
            "rotation_low": box.rotation_low.tolist(),
            "rotation_high": box.rotation_high.tolist()}


class HoldingTask(BaseEnv):
    """What every task of the benchmark shares, whichever robot holds the object: ManiSkill
    setup (CPU physics, sparse reward, the agent class per task), the safety box from the reset
    pose and the paper's ranges, the reset by IK (pinocchio) with the arm's repeatability, the
    contact wrench and penetration read after every control step, and the numpy readings
    (:meth:`tcp_pose`, :meth:`tcp_velocity`, :meth:`held_pose`, :attr:`wrench`,
    :attr:`penetration`).

    A subclass supplies: :meth:`reset_tcp_pose`, :meth:`_make_agent_class`, ``_load_scene``,
    :meth:`_evaluate_now` (the value :attr:`evaluation` holds), :meth:`evaluation_info`,
    :meth:`end_effector_reading`, :meth:`grasp` (the held object in the TCP frame),
    ``tcp_link_name`` / ``arm_dof`` and :meth:`_hand_qpos`.
    """

    SUPPORTED_ROBOTS = None
    SUPPORTED_OBS_MODES = ("none", "state_dict", "state", "sensor_data", "any_textures")
    SUPPORTED_REWARD_MODES = ("sparse", "none")

    task_name: ClassVar[str] = ""
    robot_name: ClassVar[str] = ""
    tcp_link_name: ClassVar[str] = ""
    arm_dof: ClassVar[int] = 0
    end_effector_key: ClassVar[tuple[str, int]] = ("gripper", 1)  # observation key, size
    translation_low: ClassVar[tuple[float, float, float]] = (-0.03, -0.03, -0.16)
    translation_high: ClassVar[tuple[float, float, float]] = (0.03, 0.03, 0.01)
    rotation_range: ClassVar[float] = 0.01  # rad, per axis (paper Table A.3)
    action_scale: ClassVar[tuple[float, float]] = (0.01, 0.06)
    repeatability: ClassVar[tuple[float, float]] = (0.002, np.deg2rad(0.5))  # reset jitter
    # TCP axes along which / about which the held object's seat in the hand varies from one
    # episode to the next (benchmark.tasks.imperfections.GraspVariation): (lateral, rotation)
    grasp_free_axes: ClassVar[tuple[str, str]] = ("xy", "z")
    sim_freq: ClassVar[int] = 250
    control_freq: ClassVar[int] = 10
    camera_size: ClassVar[int] = 128
    # The two wrist cameras (``wrist_1`` at +x of the mount link, ``wrist_2`` mirrored at -x):
    # the link they ride on, and the first one's eye, target and up in that link's frame.
    wrist_camera_link: ClassVar[str] = ""
    wrist_camera_eye: ClassVar[tuple[float, float, float]] = (0.0, 0.0, 0.0)
    wrist_camera_target: ClassVar[tuple[float, float, float]] = (0.0, 0.0, 1.0)
    wrist_camera_up: ClassVar[tuple[float, float, float]] = (0.0, 1.0, 0.0)
    held_friction: ClassVar[float] = HeldObject.friction
    # How fast PhysX may push the robot's links (the held object is one) out of a penetration.
    # Its default is unbounded (1e32 m/s): a plug pressed a millimetre into a finger while the
    # hand met the clutter was thrown out within a substep and the arm with it — 358 N, 3.5 cm
    # and a 1.37 rad twist in one control step, then 7 cm beyond the safety box (measured in
    # a SERL run's replayed episode; twists over 0.1 rad, up to 1.45 rad, were in the replay
    # buffers of 15 of 17 plug and USB training runs). Replaying that run's 17 episodes'
    # actions, the largest twist was 0.148 rad at 1 m/s and 0.058 rad at 0.2 m/s: twice the
    # fastest commanded motion (1 cm per 0.1 s step), so a millimetre's penetration still
    # clears within two substeps.
    max_depenetration_velocity: ClassVar[float] = 0.2
    # PhysX's persistent contact manifolds (PCM) for convex pairs; a task or an env option
    # (``InsertionEnv(enable_pcm=...)``) may turn them off where they make phantom contacts.
    enable_pcm: ClassVar[bool] = True
    held_color: ClassVar[tuple[float, float, float, float]] = (0.15, 0.15, 0.15, 1.0)

    def __init__(self, *args, camera_size: int | None = None, clutter: bool = True,
                 enable_pcm: bool | None = None, **kwargs):
        if camera_size is not None:
            self.camera_size = int(camera_size)
        if enable_pcm is not None:  # read by _default_sim_config while the scene is built
            self.enable_pcm = bool(enable_pcm)
        self.clutter = bool(clutter)  # build the clutter around the target (_load_clutter)
        self._clutter_entities: set = set()
        self._clutter_contact = False
        self._clutter_steps = 0
        kwargs.setdefault("sim_backend", "physx_cpu")
        kwargs.setdefault("control_mode", "pd_ee_impedance")
        kwargs.setdefault("reward_mode", "sparse")
        kwargs.pop("robot_uids", None)
        self._wrench = np.zeros(6)
        self._penetration = 0.0
        self._ik_seed: np.ndarray | None = None
        super().__init__(*args, robot_uids=self.agent_class(), **kwargs)

    @classmethod
    def assets(cls) -> tuple[Asset, Asset]:
        """``(held, fixture)`` from ``assets/`` (checked against their manifest once)."""
        found = _ASSETS.get(cls.task_name)
        if found is None:
            found = _ASSETS[cls.task_name] = load_task_assets(cls.task_name)
        return found

    @classmethod
    def held_object(cls) -> HeldObject:
        """The held object as the agent's welded link: its CoACD parts, mass properties and
        seat in the hand (:meth:`grasp`)."""
        held, _ = cls.assets()
        inertia = np.asarray(held.inertia, dtype=np.float64)
        moments = np.diag(inertia) if inertia.ndim == 2 else inertia
        return HeldObject(
            name=held.name, part_paths=tuple(str(p) for p in held.part_paths),
            visual_path=str(held.source_mesh), grasp=cls.grasp(),
            body_width=cls.held_body_width(held), mass=held.mass,
            center_of_mass=tuple(float(v) for v in held.center_of_mass),
            inertia=tuple(float(v) for v in moments), color=cls.held_color,
            friction=cls.held_friction)

    @classmethod
    def held_body_width(cls, held: Asset) -> float:
        """The held body's extent along the fingers' closing axis (0: a hand that wraps it)."""
        return 0.0

    @classmethod
    def clutter_asset(cls) -> Asset:
        """The clutter around the target (:data:`benchmark.assets.specs.TASK_CLUTTER`): CoACD
        parts in the target fixture's frame, placed at :meth:`fixture_pose`."""
        return load_asset(TASK_CLUTTER[cls.task_name])

    @classmethod
    def clutter_body(cls) -> ConvexBody:
        """The clutter as a scene-description fixture (its parts at the fixture's pose)."""
        clutter = cls.clutter_asset()
        return ConvexBody(clutter.name, cls.fixture_pose(),
                          mesh_files=[str(p) for p in clutter.part_paths])

    @classmethod
    def fixture_pose(cls) -> np.ndarray:
        raise NotImplementedError

    @classmethod
    def reset_tcp_pose(cls) -> np.ndarray:
        raise NotImplementedError

    @classmethod
    def safety_box(cls) -> SafetyBox:
        """Reset pose plus the paper's ranges (Tables A.2, A.3): every target is clipped to it."""
        return SafetyBox.symmetric_rotation(
            cls.reset_tcp_pose(), cls.translation_low, cls.translation_high, cls.rotation_range)

    @classmethod
    def agent_class(cls):
        """The task's agent class (made once per task class)."""
        cache = cls.__dict__.get("_agent_cls")
        if cache is None:
            cache = cls._make_agent_class()
            cls._agent_cls = cache
        return cache

    @classmethod
    def _make_agent_class(cls):
        raise NotImplementedError

    # --- ManiSkill hooks ----------------------------------------------------------------------

    @property
    def _default_sim_config(self):
        return SimConfig(
            sim_freq=self.sim_freq, control_freq=self.control_freq,
            scene_config=SceneConfig(contact_offset=0.002, solver_position_iterations=15,
                                     solver_velocity_iterations=1, enable_pcm=self.enable_pcm))

    @property
    def _default_sensor_configs(self):
        mount = self.agent.robot.links_map[self.wrist_camera_link]
        size = self.camera_size
        (ex, ey, ez), (tx, ty, tz) = self.wrist_camera_eye, self.wrist_camera_target
        cams = []
        for uid, side in (("wrist_1", 1.0), ("wrist_2", -1.0)):
            pose = sapien_utils.look_at(eye=[side * ex, ey, ez], target=[side * tx, ty, tz],
                                        up=list(self.wrist_camera_up))
            cams.append(CameraConfig(uid, pose, size, size, fov=1.2, near=0.01, far=2.0,
                                     mount=mount))
        return cams

    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose())

    def _after_reconfigure(self, options):
        super()._after_reconfigure(options)
        robot = self.agent.robot._objs[0]
        for link in robot.links:
            link.set_max_depenetration_velocity(self.max_depenetration_velocity)
        self._robot_entities = {link.entity for link in robot.links}
        self._tcp_component = self.agent.controller._tcp
        self._held_component = self.agent.held_link._objs[0]
        self._pinocchio = robot.create_pinocchio_model()
        names = [link.name for link in robot.links]
        self._tcp_index = next(i for i, n in enumerate(names) if n.endswith(self.tcp_link_name))
        self._arm_mask = np.array([1] * self.arm_dof + [0] * (robot.dof - self.arm_dof),
                                  dtype=np.int32)
        held_name = self._held_component.name
        self._grasp_joint = next(j for j in robot.joints
                                 if j.child_link is not None and j.child_link.name == held_name)
        self._grasp_offset: np.ndarray | None = None  # the articulation is built nominal

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        start = options.get("tcp_start")
        if start is None:
            dt, drot = sample_jitter(self._batched_episode_rng[0], *self.repeatability)
            start = jittered(self.reset_tcp_pose(), dt, drot)
        self.set_grasp_offset(options.get("grasp_offset"))
        qpos = self.solve_ik(np.asarray(start, dtype=np.float64))
        self.agent.robot.set_qpos(torch.as_tensor(qpos[None], dtype=torch.float32))
        self.agent.robot.set_qvel(torch.zeros((1, len(qpos))))
        self._wrench = np.zeros(6)
        self._penetration = 0.0
        self._clutter_contact = False
        self._clutter_steps = 0
        self._evaluation = self._evaluate_now()

    def solve_ik(self, tcp_pose: np.ndarray) -> np.ndarray:
        """Joint positions (arm + hand or fingers) that put the TCP at ``tcp_pose``."""
        if self._ik_seed is None:
            seed = np.zeros(self.agent.robot._objs[0].dof)
            seed[:self.arm_dof] = self.rest_arm_qpos()
            self._ik_seed = self._solve_ik(self.reset_tcp_pose(), seed)
        return self._solve_ik(tcp_pose, self._ik_seed)

    def rest_arm_qpos(self) -> np.ndarray:
        """The arm's joints at rest: the seed of the first IK solve."""
        return np.asarray(self.agent.keyframes["rest"].qpos[:self.arm_dof], dtype=np.float64)

    def _solve_ik(self, tcp_pose: np.ndarray, seed: np.ndarray) -> np.ndarray:
        qpos, ok, err = self._pinocchio.compute_inverse_kinematics(
            self._tcp_index, pose_to_sapien(tcp_pose), initial_qpos=seed,
            active_qmask=self._arm_mask, max_iterations=200)
        if not ok:
            raise RuntimeError(f"{self.task_name}: no arm configuration reaches the TCP pose "
                               f"{np.round(tcp_pose, 4).tolist()} (IK error {err})")
        return self._hand_qpos(np.asarray(qpos, dtype=np.float64))

    def _hand_qpos(self, qpos: np.ndarray) -> np.ndarray:
        """``qpos`` with the gripper's or hand's joints at their holding pose."""
        raise NotImplementedError

    @property
    def grasp_offset(self) -> np.ndarray | None:
        """The held object's offset from the nominal grasp (``(7,)`` in the TCP frame, on the
        left: ``grasp = offset · nominal``), ``None`` when it sits as nominal."""
        return None if self._grasp_offset is None else self._grasp_offset.copy()

    def set_grasp_offset(self, offset: np.ndarray | None) -> None:
        """Re-seat the held object: move the grasp's fixed joint (its pose in the TCP link) to
        ``offset · nominal grasp`` (``None``: the nominal grasp). PhysX takes the new joint frame
        in the live articulation; the link poses follow at the next ``set_qpos`` or physics
        step, so call it before the reset puts the arm at its start."""
        if offset is None and self._grasp_offset is None:
            return  # untouched: exactly the articulation as built
        nominal = np.asarray(self.agent.held.grasp, dtype=np.float64)
        grasp = nominal if offset is None else compose(np.asarray(offset, dtype=np.float64),
                                                       nominal)
        self._grasp_joint.set_pose_in_parent(pose_to_sapien(grasp))
        self._grasp_offset = None if offset is None else np.array(offset, dtype=np.float64)

    def _after_control_step(self):
        self._wrench, self._penetration = self._contact_wrench()  # sets _clutter_contact too
        self._clutter_steps += self._clutter_contact
        self._evaluation = self._evaluate_now()

    def _evaluate_now(self):
        raise NotImplementedError

    @property
    def evaluation(self):
        """The task's evaluation at the end of the last control step (or reset)."""
        return self._evaluation

    def evaluation_info(self) -> dict[str, Any]:
        """``info`` entries of the contract env from :attr:`evaluation`: ``success``, the task's
        own measures, and ``progress`` (m; negative before engagement, growing toward the goal:
        what the recover points are found from)."""
        raise NotImplementedError

    def end_effector_reading(self) -> np.ndarray:
        """The observation's ``gripper (1)`` or ``hand (6)``."""
        raise NotImplementedError

    def end_effector_noise(self, noise) -> float:
        """Std of the reading noise on :meth:`end_effector_reading`, in its units, from a
        :class:`~benchmark.tasks.imperfections.SensorNoise`."""
        raise NotImplementedError

    def compute_sparse_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return info["success"].float()

    def _get_obs_extra(self, info: dict) -> dict:
        return {
            "tcp_pose": torch.as_tensor(self.tcp_pose()[None], dtype=torch.float32),
            "tcp_wrench": torch.as_tensor(self._wrench[None], dtype=torch.float32),
        }

    # --- readings (numpy, unbatched) ----------------------------------------------------------

    def tcp_pose(self) -> np.ndarray:
        """True TCP pose, base frame, xyz + xyzw."""
        return sapien_to_pose(self._tcp_component.entity_pose)

    def tcp_velocity(self) -> np.ndarray:
        """TCP twist in the base frame: linear (m/s) then angular (rad/s)."""
        c = self._tcp_component
        return np.concatenate([c.linear_velocity, c.angular_velocity]).astype(np.float64)

    def held_pose(self) -> np.ndarray:
        """The held object's frame in the base frame."""
        return sapien_to_pose(self._held_component.entity_pose)

    @property
    def wrench(self) -> np.ndarray:
        """External wrench on the hand, fingers and held object from contacts at the end of the
        last control step, reduced to the TCP: force (N) then torque (N·m), base frame."""
        return self._wrench.copy()

    @property
    def penetration(self) -> float:
        """Deepest interpenetration (m, >= 0) between the robot and the fixture or table at the
        end of the last control step."""
        return self._penetration

    @property
    def clutter_contact(self) -> bool:
        """Whether the robot, its hand or the held object touched the clutter at the end of the
        last control step (a PhysX contact point with the clutter at or below zero separation,
        or pushing on it)."""
        return self._clutter_contact

    @property
    def clutter_contacts(self) -> int:
        """Control steps of this episode that ended with :attr:`clutter_contact`."""
        return self._clutter_steps

    def _load_clutter(self) -> None:
        """Build the clutter around the target as one static actor of its CoACD parts (a task's
        ``_load_scene`` calls this last); nothing when the task was made with ``clutter=False``,
        which leaves exactly the scene the task had before clutter existed."""
        self._clutter_entities = set()
        self.clutter_actor = None
        if not self.clutter:
            return
        clutter = self.clutter_asset()
        friction = float(getattr(self, "fixture_friction", 0.3))
        material = physx.PhysxMaterial(friction, friction, 0.0)
        builder = self.scene.create_actor_builder()
        for path in clutter.part_paths:
            builder.add_convex_collision_from_file(str(path), material=material)
        if self.scene.can_render():
            builder.add_visual_from_file(str(clutter.source_mesh), material=(
                sapien.render.RenderMaterial(base_color=[0.45, 0.47, 0.5, 1.0])))
        builder.initial_pose = pose_to_sapien(self.fixture_pose())
        self.clutter_actor = builder.build_static(name=f"clutter_{clutter.name}")
        self._clutter_entities = set(self.clutter_actor._objs)

    def _contact_wrench(self) -> tuple[np.ndarray, float]:
        impulses, positions, signs = [], [], []
        deepest = 0.0
        robot, clutter = self._robot_entities, self._clutter_entities
        self._clutter_contact = False
        for contact in self.scene.px.get_contacts():
            in0 = contact.bodies[0].entity in robot
            if in0 == (contact.bodies[1].entity in robot):
                continue  # robot-robot or scene-scene
            sign = 1.0 if in0 else -1.0  # impulses act on bodies[0]
            on_clutter = contact.bodies[1 if in0 else 0].entity in clutter
            for point in contact.points:
                impulses.append(point.impulse)
                positions.append(point.position)
                signs.append(sign)
                deepest = max(deepest, -float(point.separation))
                if on_clutter and (point.separation <= 0.0 or any(point.impulse)):
                    self._clutter_contact = True
        if not impulses:
            return np.zeros(6), 0.0
        f = np.asarray(impulses, dtype=np.float64) * (
            np.asarray(signs)[:, None] / self.scene.px.timestep)
        r = np.asarray(positions, dtype=np.float64) - self._tcp_component.entity_pose.p
        torque = np.cross(r, f).sum(axis=0)
        return np.concatenate([f.sum(axis=0), torque]), deepest


class InsertionTask(HoldingTask):
    """Base of the Franka insertion tasks (see ``plug_insertion.py`` / ``usb_insertion.py``).

    ManiSkill-style: build it directly or through ``gym.make`` with the registered id; the
    contract env of DESIGN.md (numpy, unbatched, dict observations) is
    :class:`benchmark.tasks.contract.InsertionEnv`, made by ``benchmark.make_env``.

    Action: the 6-D normalized delta pose of DESIGN.md (controller ``pd_ee_impedance``, every
    target clipped to :meth:`safety_box`). Reward: sparse, 1 on success. Success (``evaluate``):
    the held object's tips are within ``seat_tolerance`` (1 mm) of fully seated along the
    insertion axis and within ``lateral_tolerance`` (1 mm) of the insertion line — measured on the
    object's pose, as :func:`benchmark.assets.insertion_state` defines depth and lateral offset.
    Extra readings (numpy): :meth:`tcp_pose`, :meth:`tcp_velocity`, :attr:`wrench`,
    :attr:`penetration`, :meth:`insertion_state`, :meth:`held_pose`.
    """

    # --- task constants (a task file overrides the first block) ----------------------------
    robot_name: ClassVar[str] = "franka_panda"
    tcp_link_name: ClassVar[str] = "panda_hand_tcp"
    arm_dof: ClassVar[int] = 7
    grasp_height: ClassVar[float] = 0.0  # TCP above the held object's origin, along its +z (m)
    # a parallel gripper centres the object between its pads (TCP y) and keeps it square to
    # them: it shifts only along the pads (x) and pivots only about the closing axis (y)
    grasp_free_axes: ClassVar[tuple[str, str]] = ("x", "y")
    fixture_xy: ClassVar[tuple[float, float]] = (0.5, 0.0)
    table_top: ClassVar[float] = 0.10  # m; the fixture stands on it
    # Two wrist cameras on the hand, either side of the fingers, looking at the tips.
    wrist_camera_link: ClassVar[str] = "panda_hand"
    wrist_camera_eye: ClassVar[tuple[float, float, float]] = (0.07, 0.0, 0.03)
    wrist_camera_target: ClassVar[tuple[float, float, float]] = (0.0, 0.0, 0.14)
    wrist_camera_up: ClassVar[tuple[float, float, float]] = (0.0, 0.0, -1.0)
    start_height: ClassVar[float] = 0.15  # reset TCP above the inserted TCP pose (m)
    seat_tolerance: ClassVar[float] = 0.001  # success: at most this far from fully seated (m)
    lateral_tolerance: ClassVar[float] = 0.001  # success: tip within this of the insertion line
    engage_depth: ClassVar[float] = 0.003  # inserts this deep are engaged in the openings (m)
    fixture_friction: ClassVar[float] = 0.3
    fixture_color: ClassVar[tuple[float, float, float, float]] = (0.95, 0.95, 0.92, 1.0)

    # --- geometry (no simulator needed) -----------------------------------------------------

    @classmethod
    def fixture_pose(cls) -> np.ndarray:
        """The fixture's frame (entry-face centre, +z out of the face) in the base frame."""
        _, fixture = cls.assets()
        top = cls.table_top + float(fixture.geometry.outer_size[2])
        return np.array([*cls.fixture_xy, top, 0.0, 0.0, 0.0, 1.0])

    @classmethod
    def grasp(cls) -> np.ndarray:
        """The held object's frame in the TCP frame: the TCP sits ``grasp_height`` up the body,
        its z axis (the approach direction) along the object's −z (toward the tips)."""
        return np.array([0.0, 0.0, cls.grasp_height, 1.0, 0.0, 0.0, 0.0])

    @classmethod
    def inserted_tcp_pose(cls) -> np.ndarray:
        """TCP pose with the object fully inserted."""
        _, fixture = cls.assets()
        held_pose = inserted_pose(fixture, cls.fixture_pose())
        return compose(held_pose, inverse(cls.grasp()))

    @classmethod
    def reset_tcp_pose(cls) -> np.ndarray:
        """The nominal reset pose: ``start_height`` straight above the inserted pose."""
        pose = cls.inserted_tcp_pose()
        pose[2] += cls.start_height
        return pose

    @classmethod
    def held_body_width(cls, held: Asset) -> float:
        """The held body's extent between the Franka Hand's pads (its ``y``)."""
        return float(held.geometry.body_size[1])

    @classmethod
    def _make_agent_class(cls) -> type[HoldingPanda]:
        return holding_panda(f"{cls.task_name}_panda", cls.held_object(), cls.action_scale,
                             cls.safety_box())

    @classmethod
    def scene_description(cls, clutter: bool = True) -> SceneDescription:
        """The engine-neutral scene of DESIGN.md (what the planner's collision world is built
        from): the fixture as its CoACD parts at its pose, the table, the clutter around them
        (unless ``clutter=False``), the held object with its grasp, the Franka Hand's fingers and
        body as boxes in the TCP frame; the success region, reset pose and safety box in
        ``metadata``."""
        held, fixture = cls.assets()
        box = cls.safety_box()
        top = cls.table_top
        x, y = cls.fixture_xy
        table = ConvexBody("table", np.array([x, y, top / 2, 0, 0, 0, 1.0]),
                           [box_part((0.4, 0.5, top))])
        socket = ConvexBody(fixture.name, cls.fixture_pose(),
                            mesh_files=[str(p) for p in fixture.part_paths])
        obj = ConvexBody(held.name, cls.grasp(), mesh_files=[str(p) for p in held.part_paths])
        return SceneDescription(
            fixtures=[socket, table, *([cls.clutter_body()] if clutter else [])],
            held_object=obj, end_effector=franka_hand_body(
                0.5 * float(held.geometry.body_size[1]) + FINGER_GAP),
            metadata={
                "task": cls.task_name,
                "source": f"benchmark.tasks ({cls.__name__})",
                "robot": "franka_panda, base at the origin; TCP link panda_hand_tcp",
                "reset_tcp_pose": cls.reset_tcp_pose().tolist(),
                "inserted_tcp_pose": cls.inserted_tcp_pose().tolist(),
                "success": {"full_depth": float(fixture.geometry.full_depth),
                            "seat_tolerance": cls.seat_tolerance,
                            "lateral_tolerance": cls.lateral_tolerance},
                "safety_box": safety_box_metadata(box),
            })

    # --- ManiSkill hooks ----------------------------------------------------------------------

    @property
    def _default_human_render_camera_configs(self):
        x, y = self.fixture_xy
        pose = sapien_utils.look_at(eye=[x + 0.22, y + 0.26, self.table_top + 0.22],
                                    target=[x, y, self.table_top + 0.08])
        return CameraConfig("render_camera", pose, 512, 512, fov=0.8, near=0.01, far=5.0)

    def _load_scene(self, options: dict):
        _, fixture = self.assets()
        material = physx.PhysxMaterial(self.fixture_friction, self.fixture_friction, 0.0)
        x, y = self.fixture_xy
        half = [0.2, 0.25, self.table_top / 2]
        table = self.scene.create_actor_builder()
        table.add_box_collision(half_size=half, material=material)
        if self.scene.can_render():
            table.add_box_visual(half_size=half, material=sapien.render.RenderMaterial(
                base_color=[0.55, 0.42, 0.3, 1.0]))
        table.initial_pose = sapien.Pose([x, y, self.table_top / 2])
        self.table = table.build_static(name="table")

        builder = self.scene.create_actor_builder()
        for path in fixture.part_paths:
            builder.add_convex_collision_from_file(str(path), material=material)
        if self.scene.can_render():
            builder.add_visual_from_file(str(fixture.source_mesh), material=(
                sapien.render.RenderMaterial(base_color=list(self.fixture_color))))
        fp = self.fixture_pose()
        builder.initial_pose = sapien.Pose(fp[:3], [fp[6], *fp[3:6]])
        self.fixture = builder.build_static(name=fixture.name)
        self._fixture_entities = {self.fixture._objs[0], self.table._objs[0]}
        self._load_clutter()

    def _after_reconfigure(self, options):
        super()._after_reconfigure(options)
        self._prepare_insertion_geometry()
        self._evaluation = self._evaluate_now()

    def _prepare_insertion_geometry(self) -> None:
        """Constants of :meth:`insertion_state` (the same maths as the asset library's
        ``insertion_state``, here with 4×4 matrices to cost microseconds per step)."""
        held, fixture = self.assets()
        g = fixture.geometry
        fp = self.fixture_pose()
        self._fixture_T_inv = pose_to_sapien(fp).inv().to_transformation_matrix()
        self._tip_offset = np.asarray(held.geometry.tip_offset, dtype=np.float64)
        goal = compose(g.inserted_pose, np.concatenate([self._tip_offset, [0, 0, 0, 1.0]]))
        self._tip_goal = goal[:3]
        self._axis = np.asarray(g.insert_axis, dtype=np.float64)
        self._entry = np.asarray(g.entry_point, dtype=np.float64)

    def _hand_qpos(self, qpos: np.ndarray) -> np.ndarray:
        qpos[7:] = self.agent.finger_opening  # the fingers closed onto the object's body
        return qpos

    def _evaluate_now(self) -> tuple[bool, float, float]:
        depth, lateral = self.insertion_state()
        return self.is_success(depth, lateral), depth, lateral

    @property
    def evaluation(self) -> tuple[bool, float, float]:
        """``(success, depth, lateral)`` at the end of the last control step (or reset)."""
        return self._evaluation

    def evaluation_info(self) -> dict[str, Any]:
        success, depth, lateral = self._evaluation
        return {"success": success, "insertion_depth": depth, "lateral_offset": lateral,
                "progress": depth}

    def end_effector_reading(self) -> np.ndarray:
        """``gripper (1)``: the finger opening over the Franka Hand's 0.08 m stroke."""
        return np.array([self.agent.gripper_width / 0.08])

    def end_effector_noise(self, noise) -> float:
        return noise.gripper_width / 0.08

    def evaluate(self) -> dict:
        success, depth, lateral = self._evaluation
        return {
            "success": torch.tensor([success]),
            "insertion_depth": torch.tensor([depth]),
            "lateral_offset": torch.tensor([lateral]),
        }

    def insertion_state(self) -> tuple[float, float]:
        """``(depth, lateral)`` of the held object's tips in the fixture's opening (m), as
        :func:`benchmark.assets.insertion_state` defines them: depth of the tip centre past the
        entry face along the insertion axis (negative above it, ``full_depth`` when seated) and
        its distance from the insertion line."""
        T = self._held_component.entity_pose.to_transformation_matrix()
        tip_world = T[:3, :3] @ self._tip_offset + T[:3, 3]
        tip = self._fixture_T_inv[:3, :3] @ tip_world + self._fixture_T_inv[:3, 3]
        depth = float((tip - self._entry) @ self._axis)
        off = tip - self._tip_goal
        lateral = float(np.linalg.norm(off - (off @ self._axis) * self._axis))
        return depth, lateral

    def insertion_state_reference(self) -> tuple[float, float]:
        """:meth:`insertion_state` through the asset library (slower; for tests)."""
        held, fixture = self.assets()
        return insertion_state(fixture, self.fixture_pose(), held, self.held_pose())

    @cached_property
    def full_depth(self) -> float:
        return float(self.assets()[1].geometry.full_depth)

    def is_success(self, depth: float, lateral: float) -> bool:
        return bool(depth >= self.full_depth - self.seat_tolerance
                    and lateral <= self.lateral_tolerance)
