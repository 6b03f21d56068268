"""One lab config file per robot and task (TOML or JSON), validated on load.

Every problem is reported as ``ConfigError("<file>: <field.path>: <what is wrong>")`` — unknown
fields too, with the nearest known name — before any device is touched. Nothing has a lab
default: IP addresses, serial ports and camera serials must be written in the file.

Layout (see ``real/configs/*.toml`` for complete, validated examples)::

    task = "tape_hanging"        # one of real.tasks.TASKS, or any name with explicit ranges
    robot = "ur5"                # "franka" | "ur5"

    [arm]                        # franka: hostname, stiffness_translation, stiffness_rotation,
    ip = "192.168.1.102"         #   damping, translational_error_clip, ... (real.franka)
                                 # ur5: ip, servo_hz, lookahead_time, gain, ... (real.ur5)
    [hand]                       # ur5 only: link = "serial" (port, hand_id) or "modbus" (ip,
    link = "serial"              #   port, device_id); grasp_angles, forces, speeds
    port = "/dev/ttyUSB0"
    [gripper]                    # franka only: speed, force, grasp ("closed" | opening 0…1)
    [[cameras]]                  # name, serial (quoted digits), crop, size, fps
    [episode]                    # home_pose (xyz + quaternion xyzw), translation_low/high,
                                 #   rotation_range, action_scale, max_steps, control_hz, reset_*
    [reward]                     # mode = "key" | "region" | "key_or_region"; keys; region_low/high
    [teleop]                     # spacemouse mapping (real.spacemouse.SpaceMouseConfig)
"""

from __future__ import annotations

import difflib
import ipaddress
import json
import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from autoserl.pose import ActionScale, SafetyBox
from real.franka import FrankaConfig, FrankaGripperConfig
from real.inspire import InspireModbusConfig, InspireSerialConfig
from real.realsense import RealSenseConfig
from real.spacemouse import AXES, SpaceMouseConfig
from real.tasks import ACTION_SCALES, ROBOTS, TASKS
from real.ur5 import UR5Config

__all__ = [
    "CameraConfig",
    "ConfigError",
    "EpisodeConfig",
    "HandConfig",
    "RealConfig",
    "RewardConfig",
    "load_config",
    "parse_config",
]

