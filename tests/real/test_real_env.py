"""RealRobotEnv: episode loop, reset path, reward sources, fault handling (simulated arm)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from autoserl.demo import Demonstration
from autoserl.pose import translation_distance
from real.env import RegionSuccess
from real.fakes import ArmFault, FakeCamera, FakeHand, SimArmConfig
from real.interfaces import ConnectionLost, DriverTimeout
from real.safety import RobotFault, SafetyError, UnsafeActionError

DOWN = np.array([1.0, 0.0, 0.0, 0.0])
HOME = np.concatenate([[0.5, 0.0, 0.25], DOWN])
ZERO = np.zeros(6, dtype=np.float32)
DOWN_ACTION = np.array([0, 0, -1, 0, 0, 0], dtype=np.float32)


def test_observation_contract(make_env):
    env, _, _ = make_env(env_kwargs={"hand": FakeHand(), "cameras": {"wrist_1": FakeCamera()}})
    obs, info = env.reset()
    assert info["success"] is False
    state = obs["state"]
    assert {k: v.shape for k, v in state.items()} == {
        "tcp_pose": (7,), "tcp_vel": (6,), "tcp_wrench": (6,), "hand": (6,)}
    assert obs["images"]["wrist_1"].shape == (128, 128, 3)
    assert obs["images"]["wrist_1"].dtype == np.uint8
    assert env.observation_space.contains(obs)
    np.testing.assert_allclose(state["tcp_pose"], HOME, atol=1e-6)


def test_truncates_at_300_steps_not_terminal(make_env):
    env, arm, _ = make_env()
    env.reset()
    for t in range(1, 301):
        obs, reward, terminated, truncated, info = env.step(ZERO)
        assert not terminated and reward == 0.0
        assert truncated == (t == 300)
    assert info["step"] == 300 and not info["success"]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(ZERO)


def test_success_by_key_terminates_with_reward(make_env):
    env, _, keys = make_env()
    env.reset()
    for _ in range(6):
        assert env.step(DOWN_ACTION)[2] is False
    keys.press("success")
    _, reward, terminated, truncated, info = env.step(ZERO)
    assert (reward, terminated, truncated, info["success"]) == (1.0, True, False, True)


def test_abort_key_truncates(make_env):
    env, _, keys = make_env()
    env.reset()
    keys.press("abort")
    _, reward, terminated, truncated, info = env.step(ZERO)
    assert (reward, terminated, truncated, info["aborted"]) == (0.0, False, True, True)


def test_stale_key_presses_are_dropped_at_reset(make_env):
    env, _, keys = make_env()
    keys.press("success")
    env.reset()
    assert env.step(ZERO)[2] is False


def test_success_predicate(make_env):
    region = RegionSuccess(HOME, (-0.01, -0.01, -0.2), (0.01, 0.01, -0.045))
    env, _, _ = make_env(keys=False, success_fn=region)
    env.reset()
    results = []
    for _ in range(10):
        results.append(env.step(DOWN_ACTION))
        if results[-1][2]:
            break
    assert len(results) == 5  # ~1 cm per step (impedance lag); the region starts 4.5 cm below
    assert results[-1][1] == 1.0 and results[-1][4]["success"]


def test_reset_path_is_slerp_home_inside_the_box(make_env):
    start = HOME.copy()
    start[:3] += [0.025, -0.02, -0.12]
    env, arm, _ = make_env(start=start, reset_speed=0.05, reset_lift=0.005)
    _, info = env.reset()
    sent = np.array(env.arm.sent)
    assert len(sent) == info["reset_path_steps"]
    assert all(env.box.contains(p) for p in sent)
    assert all(env.box.contains(p) for _, p in arm.commands)  # what the arm actually received
    np.testing.assert_allclose(sent[-1], HOME, atol=1e-9)
    steps = np.linalg.norm(np.diff(sent[:, :3], axis=0), axis=1)
    assert steps.max() <= 0.05 * 0.1 + 1e-9  # reset_speed × period
    assert sent[0][2] > start[2]  # lifted first
    assert translation_distance(env.raw_arm.tcp_pose(), HOME) < 1e-4


def test_reset_refuses_a_start_far_outside_the_box(make_env):
    start = HOME.copy()
    start[0] += 0.2
    env, arm, _ = make_env(start=start)
    with pytest.raises(SafetyError, match="outside the safety box"):
        env.reset()
    assert arm.commands == []
    assert arm.stop_times  # the fault path stopped the arm


@pytest.mark.parametrize("bad", [
    [np.nan, 0, 0, 0, 0, 0], [0, 0, np.inf, 0, 0, 0], [1.5, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, -1.01],
    [0, 0, 0], "left",
])
def test_nan_and_out_of_range_actions_are_refused(make_env, bad):
    env, arm, _ = make_env()
    env.reset()
    n = len(arm.commands)
    with pytest.raises(UnsafeActionError, match="refused"):
        env.step(np.asarray(bad, dtype=object) if isinstance(bad, str) else np.asarray(bad))
    assert len(arm.commands) == n
    env.step(ZERO)  # a refused action is not a robot fault


def test_steady_10hz_period_in_real_time(make_env):
    env, _, _ = make_env(real_time=True)
    env.reset()
    stamps = []
    for i in range(8):
        if i == 3:
            time.sleep(0.04)  # a slow policy step is absorbed by the period
        env.step(ZERO)
        stamps.append(time.monotonic())
    dt = np.diff(stamps)
    assert np.all(np.abs(dt - 0.1) < 0.03), dt


@pytest.mark.parametrize("kind,method,error", [
    ("hang", "read_state", DriverTimeout),
    ("hang", "move_to", DriverTimeout),
    ("timeout", "read_state", DriverTimeout),
    ("disconnect", "move_to", ConnectionLost),
    ("exception", "read_state", RuntimeError),
])
def test_a_driver_fault_stops_the_arm_within_one_period(make_env, kind, method, error):
    env, arm, _ = make_env(real_time=True)
    env.reset()
    env.step(DOWN_ACTION)
    arm.inject(ArmFault(kind, method=method, duration=2.0 if kind == "hang" else 0.03))
    stops_before = len(arm.stop_times)
    with pytest.raises(error):
        env.step(DOWN_ACTION)
    arm.release()
    assert len(arm.stop_times) > stops_before
    fault_at = arm.fault_log[-1][0]
    assert arm.stop_times[-1] - fault_at < env.settings.period
    assert not arm.moving
    assert env.fault is not None and env.fault.stop_duration < env.settings.period
    with pytest.raises(RobotFault, match="reset"):
        env.step(ZERO)
    if kind == "disconnect":
        arm.connect()
    env.reset()  # recovers (recover_errors, a fresh watchdog) and moves again
    assert arm.recoveries
    env.step(ZERO)


def test_ctrl_c_stops_the_arm_first(make_env, vclock):
    calls = {"n": 0}
    order = []

    def sleep(dt):
        calls["n"] += 1
        if calls["n"] == 5:
            order.append("interrupt")
            raise KeyboardInterrupt
        vclock.sleep(dt)

    env, arm, _ = make_env()
    env.deadline.sleep = sleep
    env.reset()
    stop = arm.stop

    def recording_stop():
        order.append("stop")
        stop()

    arm.stop = recording_stop
    with pytest.raises(KeyboardInterrupt):
        for _ in range(10):
            env.step(DOWN_ACTION)
    assert order[:2] == ["interrupt", "stop"]


def test_fault_guard_stops_before_saving_and_the_save_is_loadable(make_env, tmp_path):
    env, arm, _ = make_env()
    order = []
    stop = arm.stop
    arm.stop = lambda: (order.append("stop"), stop())
    poses = []

    def save(exc):
        order.append("save")
        demo = Demonstration(np.array(poses), np.zeros((len(poses), 6)), (0, 1))
        demo.save(tmp_path / "buffer.npz")

    with pytest.raises(ZeroDivisionError):
        with env.fault_guard(on_fault=[save]):
            obs, _ = env.reset()
            for _ in range(5):
                poses.append(obs["state"]["tcp_pose"])
                obs = env.step(ZERO)[0]
            raise ZeroDivisionError("the policy crashed")
    assert order[0] == "stop" and "save" in order and order.index("save") > 0
    assert len(Demonstration.load(tmp_path / "buffer.npz")) == 5


def test_intervention_wrapper_runs_on_the_real_env(make_env):
    from autoserl.intervention import AutoIntervention, InterventionConfig, InterventionWrapper
    from benchmark.kinematic import KinematicInsertionEnv, record_demo

    kin = KinematicInsertionEnv()
    demo = record_demo(kin)
    env, _, keys = make_env(safety_box=kin.safety_box, start=kin.reset_pose,
                            arm_config=SimArmConfig(initial_pose=kin.reset_pose))
    wrapped = InterventionWrapper(env, AutoIntervention(demo, InterventionConfig()))
    wrapped.reset()
    kinds = []
    for _ in range(25):
        _, _, terminated, truncated, info = wrapped.step(ZERO)
        kinds.append(info["intervention"])
        assert env.box.contains(info["sent_pose"])
    assert "window" in kinds  # a still policy falls behind the window and gets moved
