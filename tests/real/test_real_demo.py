"""Recording a demonstration by teleop through RealRobotEnv, replaying it, recover points."""

from __future__ import annotations

import numpy as np
import pytest

from autoserl.demo import Demonstration
from real.demo import (
    DemoAborted,
    record_demonstration,
    replay_demonstration,
    suggest_recover_points,
)
from real.fakes import ScriptedTeleop, SimArmConfig

DOWN = np.array([1.0, 0.0, 0.0, 0.0])
HOME = np.concatenate([[0.5, 0.0, 0.25], DOWN])
FLOOR = 0.25 - 0.10  # a surface 10 cm below home


def _teleop():
    # idle, then 8 cm down at 1 cm/step, then slower into the surface (contact), then hold
    actions = [np.zeros(6)] * 3 + [np.array([0, 0, -1, 0, 0, 0])] * 8 + \
        [np.array([0, 0, -0.4, 0, 0, 0])] * 12
    return ScriptedTeleop(actions)


def _contact_env(make_env):
    """A surface 10 cm below home; success after pressing on it (> 3 N) for 5 steps."""
    arm_cfg = SimArmConfig(initial_pose=HOME, floor_z=FLOOR, contact_stiffness=2000.0)
    pressing = {"n": 0}

    def success(obs):
        pressing["n"] = pressing["n"] + 1 if obs["state"]["tcp_wrench"][2] > 3.0 else 0
        return pressing["n"] >= 5

    return make_env(arm_config=arm_cfg, keys=False, success_fn=success)


def test_record_demonstration_round_trips_and_places_recover_points(make_env, tmp_path):
    env, arm, _ = _contact_env(make_env)
    demo = record_demonstration(env, _teleop(), task="plug_insertion", robot="franka")
    assert isinstance(demo, Demonstration)
    assert np.abs(demo.actions[0]).max() > 0  # idle steps were not recorded
    assert demo.rewards[-1] == 1.0 and demo.rewards[:-1].sum() == 0
    rp0, rp1 = demo.recover_points
    force = demo.observations["state"]["tcp_wrench"][:, 2]
    contact = int(np.flatnonzero(force > 3.0)[0])
    assert rp0 < contact <= rp1 < len(demo)
    assert demo.tcp_poses[rp0][2] - FLOOR >= 0.01 - 1e-6  # pre-contact, 1 cm clear
    loaded = Demonstration.load(demo.save(tmp_path / "demo.npz"))
    assert loaded.recover_points == demo.recover_points
    assert loaded.metadata["robot"] == "franka"

    log = replay_demonstration(env, demo)
    assert log.success
    assert len(log.per_step_lines()) == len(log.poses)
    assert np.linalg.norm(log.final_pose[:3] - demo.tcp_poses[-1][:3]) < 0.005


def test_an_unfinished_demonstration_is_refused(make_env):
    env, _, keys = make_env(max_steps=5)
    with pytest.raises(DemoAborted, match="without success"):
        record_demonstration(env, ScriptedTeleop([np.array([0, 0, -1, 0, 0, 0])] * 10),
                             task="plug_insertion", robot="franka")
    teleop = ScriptedTeleop([np.array([0, 0, -1, 0, 0, 0])] * 10, events={4: "abort"})
    env2, _, _ = make_env(keys=teleop)  # the teleop's buttons are the env's key source
    with pytest.raises(DemoAborted, match="aborted"):
        record_demonstration(env2, teleop, task="plug_insertion", robot="franka")


def test_suggest_recover_points_from_progress_without_wrench():
    z = np.concatenate([np.linspace(0.15, 0.02, 14), np.linspace(0.015, -0.009, 9)])
    poses = np.zeros((len(z), 7))
    poses[:, 2] = z
    poses[:, 3] = 1.0
    s = suggest_recover_points(poses)
    assert "no contact" in s.reason
    assert s.rp0 < s.rp1 < len(poses) - 1
    # by hand: the stand-in contact is the first pose within 13 mm of the final z (-9 mm),
    # z = 3 mm at step 18; rp0 the last one 10 mm above it, z = 15 mm at step 14
    assert (s.contact_index, s.rp0) == (18, 14)
    # rp1 is engaged: 3 mm past the stand-in contact point toward the final pose (step 19 is
    # 3 mm on paper and a hair less in floating point, so step 20)
    assert s.rp1 == 20
    assert poses[s.contact_index, 2] - poses[s.rp1, 2] >= 0.003 - 1e-9
    assert poses[s.rp0, 2] - poses[s.contact_index, 2] >= 0.01 - 1e-9


def test_suggest_recover_points_with_wrench_ignores_sensor_bias():
    n = 30
    poses = np.zeros((n, 7))
    poses[:, 3] = 1.0
    poses[:, 2] = np.linspace(0.1, -0.01, n)
    wrench = np.zeros((n, 6))
    wrench[:, 2] = 5.0  # a biased sensor: 5 N at rest
    wrench[20:, 2] += 8.0  # contact from step 20
    wrench[21, 2] = 5.5  # a single-sample dip does not hide it, a single spike would not fire
    wrench[3, 2] = 30.0
    s = suggest_recover_points(poses, wrench)
    assert s.contact_index == 22
    assert s.rp0 < 22 < s.rp1