QUAT_TOL = 1e-3
_HOSTNAME = re.compile(r"^(?=.{1,253}$)([A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)"
                       r"(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class ConfigError(ValueError):
    """A lab config is invalid; the message names the file and the field."""


# --- the validated config ------------------------------------------------------------------------


@dataclass(frozen=True)
class HandConfig:
    link: InspireSerialConfig | InspireModbusConfig
    grasp_angles: tuple[int, ...] | None = None
    forces: tuple[int, ...] | None = None
    speeds: tuple[int, ...] | None = None


@dataclass(frozen=True)
class CameraConfig:
    name: str
    realsense: RealSenseConfig


@dataclass(frozen=True)
class EpisodeConfig:
    home_pose: np.ndarray
    translation_low: np.ndarray
    translation_high: np.ndarray
    rotation_range: float
    action_scale: ActionScale
    max_steps: int = 300
    control_hz: float = 10.0
    reset_speed: float = 0.05
    reset_rot_speed: float = 0.2
    reset_lift: float = 0.0
    settle_time: float = 0.3
    reset_noise_translation: float = 0.0
    reset_noise_rotation: float = 0.0
    driver_timeout: float | None = None

    def safety_box(self) -> SafetyBox:
        return SafetyBox.symmetric_rotation(self.home_pose, self.translation_low,
                                            self.translation_high, self.rotation_range)


@dataclass(frozen=True)
class RewardConfig:
    mode: str = "key"  # "key" | "region" | "key_or_region"
    success_key: str = "s"
    abort_key: str = "a"
    region_low: tuple[float, float, float] | None = None
    region_high: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class RealConfig:
    """A validated lab config. ``source`` is the file it came from."""

    task: str
    robot: str
    arm: FrankaConfig | UR5Config
    episode: EpisodeConfig
    reward: RewardConfig
    gripper: FrankaGripperConfig | None = None
    gripper_grasp: float | None = None
    hand: HandConfig | None = None
    cameras: tuple[CameraConfig, ...] = ()
    teleop: SpaceMouseConfig = field(default_factory=SpaceMouseConfig)
    source: str = "<dict>"

    def safety_box(self) -> SafetyBox:
        return self.episode.safety_box()


# --- reading with named errors -------------------------------------------------------------------


class _Table:
    """One table of the file: typed getters that name ``path.key`` in every error, and a check
    that no unknown key is left over."""

    def __init__(self, data: Any, path: str, source: str):
        self.source = source
        self.path = path
        if not isinstance(data, dict):
            self.fail(f"must be a table of settings, got {type(data).__name__}")
        self.data = data
        self.used: set[str] = set()  # keys read (a present key left unread is unknown)
        self.known: set[str] = set()  # keys asked about, for "did you mean"

    def where(self, key: str | None = None) -> str:
        return ".".join(p for p in (self.path, key) if p) or "<top level>"

    def fail(self, message: str, key: str | None = None):
        raise ConfigError(f"{self.source}: {self.where(key)}: {message}")

    def has(self, key: str) -> bool:
        self.known.add(key)
        return key in self.data

    def raw(self, key: str, default: Any = ..., required: bool = False) -> Any:
        self.used.add(key)
        self.known.add(key)
        if key not in self.data:
            if required or default is ...:
                self.fail("is required but missing", key)
            return default
        return self.data[key]

    def str(self, key: str, default: Any = ..., choices: tuple[str, ...] | None = None) -> Any:
        v = self.raw(key, default)
        if v is default and default is not ...:
            return v
        if not isinstance(v, str) or not v:
            self.fail(f"must be a non-empty string, got {v!r}", key)
        if choices and v not in choices:
            self.fail(f"must be one of {list(choices)}, got {v!r}", key)
        return v

    def number(self, key: str, default: Any = ..., low: float | None = None,
               high: float | None = None, integer: bool = False, low_open: bool = False) -> Any:
        v = self.raw(key, default)
        if v is default and default is not ...:
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            self.fail(f"must be a {'whole ' if integer else ''}number, got {v!r}", key)
        if integer and int(v) != v:
            self.fail(f"must be a whole number, got {v!r}", key)
        bad_low = low is not None and (v <= low if low_open else v < low)
        if bad_low or (high is not None and v > high):
            lo = "-inf" if low is None else f"{low}"
            hi = "inf" if high is None else f"{high}"
            self.fail(f"must be in {'(' if low_open else '['}{lo}, {hi}], got {v!r}", key)
        return int(v) if integer else float(v)

    def vector(self, key: str, n: int, default: Any = ..., integer: bool = False,
               low: float | None = None, high: float | None = None) -> Any:
        v = self.raw(key, default)
        if v is default and default is not ...:
            return v
        if not isinstance(v, (list, tuple)) or len(v) != n:
            self.fail(f"must be a list of {n} numbers, got {v!r}", key)
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not np.isfinite(x):
                self.fail(f"entry {i} must be a number, got {x!r}", key)
            if integer and int(x) != x:
                self.fail(f"entry {i} must be a whole number, got {x!r}", key)
            if (low is not None and x < low) or (high is not None and x > high):
                self.fail(f"entry {i} must be in [{low}, {high}], got {x!r}", key)
        return tuple(int(x) for x in v) if integer else tuple(float(x) for x in v)

    def boolean(self, key: str, default: Any = ...) -> Any:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            self.fail(f"must be true or false, got {v!r}", key)
        return v

    def sub(self, key: str, required: bool = False) -> "_Table | None":
        if key not in self.data:
            if required:
                self.fail(f"the [{self.where(key)}] table is required but missing")
            self.used.add(key)
            return None
        return _Table(self.raw(key), self.where(key) if self.path else key, self.source)

    def done(self) -> None:
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            k = unknown[0]
            known = sorted(self.known | self.used)
            near = difflib.get_close_matches(k, known, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else f"; known fields: {known}"
            self.fail(f"unknown field{hint}", k)


def _address(t: _Table, key: str, allow_hostname: bool = False) -> str:
    v = t.str(key)
    try:
        ip = ipaddress.ip_address(v)
    except ValueError:
        if allow_hostname and _HOSTNAME.match(v) and not v.replace(".", "").isdigit():
            return v
        t.fail(f"must be an IP address{' or host name' if allow_hostname else ''}, got {v!r}",
               key)
    if ip.is_unspecified or ip.is_multicast:
        t.fail(f"{v} is not a usable robot address", key)
    return v


def _serial_port(t: _Table, key: str) -> str:
    v = t.str(key)
    if not (v.startswith("/dev/") or re.fullmatch(r"COM\d+", v) or v.startswith("/tmp/")):
        t.fail(f"must be a serial device such as /dev/ttyUSB0 (or COM3), got {v!r}", key)
    return v


def _build(t: _Table, cls, **kwargs):
    """Construct a driver config, reporting its own validation error at this table."""
    try:
        return cls(**kwargs)
    except ValueError as exc:
        t.fail(str(exc))


def _names(cls) -> set[str]:
    return {f.name for f in fields(cls)}


# --- sections ------------------------------------------------------------------------------------


def _franka_arm(t: _Table) -> FrankaConfig:
    kw: dict[str, Any] = {"hostname": _address(t, "hostname", allow_hostname=True)}
    for key, lo, hi in (("stiffness_translation", 0, 3000), ("stiffness_rotation", 0, 300),
                        ("translational_error_clip", 0, 0.1), ("rotational_error_clip", 0, 0.5),
                        ("force_threshold", 0, 100), ("torque_threshold", 0, 100)):
        if t.has(key):
            kw[key] = t.number(key, low=lo, high=hi, low_open=True)
    if t.has("damping"):
        d = t.raw("damping")
        if d != "critical":
            kw["damping"] = t.vector("damping", 6, low=0)
    if t.has("realtime"):
        kw["realtime"] = t.boolean("realtime")
    t.done()
    return _build(t, FrankaConfig, **kw)


def _ur5_arm(t: _Table, control_hz: float) -> UR5Config:
    kw: dict[str, Any] = {"ip": _address(t, "ip"), "control_period": 1.0 / control_hz}
    for key in ("servo_hz", "lookahead_time", "gain", "max_speed", "max_rot_speed",
                "stop_deceleration", "target_timeout"):
        if t.has(key):
            kw[key] = t.number(key)
    if t.has("wrench_frame"):
        kw["wrench_frame"] = t.str("wrench_frame", choices=("base", "tcp"))
    t.done()
    return _build(t, UR5Config, **kw)


def _hand(t: _Table) -> HandConfig:
    link = t.str("link", choices=("serial", "modbus"))
    if link == "serial":
        kw = {"port": _serial_port(t, "port"), "hand_id": t.number("hand_id", 1, 0, 254, True),
              "baudrate": t.number("baudrate", 115200, integer=True),
              "timeout": t.number("timeout", 0.1, 0.0, 2.0, low_open=True)}
        if kw["baudrate"] not in (19200, 57600, 115200):
            t.fail(f"must be 19200, 57600 or 115200, got {kw['baudrate']}", "baudrate")
        link_cfg = _build(t, InspireSerialConfig, **kw)
    else:
        kw = {"ip": _address(t, "ip"), "port": t.number("port", 6000, 1, 65535, True),
              "device_id": t.number("device_id", 1, 0, 255, True),
              "timeout": t.number("timeout", 0.2, 0.0, 2.0, low_open=True)}
        link_cfg = _build(t, InspireModbusConfig, **kw)
    cfg = HandConfig(
        link=link_cfg,
        grasp_angles=t.vector("grasp_angles", 6, None, integer=True, low=0, high=1000),
        forces=t.vector("forces", 6, None, integer=True, low=0, high=1000),
        speeds=t.vector("speeds", 6, None, integer=True, low=0, high=1000))
    t.done()
    return cfg


def _gripper(t: _Table, hostname: str) -> tuple[FrankaGripperConfig, float | None]:
    kw = {"hostname": hostname}
    if t.has("speed"):
        kw["speed"] = t.number("speed", low=0, high=0.2, low_open=True)
    if t.has("force"):
        kw["force"] = t.number("force", low=0, high=70, low_open=True)
    grasp = t.raw("grasp", None)
    if grasp == "closed":
        grasp = 0.0
    elif grasp is not None:
        grasp = t.number("grasp", low=0.0, high=1.0)
    t.done()
    return _build(t, FrankaGripperConfig, **kw), grasp


def _cameras(items: Any, source: str) -> tuple[CameraConfig, ...]:
    if items is None:
        return ()
    if not isinstance(items, list):
        raise ConfigError(f"{source}: cameras: must be a list of [[cameras]] tables")
    out, names, serials = [], set(), set()
    for i, item in enumerate(items):
        t = _Table(item, f"cameras[{i}]", source)
        name = t.str("name")
        if not _NAME.match(name):
            t.fail(f"must be an identifier such as wrist_1, got {name!r}", "name")
        serial = t.raw("serial")
        if isinstance(serial, int):
            t.fail(f"must be a quoted string (\"{serial}\"): a number may lose leading zeros",
                   "serial")
        if not isinstance(serial, str) or not serial.isdigit():
            t.fail(f"must be the camera's serial number (digits), got {serial!r}", "serial")
        if name in names:
            t.fail(f"duplicate camera name {name!r}", "name")
        if serial in serials:
            t.fail(f"serial {serial} is used by two cameras", "serial")
        names.add(name)
        serials.add(serial)
        kw: dict[str, Any] = {"serial": serial}
        if t.has("crop"):
            kw["crop"] = t.vector("crop", 4, integer=True, low=0)
        if t.has("size"):
            kw["size"] = t.vector("size", 2, integer=True, low=8, high=1024)
        for key in ("width", "height", "fps"):
            if t.has(key):
                kw[key] = t.number(key, integer=True, low=1)
        for key in ("max_frame_age", "first_frame_timeout"):
            if t.has(key):
                kw[key] = t.number(key, low=0, low_open=True)
        t.done()
        out.append(CameraConfig(name, _build(t, RealSenseConfig, **kw)))
    return tuple(out)


def _episode(t: _Table, task: str, robot: str) -> EpisodeConfig:
    limits = TASKS.get(task)
    home = np.asarray(t.vector("home_pose", 7), dtype=np.float64)
    norm = float(np.linalg.norm(home[3:]))
    if abs(norm - 1.0) > QUAT_TOL:
        t.fail(f"quaternion (last 4 values, xyzw) must be unit length, has norm {norm:.4f}",
               "home_pose")
    home[3:] /= norm

    def ranged(key: str, default):
        if t.has(key) or default is None:
            return np.asarray(t.vector(key, 3, low=-0.5, high=0.5))
        t.used.add(key)
        return np.asarray(default, dtype=np.float64)

    low = ranged("translation_low", limits.translation_low if limits else None)
    high = ranged("translation_high", limits.translation_high if limits else None)
    if np.any(low > 0) or np.any(high < 0):
        t.fail("the safety range must contain the home pose: translation_low <= 0 <= "
               f"translation_high on every axis, got low={low.tolist()} high={high.tolist()}")
    if t.has("rotation_range") or limits is None:
        rot = t.number("rotation_range", low=0.0, high=0.5)
    else:
        rot = limits.rotation_range
    scale = t.vector("action_scale", 2, ACTION_SCALES[robot], low=0.0)
    if not (0 < scale[0] <= 0.05):
        t.fail(f"translation scale must be in (0, 0.05] m per step (metres, not mm), got "
               f"{scale[0]}", "action_scale")
    if not (0 < scale[1] <= 0.3):
        t.fail(f"rotation scale must be in (0, 0.3] rad per step, got {scale[1]}", "action_scale")
    control_hz = t.number("control_hz", 10.0, 1.0, 50.0)
    cfg = EpisodeConfig(
        home_pose=home, translation_low=low, translation_high=high, rotation_range=rot,
        action_scale=ActionScale(*scale),
        max_steps=t.number("max_steps", 300, 1, 100_000, integer=True),
        control_hz=control_hz,
        reset_speed=t.number("reset_speed", 0.05, 0.0, 0.25, low_open=True),
        reset_rot_speed=t.number("reset_rot_speed", 0.2, 0.0, 1.0, low_open=True),
        reset_lift=t.number("reset_lift", 0.0, 0.0, 0.1),
        settle_time=t.number("settle_time", 0.3, 0.0, 10.0),
        reset_noise_translation=t.number("reset_noise_translation", 0.0, 0.0, 0.05),
        reset_noise_rotation=t.number("reset_noise_rotation", 0.0, 0.0, 0.2),
        driver_timeout=t.number("driver_timeout", None, 0.0, 1.0 / control_hz, low_open=True),
    )
    t.done()
    return cfg


def _reward(t: _Table | None, episode: EpisodeConfig) -> RewardConfig:
    if t is None:
        return RewardConfig()
    mode = t.str("mode", "key", choices=("key", "region", "key_or_region"))
    kw: dict[str, Any] = {"mode": mode}
    for key, default in (("success_key", "s"), ("abort_key", "a")):
        v = t.str(key, default)
        if len(v) != 1:
            t.fail(f"must be a single key, got {v!r}", key)
        kw[key] = v
    if kw["success_key"] == kw["abort_key"]:
        t.fail("success_key and abort_key must differ", "abort_key")
    if mode != "key":
        kw["region_low"] = t.vector("region_low", 3)
        kw["region_high"] = t.vector("region_high", 3)
        if any(a > b for a, b in zip(kw["region_low"], kw["region_high"])):
            t.fail("region_low must be <= region_high on every axis", "region_low")
        lo, hi = episode.translation_low, episode.translation_high
        if any(b < lo_ or a > hi_ for a, b, lo_, hi_ in
               zip(kw["region_low"], kw["region_high"], lo, hi)):
            t.fail("the success region lies outside the safety box: the robot could never "
                   "reach it", "region_low")
    else:
        for key in ("region_low", "region_high"):
            if t.has(key):
                t.fail("is only used with mode = 'region' or 'key_or_region'", key)
    t.done()
    return RewardConfig(**kw)


def _teleop(t: _Table | None) -> SpaceMouseConfig:
    if t is None:
        return SpaceMouseConfig()
    device = t.str("device", "spacemouse")
    if device != "spacemouse":
        t.fail(f"only 'spacemouse' is supported, got {device!r}", "device")
    kw: dict[str, Any] = {}
    for key in ("deadzone", "translation_gain", "rotation_gain"):
        if t.has(key):
            kw[key] = t.number(key)
    if t.has("axis_order"):
        order = t.raw("axis_order")
        if not isinstance(order, list) or sorted(map(str, order)) != sorted(AXES):
            t.fail(f"must list each of {list(AXES)} once, got {order!r}", "axis_order")
        kw["axis_order"] = tuple(order)
    if t.has("axis_signs"):
        kw["axis_signs"] = t.vector("axis_signs", 6)
    for key in ("success_button", "abort_button"):
        if t.has(key):
            kw[key] = t.number(key, low=0, high=31, integer=True)
    if t.has("name"):
        kw["device"] = t.str("name")
    t.done()
    return _build(t, SpaceMouseConfig, **kw)


# --- entry points --------------------------------------------------------------------------------


def parse_config(data: dict, source: str = "<dict>") -> RealConfig:
    """Validate an already-parsed config (a dict as TOML or JSON gives it)."""
    top = _Table(data, "", source)
    top.raw("format", None)
    version = top.raw("version", 1)
    if version != 1:
        top.fail(f"config format version {version!r} is not supported (this release reads 1)",
                 "version")
    task = top.str("task")
    robot = top.str("robot", choices=ROBOTS)
    limits = TASKS.get(task)
    if limits is not None and limits.robot != robot:
        top.fail(f"task {task!r} runs on the {limits.robot} in this project, not the {robot}",
                 "robot")
    ep_table = top.sub("episode", required=True)
    episode = _episode(ep_table, task, robot)
    arm_table = top.sub("arm", required=True)
    arm = (_franka_arm(arm_table) if robot == "franka"
           else _ur5_arm(arm_table, episode.control_hz))
    gripper = hand = None
    gripper_grasp = None
    if robot == "franka":
        if top.has("hand"):
            top.fail("the Franka cell has a gripper; use [gripper], not [hand]", "hand")
        g = top.sub("gripper")
        if g is not None:
            gripper, gripper_grasp = _gripper(g, arm.hostname)
    else:
        if top.has("gripper"):
            top.fail("the UR5 cell has the Inspire hand; use [hand], not [gripper]", "gripper")
        h = top.sub("hand")
        if h is not None:
            hand = _hand(h)
    cameras = _cameras(top.raw("cameras", None), source)
    reward = _reward(top.sub("reward"), episode)
    teleop = _teleop(top.sub("teleop"))
    top.done()
    return RealConfig(task=task, robot=robot, arm=arm, episode=episode, reward=reward,
                      gripper=gripper, gripper_grasp=gripper_grasp, hand=hand, cameras=cameras,
                      teleop=teleop, source=source)


def load_config(path: str | Path) -> RealConfig:
    """Read and validate a ``.toml`` or ``.json`` lab config."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{path}: not valid JSON: {exc}") from None
    elif path.suffix == ".toml":
        try:
            import tomllib
        except ModuleNotFoundError:  # Python 3.10
            try:
                import tomli as tomllib
            except ModuleNotFoundError:
                raise ConfigError(f"{path}: reading TOML on Python 3.10 needs 'pip install "
                                  f"tomli' (or write the config as JSON)") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    else:
        raise ConfigError(f"{path}: config files are .toml or .json, got {path.suffix!r}")
    return parse_config(data, str(path))
