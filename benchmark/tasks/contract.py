"""The DESIGN.md env contract on top of a ManiSkill task: numpy, unbatched, dict observations,
300-step episodes, the real cell's imperfections, the optional positional variation.

``benchmark.make_env("plug_insertion")`` returns an :class:`InsertionEnv` (the UR5 tasks use the
same class: the task supplies its end-effector observation and its ``info`` entries). One step:

1. the action (6 floats) is clipped to ``[-1, 1]``;
2. the task's controller turns it into ``SafetyBox.clip(apply_action(tcp_pose, a, scale))`` and
   hands that to the Cartesian impedance drive (:mod:`benchmark.tasks.franka`) — after the
   cell's command latency, if any (off by default; with 0.1 s, one control period, the target
   commanded at step ``t`` drives the arm from step ``t + 1`` and the first step of an episode
   holds the start);
3. 25 physics substeps (250 Hz) run;
4. the observation is read and perturbed by the cell's sensor noise and wrench bias;
   ``info["success"]`` is the task's evaluation, on the held object's true pose; reward 1 and
   ``terminated`` on success; ``truncated`` at ``max_episode_steps`` without success (not
   terminal: bootstrap through it).

Imperfections (:mod:`benchmark.tasks.imperfections`, on by default, evaluation included;
``imperfections="off"`` is the ideal cell): the reset error of a compliant arm, Gaussian reading
noise on every observation, a drifting force-torque bias, the held object's per-episode seat in
the hand (the grasp's fixed joint moved at reset), and — off unless asked for — command latency.

Observation (``obs["state"]``; DESIGN.md): ``tcp_pose`` (7, xyz + xyzw, base frame),
``tcp_vel`` (6, m/s then rad/s, base frame), ``tcp_wrench`` (6, N then N·m: the contact wrench on
the hand, fingers and held object reduced to the TCP, base frame), ``gripper`` (1, finger
opening / 0.08 m: 0 closed, 1 open) on the Franka, ``hand`` (6, finger angles, 1 open, 0 closed,
the real hand's register order) on the UR5 + Inspire hand. With ``obs_mode="image"`` also
``obs["images"]`` →
``wrist_1``, ``wrist_2`` (uint8, H×W×3).

``info``: ``success``, ``progress`` (m: the task's measure the recover points are found from),
the task's own measures (insertion: ``insertion_depth`` — m, tips past the entry face, negative
above it — and ``lateral_offset`` (m); hanging: ``aperture_x``, ``aperture_dy``, ``rim_height``;
drawer: ``drawer_opening``, ``hooked``), ``contact_force`` (N, norm of the true contact
force), ``penetration`` (m, deepest robot–fixture overlap), ``target`` (the commanded, clipped
TCP target), ``target_clipped`` (whether the safety box changed it; with a ±0.01 rad range
any turn is clipped), ``position_clipped`` (whether it changed the position: a push against a
wall of the box), ``elapsed_steps``,
``clutter_contact`` (bool: the robot, hand or held object touches the clutter around the target
at the end of this step, from PhysX's contacts) and ``clutter_contacts`` (int: the steps of this
episode that did); ``reset`` also returns ``start_pose`` and, with positional variation,
``reference_prefix`` (the planned connector from the randomized start to the demo's start,
``(P, 7)``, which ``InterventionWrapper`` prepends to the reference trajectory).

Determinism: a fresh env and a seed reproduce an episode exactly (the shipped demos replay
bit-for-bit in the cell they were recorded in, ``imperfections="legacy"``). Later episodes of
the same env depend on PhysX's contact bookkeeping left by the earlier ones — a run is
reproducible as a whole, an episode alone only with
``deterministic_resets=True`` (the scene is rebuilt at each reset, +0.2 s). Evaluations use it
(``benchmark.make_eval_env``), so a checkpoint's evaluation repeats exactly.

Interventions: a straight full-speed move toward ``rp0`` reaches ``th1`` still moving and a
millimetre off sideways — more than the 0.5 mm clearance — so the recovery's move to ``rp0``
settles to within ``InterventionConfig.recovery_settle`` (0.5 mm) before the open-loop replay
(measured here: without it the replay jammed again every time, with the straight and with the
OMPL planner; with it one recovery freed every jam tried).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from autoserl.planning.base import Planner, StraightLinePlanner
from autoserl.pose import (
    ActionScale,
    compose,
    inverse,
    normalize_quat,
    quat_from_rotvec,
    quat_multiply,
)
from benchmark.tasks.base import HoldingTask, jittered, sample_jitter
from benchmark.tasks.imperfections import CellImperfections, SensorNoise, WrenchBias

__all__ = ["IMAGE_KEYS", "CellImperfections", "InsertionEnv", "SensorNoise",
           "render_device_problem"]

IMAGE_KEYS = ("wrist_1", "wrist_2")
_CELL_STREAM = 7  # the imperfections' seed stream: [seed, 7] (np_random keeps seed alone)
OBS_MODES = ("state", "image")


SETUP_HINT = (
    "Image observations need a Vulkan render device and none was found. On Debian 12 run "
    "`sudo bash scripts/setup.sh`: it installs the CPU renderer SAPIEN accepts (Mesa 25 lavapipe "
    "from bookworm-backports: `apt-get install -t bookworm-backports mesa-vulkan-drivers "
    "libvulkan1`); elsewhere install your GPU's Vulkan driver. State observations "
    "(obs_mode='state') need no render device.")


def render_device_problem() -> str | None:
    """``None`` when SAPIEN finds a Vulkan device it can render with, else what is wrong."""
    import sapien

    try:
        summary = sapien.render.get_device_summary()
    except RuntimeError as exc:
        return f"{exc}. {SETUP_HINT}"
    if "Supported: 1" not in summary:
        return f"SAPIEN sees no supported render device ({summary.strip()!r}). {SETUP_HINT}"
    return None


def _render_backend() -> str:
    import sapien

    try:
        sapien.Device("cuda")
        return "gpu"
    except RuntimeError:
        return "cpu"


class InsertionEnv(gym.Env):
    """A Franka insertion task under the DESIGN.md contract (see the module docstring).

    Args:
        task_cls: the ManiSkill task (:class:`PlugInsertionTask`, :class:`UsbInsertionTask`, or
            a UR5 task, :mod:`benchmark.tasks.ur5_base`).
        obs_mode: ``"state"`` (no render device needed) or ``"image"`` (adds the wrist cameras).
        seed: seeds the first ``reset`` (the imperfections' draws, positional variation).
        imperfections: the real cell's imperfections
            (:class:`~benchmark.tasks.imperfections.CellImperfections`; on by default: reset
            error, sensor noise and wrench drift, grasp variation; command latency on request);
            ``"off"`` for the ideal cell, ``"legacy"`` for the cell before issue #7
            (reset error and Gaussian noise only), or a dict of fields to change.
        noise: ``False``: exact readings (Gaussian noise and wrench drift off); a
            :class:`SensorNoise` replaces the noise; ``None``/``True``: as ``imperfections``.
        jitter: ``False``: no reset error; ``None``/``True``: as ``imperfections``.
        positional_variation: randomize the start by ``±position_range`` in x–y (§4.3) and return
            ``info["reference_prefix"]`` from ``reset``.
        position_range: half-width (m) of the positional variation.
        reference_start: where the connector of the positional variation leads (default: the
            shipped demo's first pose, else the nominal reset pose).
        planner: plans the connector (default: the straight path in free space above the fixture,
            each step within the action scale).
        max_episode_steps: truncation length (300).
        image_size: side of the square wrist images (128).
        render_backend: ManiSkill render backend for image mode (default: ``gpu`` if SAPIEN sees a
            CUDA device, else ``cpu``).
        render_mode: ``"rgb_array"`` for :meth:`render` (a third-person camera; needs a render
            device).
        deterministic_resets: rebuild the PhysX scene at every reset (+0.2 s per reset) so that an
            episode depends only on its seed and actions. Without it a whole run is still
            reproducible from its seeds, but PhysX's contact bookkeeping carries over from one
            episode to the next: the same seed and actions reproduce an episode exactly only in
            the same position of the run (after contact, trajectories can differ by a few mm).
        clutter: build the clutter around the target (the task's docstring says what; on by
            default); ``False`` gives exactly the scene without it. Either way ``info`` reports
            ``clutter_contact`` and ``clutter_contacts``.
        enable_pcm: PhysX's persistent contact manifolds for convex pairs (default: the task's
            ``enable_pcm``). ``info["penetration"]`` reports the deepest interpenetration.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        task_cls: type[HoldingTask],
        obs_mode: str = "state",
        seed: int | None = None,
        *,
        imperfections: CellImperfections | str | bool | dict | None = None,
        noise: bool | SensorNoise | None = None,
        jitter: bool | None = None,
        positional_variation: bool = False,
        position_range: float = 0.03,
        reference_start: np.ndarray | None = None,
        planner: Planner | None = None,
        max_episode_steps: int = 300,
        image_size: int = 128,
        render_backend: str | None = None,
        render_mode: str | None = None,
        deterministic_resets: bool = False,
        clutter: bool = True,
        enable_pcm: bool | None = None,
    ):
        obs_mode = {"rgb": "image", "images": "image"}.get(obs_mode, obs_mode)
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {obs_mode!r}")
        steps = max_episode_steps
        if not isinstance(steps, (int, np.integer)) or isinstance(steps, bool) or steps < 1:
            raise ValueError(f"max_episode_steps must be an integer >= 1, got {steps!r}")
        self.task_cls = task_cls
        self.task_name = task_cls.task_name
        self.obs_mode = obs_mode
        self.imperfections = CellImperfections.of(imperfections).with_legacy_switches(
            noise, jitter)
        self.noise = self.imperfections.sensor_noise
        self.jitter = self.imperfections.reset_error
        self.positional_variation = bool(positional_variation)
        self.position_range = float(position_range)
        self.max_episode_steps = int(max_episode_steps)
        self.render_mode = render_mode
        self.action_scale = ActionScale.of(task_cls.action_scale)
        self.safety_box = task_cls.safety_box()
        self.reset_pose = task_cls.reset_tcp_pose()
        self.inserted_pose = task_cls.inserted_tcp_pose()
        self.planner: Planner = planner or StraightLinePlanner(self.action_scale)
        self._reference_start = (None if reference_start is None
                                 else np.asarray(reference_start, dtype=np.float64))

        needs_render = obs_mode == "image" or render_mode == "rgb_array"
        if needs_render:
            problem = render_device_problem()
            if problem is not None:
                raise RuntimeError(f"{self.task_name}: {problem}")
        backend = render_backend or (_render_backend() if needs_render else "none")
        self.task = task_cls(
            obs_mode="rgb" if obs_mode == "image" else "none",
            render_backend=backend, camera_size=image_size, clutter=clutter,
            enable_pcm=enable_pcm,
            render_mode="rgb_array" if render_mode == "rgb_array" else None)
        self.clutter = bool(clutter)

        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        vec = lambda n: gym.spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)  # noqa: E731
        ee_key, ee_size = task_cls.end_effector_key  # ("gripper", 1) or ("hand", 6)
        self._ee_key = ee_key
        spaces: dict[str, gym.Space] = {"state": gym.spaces.Dict({
            "tcp_pose": vec(7), "tcp_vel": vec(6), "tcp_wrench": vec(6), ee_key: vec(ee_size)})}
        if obs_mode == "image":
            img = gym.spaces.Box(0, 255, shape=(image_size, image_size, 3), dtype=np.uint8)
            spaces["images"] = gym.spaces.Dict({k: img for k in IMAGE_KEYS})
        self.observation_space = gym.spaces.Dict(spaces)
        self.deterministic_resets = bool(deterministic_resets)
        self._steps = 0
        self._seed_next = seed
        self._needs_reset = True
        self.start_pose = self.reset_pose.copy()
        # The imperfections added by issue #7 draw from their own streams (one each), so the
        # reset error and Gaussian noise stay on ``np_random`` as before and switching one
        # imperfection off changes no other's draws.
        self._cell_rngs: dict[str, np.random.Generator] | None = None
        self._bias = WrenchBias(self.imperfections.wrench_drift, 1.0 / task_cls.control_freq)
        # command latency, in physics substeps: the controller delays each target that long
        self.latency_substeps = int(round(self.imperfections.command_latency
                                          * task_cls.sim_freq))
        self._grasp_offset: np.ndarray | None = None

    # --- gymnasium API -----------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Options: ``start_offset`` (3,) m added to the nominal reset pose instead of the
        positional-variation draw; ``start_pose`` (7,) an exact start (no jitter);
        ``jitter`` (bool) overrides the constructor's setting for this episode."""
        if seed is None and self._seed_next is not None:
            seed = self._seed_next
        self._seed_next = None
        super().reset(seed=seed)
        if seed is not None or self._cell_rngs is None:
            streams = np.random.SeedSequence(None if seed is None else [int(seed), _CELL_STREAM])
            self._cell_rngs = dict(zip(("grasp", "wrench", "reading"),
                                       (np.random.default_rng(s) for s in streams.spawn(3))))
        options = dict(options or {})
        start = self._draw_start(options)
        task_seed = int(self.np_random.integers(2**31 - 1))
        cell = self.imperfections
        variation = cell.grasp_variation_of(self._ee_key)
        self._grasp_offset = (variation.sample(self._cell_rngs["grasp"],
                                               *self.task_cls.grasp_free_axes)
                              if variation.enabled else None)
        ms_options = {"tcp_start": start, "grasp_offset": self._grasp_offset,
                      "reconfigure": self.deterministic_resets}
        ms_obs, _ = self.task.reset(seed=task_seed, options=ms_options)
        if cell.wrench_drift.enabled:
            self._bias.reset(self._cell_rngs["wrench"])
        self.task.agent.controller.latency_substeps = self.latency_substeps
        self.start_pose = self.task.tcp_pose()
        self._steps = 0
        self._needs_reset = False
        info = self._info()
        info["start_pose"] = self.start_pose.copy()
        if self.positional_variation:
            info["reference_prefix"] = self.connector(self.start_pose)
        return self._observation(ms_obs), info

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after an episode ends)")
        action = np.asarray(action, dtype=np.float32).reshape(-1)
        if action.shape != (6,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be 6 finite numbers, got {action!r}")
        action = np.clip(action, -1.0, 1.0)
        ms_obs, _, _, _, ms_info = self.task.step(action[None])
        if self.imperfections.wrench_drift.enabled:
            self._bias.step(self._cell_rngs["wrench"])
        self._steps += 1
        info = self._info(ms_info)
        success = info["success"]
        truncated = (not success) and self._steps >= self.max_episode_steps
        self._needs_reset = success or truncated
        return self._observation(ms_obs), float(success), success, truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            raise RuntimeError("make the env with render_mode='rgb_array' to render frames")
        frame = self.task.render()
        return np.asarray(frame.cpu().numpy()[0] if hasattr(frame, "cpu") else frame[0])

    def close(self):
        self.task.close()

    # --- pieces ------------------------------------------------------------------------------

    @property
    def elapsed_steps(self) -> int:
        return self._steps

    @property
    def tcp_pose(self) -> np.ndarray:
        """The true (noise-free) TCP pose."""
        return self.task.tcp_pose()

    @property
    def wrench_bias(self) -> np.ndarray:
        """The force-torque bias (6,) in this step's ``tcp_wrench`` (zeros without drift)."""
        return self._bias.value.copy()

    @property
    def grasp_offset(self) -> np.ndarray | None:
        """This episode's offset of the held object in the TCP frame (``(7,)``, applied on the
        left of the nominal grasp), ``None`` for the nominal grasp."""
        return None if self._grasp_offset is None else self._grasp_offset.copy()

    def episode_inserted_pose(self) -> np.ndarray:
        """The TCP pose that puts the held object where :attr:`inserted_pose` puts the nominal
        grasp, for the object as it sits in the hand this episode (``grasp_offset``): where a
        demonstrator who sees the object aims."""
        if self._grasp_offset is None:
            return self.inserted_pose.copy()
        nominal = np.asarray(self.task.agent.held.grasp, dtype=np.float64)
        seated = compose(self.inserted_pose, nominal)  # the held object, inserted
        return compose(seated, inverse(compose(self._grasp_offset, nominal)))

    def _draw_start(self, options: dict) -> np.ndarray:
        if "start_pose" in options:
            pose = np.asarray(options["start_pose"], dtype=np.float64).reshape(7)
            return np.concatenate([pose[:3], normalize_quat(pose[3:])])
        start = self.reset_pose.copy()
        if "start_offset" in options:
            start[:3] += np.asarray(options["start_offset"], dtype=np.float64).reshape(3)
        elif self.positional_variation:
            r = self.position_range
            start[:2] += self.np_random.uniform(-r, r, size=2)
        if options.get("jitter", self.jitter):
            cell = self.imperfections
            error = ((cell.reset_translation, cell.reset_rotation) if cell.reset_error
                     else self.task_cls.repeatability)
            start = jittered(start, *sample_jitter(self.np_random, *error))
        return self.safety_box.clip(start) if self.positional_variation else start

    def reference_start(self) -> np.ndarray:
        """Where the positional-variation connector ends: the demo's first pose."""
        if self._reference_start is None:
            from benchmark.demos import demo_path

            path = demo_path(self.task_name)
            if path.is_file():
                from autoserl.demo import Demonstration

                self._reference_start = Demonstration.load(path).tcp_poses[0].copy()
            else:
                self._reference_start = self.reset_pose.copy()
        return self._reference_start

    def connector(self, start: np.ndarray) -> np.ndarray:
        """``(P, 7)`` poses from ``start`` (included) toward the demo's first pose (excluded),
        each step within the action scale: the planned segment of §4.3."""
        goal = self.reference_start()
        result = self.planner.plan(np.asarray(start, dtype=np.float64), goal)
        if not result.ok:
            raise RuntimeError(f"{self.task_name}: no connector from the start to the demo's "
                               f"start ({result.reason})")
        path = np.vstack([start[None], result.poses])
        return path[:-1]

    def _info(self, ms_info: dict | None = None) -> dict[str, Any]:
        task = self.task
        controller = task.agent.controller
        return {
            **task.evaluation_info(),
            "contact_force": float(np.linalg.norm(task.wrench[:3])),
            "penetration": task.penetration,
            "target": controller.last_target.copy(),
            "target_clipped": controller.last_clipped,
            "position_clipped": controller.last_position_clipped,
            "elapsed_steps": self._steps,
            "clutter_contact": task.clutter_contact,
            "clutter_contacts": task.clutter_contacts,
        }

    def _observation(self, ms_obs: Any) -> dict[str, Any]:
        task, n, rng = self.task, self.noise, self.np_random
        pose = task.tcp_pose()
        vel = task.tcp_velocity()
        wrench = task.wrench
        if n.position or n.rotation:
            pose[:3] += rng.normal(0.0, n.position, 3)
            pose[3:] = normalize_quat(quat_multiply(
                quat_from_rotvec(rng.normal(0.0, n.rotation, 3)), pose[3:]))
        vel = vel + np.concatenate([rng.normal(0.0, n.linear_velocity, 3),
                                    rng.normal(0.0, n.angular_velocity, 3)])
        wrench = wrench + np.concatenate([rng.normal(0.0, n.force, 3),
                                          rng.normal(0.0, n.torque, 3)])
        if self.imperfections.wrench_drift.enabled:
            wrench = wrench + self._bias.value
        reading = task.end_effector_reading()
        reading_std = task.end_effector_noise(n)
        if reading_std:
            reading = np.clip(reading + self._cell_rngs["reading"].normal(
                0.0, reading_std, reading.shape), 0.0, 1.0)
        obs: dict[str, Any] = {"state": {
            "tcp_pose": pose, "tcp_vel": vel, "tcp_wrench": wrench, self._ee_key: reading}}
        if self.obs_mode == "image":
            data = ms_obs["sensor_data"]
            obs["images"] = {k: np.ascontiguousarray(data[k]["rgb"][0].cpu().numpy(),
                                                     dtype=np.uint8) for k in IMAGE_KEYS}
        return obs
