"""Lab config files: the shipped examples load, and every mistake names its field."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from real.build import Drivers, describe, make_env
from real.config import ConfigError, load_config, parse_config
from real.fakes import FakeHand, SimArm, SimArmConfig
from real.inputs import QueueKeySource

CONFIGS = sorted((Path(__file__).parents[2] / "real" / "configs").glob("*.*"))

BASE = {
    "task": "tape_hanging",
    "robot": "ur5",
    "arm": {"ip": "192.168.1.102"},
    "hand": {"link": "serial", "port": "/dev/ttyUSB0", "grasp_angles": [300] * 6},
    "cameras": [{"name": "wrist_1", "serial": "130322270001"}],
    "episode": {"home_pose": [-0.12, -0.45, 0.30, 1.0, 0.0, 0.0, 0.0]},
    "reward": {"mode": "key"},
}


def test_example_configs_exist_and_validate():
    assert len(CONFIGS) >= 3
    for path in CONFIGS:
        cfg = load_config(path)
        box = cfg.safety_box()
        assert box.contains(cfg.episode.home_pose)
        assert describe(cfg)["task"] == cfg.task


def test_defaults_come_from_the_task_table():
    cfg = parse_config(copy.deepcopy(BASE))
    assert cfg.episode.action_scale.translation == 0.005
    np.testing.assert_allclose(cfg.episode.translation_low, [-0.04, -0.04, -0.16])
    assert cfg.episode.rotation_range == 0.0225
    assert cfg.arm.control_period == pytest.approx(0.1)
    assert cfg.hand.link.baudrate == 115200


def _with(path: str, value, base=BASE):
    data = copy.deepcopy(base)
    node = data
    *parents, leaf = path.split(".")
    for p in parents:
        node = node[int(p)] if p.isdigit() else node[p]
    if value is KeyError:
        del node[leaf]
    else:
        node[leaf] = value
    return data


@pytest.mark.parametrize("path,value,message", [
    ("arm.ip", KeyError, r"arm\.ip: is required"),
    ("arm.ip", "192.168.1.300", r"arm\.ip: must be an IP address"),
    ("arm.ip", "robot.local", r"arm\.ip: must be an IP address"),
    ("arm.gain", 50.0, r"arm: UR5 gain must be 100…2000"),
    ("arm.gian", 300.0, r"arm\.gian: unknown field; did you mean 'gain'"),
    ("robot", "franka", r"robot: task 'tape_hanging' runs on the ur5"),
    ("robot", "kuka", r"robot: must be one of"),
    ("hand.port", "ttyUSB0", r"hand\.port: must be a serial device"),
    ("hand.link", "usb", r"hand\.link: must be one of \['serial', 'modbus'\]"),
    ("hand.grasp_angles", [300] * 5, r"hand\.grasp_angles: must be a list of 6"),
    ("hand.grasp_angles", [300, 300, 300, 300, 300, 1200], r"hand\.grasp_angles: entry 5"),
    ("cameras.0.serial", 130322270001, r"cameras\[0\]\.serial: must be a quoted string"),
    ("cameras.0.name", "wrist 1", r"cameras\[0\]\.name: must be an identifier"),
    ("cameras.0.crop", [0, 0, 700, 480], r"cameras\[0\]: RealSense crop"),
    ("cameras.0.first_frame_timeout", 0, r"cameras\[0\]\.first_frame_timeout: must be in \(0"),
    ("episode.home_pose", [0, 0, 0.3, 1, 0, 0, 0.5], r"episode\.home_pose: quaternion"),
    ("episode.home_pose", [0, 0, 0.3, 1, 0, 0], r"episode\.home_pose: must be a list of 7"),
    ("episode.translation_low", [0.01, -0.04, -0.16], r"must contain the home pose"),
    ("episode.action_scale", [5.0, 0.05], r"episode\.action_scale: .*metres, not mm"),
    ("episode.max_steps", 0, r"episode\.max_steps: must be in \[1"),
    ("episode.control_hz", "10", r"episode\.control_hz: must be a number"),
    ("reward.mode", "classifier", r"reward\.mode: must be one of"),
    ("reward.region_low", [0, 0, 0], r"reward\.region_low: is only used with mode"),
    ("episode", KeyError, r"the \[episode\] table is required"),
    ("version", 2, r"version: config format version 2"),
    ("gripper", {"force": 20}, r"gripper: the UR5 cell has the Inspire hand"),
])
def test_mistakes_name_the_field(path, value, message):
    with pytest.raises(ConfigError, match=message):
        parse_config(_with(path, value), "lab.toml")


def test_duplicate_camera_serial():
    data = copy.deepcopy(BASE)
    data["cameras"].append({"name": "wrist_2", "serial": "130322270001"})
    with pytest.raises(ConfigError, match=r"cameras\[1\]\.serial: serial 130322270001 is used"):
        parse_config(data)


def test_region_outside_the_box_is_refused():
    data = _with("reward", {"mode": "region", "region_low": [0, 0, -0.5],
                            "region_high": [0.01, 0.01, -0.3]})
    with pytest.raises(ConfigError, match="outside the safety box"):
        parse_config(data)


def test_franka_stiffness_and_hostname():
    franka = {"task": "plug_insertion", "robot": "franka",
              "arm": {"hostname": "panda.lab", "stiffness_translation": 2000.0},
              "episode": {"home_pose": [0.55, 0, 0.22, 1, 0, 0, 0]}}
    assert parse_config(franka).arm.hostname == "panda.lab"
    with pytest.raises(ConfigError, match=r"arm\.stiffness_translation: must be in \(0, 3000"):
        parse_config(_with("arm.stiffness_translation", 5000.0, franka))
    with pytest.raises(ConfigError, match=r"hand: the Franka cell has a gripper"):
        parse_config(_with("hand", {"link": "serial"}, franka))


def test_unknown_task_needs_explicit_ranges():
    data = _with("task", "peg_in_hole")
    with pytest.raises(ConfigError, match=r"episode\.translation_low: is required"):
        parse_config(data)
    data["episode"].update(translation_low=[-0.01] * 3, translation_high=[0.01] * 3,
                           rotation_range=0.01)
    assert parse_config(data).task == "peg_in_hole"


def test_file_errors(tmp_path):
    bad = tmp_path / "cell.toml"
    bad.write_text("task = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)
    (tmp_path / "cell.yaml").write_text("task: x")
    with pytest.raises(ConfigError, match=r"\.toml or \.json"):
        load_config(tmp_path / "cell.yaml")
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "missing.toml")
    good = tmp_path / "cell.json"
    good.write_text(json.dumps(BASE))
    assert load_config(good).source == str(good)


def test_make_env_from_a_config_with_fake_drivers(vclock):
    cfg = parse_config(copy.deepcopy(BASE))
    home = cfg.episode.home_pose
    hand = FakeHand()
    drivers = Drivers(arm=SimArm(SimArmConfig(initial_pose=home), clock=vclock), hand=hand)
    env = make_env(cfg, drivers=drivers, keys=QueueKeySource(), clock=vclock,
                   sleep=vclock.sleep)
    try:
        obs, _ = env.reset()
        assert hand.commands[0] == ("angles", (300,) * 6)  # the grasp is held at every reset
        assert obs["state"]["hand"].tolist() == [0.3] * 6
        obs, *_ = env.step(np.array([1, 0, 0, 0, 0, 0], dtype=np.float32))
        assert obs["state"]["tcp_pose"][0] - home[0] == pytest.approx(0.005, abs=1e-4)
    finally:
        env.close()
