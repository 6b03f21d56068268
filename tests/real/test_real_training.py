"""The trainer on RealRobotEnv over the simulated arm: a driver fault mid-training stops the arm
within one control period, then the checkpoint and buffers are written and load."""

from __future__ import annotations

import numpy as np
import pytest

from autoserl.checkpoint import load_checkpoint
from autoserl.intervention import InterventionConfig
from autoserl.learner import SACConfig
from autoserl.trainer import TrainConfig, Trainer
from benchmark.kinematic import KinematicInsertionEnv, record_demo
from real.fakes import ArmFault, FakeGripper, SimArmConfig
from real.interfaces import ConnectionLost, DriverTimeout


@pytest.mark.parametrize("kind,method,error", [
    ("timeout", "move_to", DriverTimeout),
    ("hang", "read_state", DriverTimeout),
    ("disconnect", "move_to", ConnectionLost),
])
@pytest.mark.parametrize("async_learner", [False, True])
def test_a_fault_mid_training_stops_the_arm_first_and_the_buffers_load(
        make_env, tmp_path, kind, method, error, async_learner):
    kin = KinematicInsertionEnv()
    # 10 Hz, the call deadline half the period, 50 ms: at 20 Hz (25 ms) a healthy move_to on a
    # loaded 2-CPU machine once overran it, and the run stopped before the injected fault.
    env, arm, _ = make_env(real_time=True, safety_box=kin.safety_box, control_hz=10.0,
                           max_steps=30, arm_config=SimArmConfig(initial_pose=kin.reset_pose),
                           env_kwargs={"gripper": FakeGripper()})
    cfg = TrainConfig(total_steps=500, learning_starts=10, eval_every=0, progress=False,
                      async_learner=async_learner, sync_every=5, learner_threads=1)
    trainer = Trainer(env, record_demo(kin), tmp_path, interventions=InterventionConfig(),
                      sac=SACConfig(batch_size=32), config=cfg)
    arm.inject(ArmFault(kind, method=method, after_calls=45, duration=0.03 if kind == "timeout"
                        else 2.0))  # "timeout": the driver's own, before the deadline
    order = []
    stop, save = arm.stop, trainer.save
    arm.stop = lambda: (order.append("stop"), stop())
    trainer.save = lambda: (order.append("save"), save())[1]
    with pytest.raises(error):
        trainer.run()
    arm.release()
    fault_at = arm.fault_log[-1][0]
    assert arm.stop_times and arm.stop_times[0] >= fault_at
    assert arm.stop_times[0] - fault_at < env.settings.period  # within one control period
    assert not arm.moving
    assert order[0] == "stop" and order[-1] == "save"
    state, demo_buffer, replay = load_checkpoint(tmp_path)
    assert 10 < state["step"] == trainer.step == replay.size < 500
    stored = replay._obs["state/tcp_pose"][:replay.size]
    assert np.all(np.isfinite(stored))
    assert all(kin.safety_box.contains(p, tol=1e-6) for p in stored)  # float32 storage
    assert demo_buffer.size > len(record_demo(kin))  # the interventions went there too
