"""From a validated lab config to drivers and a :class:`~real.env.RealRobotEnv`.

``make_env(config)`` builds the real drivers; tests and dry runs pass their own (``arm=SimArm()``
and so on) and keep everything else — safety box, action scale, timing, reward — from the file,
so the code path is the robot's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

from real.config import RealConfig
from real.env import EnvSettings, RealRobotEnv, RegionSuccess
from real.inputs import KeySource, TerminalKeySource
from real.interfaces import Arm, Camera, Gripper, Hand, Teleop

__all__ = ["Drivers", "env_settings", "make_drivers", "make_env", "make_sim_drivers",
           "make_teleop", "describe"]


@dataclass
class Drivers:
    arm: Arm
    gripper: Gripper | None = None
    hand: Hand | None = None
    cameras: dict[str, Camera] = field(default_factory=dict)


def make_drivers(config: RealConfig) -> Drivers:
    """The real drivers the config names (nothing is connected yet)."""
    if config.robot == "franka":
        from real.franka import FrankaArm, FrankaGripper

        arm: Arm = FrankaArm(config.arm)
        gripper = FrankaGripper(config.gripper) if config.gripper is not None else None
        hand = None
    else:
        from real.ur5 import UR5Arm

        arm = UR5Arm(config.arm)
        gripper = None
        hand = None
        if config.hand is not None:
            from real.inspire import InspireModbusHand, InspireSerialConfig, InspireSerialHand

            link = config.hand.link
            hand = (InspireSerialHand(link) if isinstance(link, InspireSerialConfig)
                    else InspireModbusHand(link))
    cameras: dict[str, Camera] = {}
    if config.cameras:
        from real.realsense import RealSenseCamera

        cameras = {c.name: RealSenseCamera(c.realsense) for c in config.cameras}
    return Drivers(arm=arm, gripper=gripper, hand=hand, cameras=cameras)


def make_sim_drivers(config: RealConfig) -> Drivers:
    """Stand-ins for the config's devices — a simulated compliant arm starting at the home pose,
    an in-memory gripper or hand, synthetic cameras at the configured size — so the commands
    rehearse a lab session (same safety box, timing, reward and code path) without hardware."""
    from real.fakes import FakeCamera, FakeGripper, FakeHand, SimArm, SimArmConfig

    arm = SimArm(SimArmConfig(initial_pose=config.episode.home_pose))
    gripper = FakeGripper() if config.gripper is not None else None
    hand = FakeHand() if config.hand is not None else None
    cameras: dict[str, Camera] = {c.name: FakeCamera(size=tuple(c.realsense.size))
                                  for c in config.cameras}
    return Drivers(arm=arm, gripper=gripper, hand=hand, cameras=cameras)


def make_teleop(config: RealConfig) -> Teleop:
    from real.spacemouse import SpaceMouseTeleop

    return SpaceMouseTeleop(config.teleop)


def env_settings(config: RealConfig) -> EnvSettings:
    ep = config.episode
    return EnvSettings(
        safety_box=config.safety_box(), action_scale=ep.action_scale, control_hz=ep.control_hz,
        max_steps=ep.max_steps, reset_speed=ep.reset_speed, reset_rot_speed=ep.reset_rot_speed,
        reset_lift=ep.reset_lift, settle_time=ep.settle_time,
        reset_noise=(ep.reset_noise_translation, ep.reset_noise_rotation),
        driver_timeout=ep.driver_timeout,
        hand_hold=config.hand.grasp_angles if config.hand is not None else None,
        gripper_hold=config.gripper_grasp)


def make_env(config: RealConfig, *, drivers: Drivers | None = None,
             keys: KeySource | None = None, **env_kwargs) -> RealRobotEnv:
    """The env for ``config``. Without ``keys``, a key-based reward reads the terminal."""
    drivers = drivers or make_drivers(config)
    reward = config.reward
    success_fn = None
    if reward.mode in ("region", "key_or_region"):
        success_fn = RegionSuccess(config.episode.home_pose, reward.region_low, reward.region_high)
    if reward.mode in ("key", "key_or_region") and keys is None:
        keys = TerminalKeySource({reward.success_key: "success", reward.abort_key: "abort"})
        keys.open()
    return RealRobotEnv(drivers.arm, env_settings(config), gripper=drivers.gripper,
                        hand=drivers.hand, cameras=dict(drivers.cameras), keys=keys,
                        success_fn=success_fn, **env_kwargs)


def describe(config: RealConfig) -> Mapping[str, object]:
    """A short summary for logs and ``--dry-run`` output."""
    box = config.safety_box()
    return {
        "task": config.task, "robot": config.robot, "source": config.source,
        "home_pose": box.reset_pose.round(4).tolist(),
        "translation_range": [box.translation_low.tolist(), box.translation_high.tolist()],
        "rotation_range": float(box.rotation_high[0]),
        "action_scale": [config.episode.action_scale.translation,
                         config.episode.action_scale.rotation],
        "cameras": [c.name for c in config.cameras],
        "reward": config.reward.mode,
    }
