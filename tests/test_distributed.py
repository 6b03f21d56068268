"""The actor/learner split on a local Ray instance: the learner in its own process, transitions
there and weights back, an unreachable learner holding the robot, a dead one stopping the run."""

from __future__ import annotations

import os
import re
import threading
import time

import numpy as np
import pytest
import ray

from autoserl.checkpoint import load_checkpoint
from autoserl.distributed import LearnerUnreachable
from autoserl.intervention import InterventionConfig
from autoserl.learner import SACConfig
from autoserl.pose import ActionScale
from autoserl.trainer import TrainConfig, Trainer
from benchmark.kinematic import KinematicInsertionEnv, record_demo
from real.env import EnvSettings, RealRobotEnv
from real.fakes import FakeGripper, SimArm, SimArmConfig
from real.inputs import QueueKeySource


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, configure_logging=False)
    yield
    ray.shutdown()


def kinematic_trainer(run_dir, steps, **train):
    cfg = TrainConfig(total_steps=steps, eval_every=0, progress=False, ray_address="local",
                      learner_threads=1, **train)
    return Trainer(KinematicInsertionEnv(start_offset=(0.003, 0.0, 0.0)), record_demo(), run_dir,
                   interventions=InterventionConfig(), sac=SACConfig(batch_size=32), config=cfg)


def test_learner_runs_in_its_own_process_and_sends_weights_back(tmp_path):
    trainer = kinematic_trainer(tmp_path, 300, learning_starts=50, sync_every=25,
                                checkpoint_every=100)
    initial = {k: v.clone() for k, v in trainer.agent.actor.state_dict().items()}
    result = trainer.run()
    learner = trainer.learner
    assert learner.learner_pid is not None and learner.learner_pid != os.getpid()
    assert result.steps == 300 and trainer.replay_buffer.size == 300
    # every transition reached the learner, and it kept the update-to-data ratio
    learner_steps = trainer.agent.num_updates // trainer.sac_config.critic_actor_ratio
    assert 250 - 25 <= learner_steps <= 250
    # the final agent came back: trained weights, the acting policy's the same
    final = trainer.agent.actor.state_dict()
    assert any(not np.allclose(initial[k], final[k]) for k in final)
    state, _, replay = load_checkpoint(tmp_path)
    assert state["step"] == 300 and replay.size == 300
    assert state["agent"]["num_updates"] == trainer.agent.num_updates


def test_a_dead_learner_stops_the_run_and_leaves_a_loadable_checkpoint(tmp_path):
    trainer = kinematic_trainer(tmp_path, 2000, learning_starts=20, sync_every=10,
                                learner_timeout=1.0)

    def kill_when_running():
        while trainer.learner is None or trainer.step < 60:
            time.sleep(0.01)
        ray.kill(trainer.learner.server)

    killer = threading.Thread(target=kill_when_running, daemon=True)
    killer.start()
    with pytest.raises(LearnerUnreachable, match="died"):
        trainer.run()
    state, demo_buffer, replay = load_checkpoint(tmp_path)
    assert 60 <= state["step"] < 2000 and replay.size == state["step"] == trainer.step
    assert demo_buffer.size >= len(record_demo())


def sim_arm_env(control_hz=20.0):
    kin = KinematicInsertionEnv()
    arm = SimArm(SimArmConfig(initial_pose=kin.reset_pose))
    settings = EnvSettings(safety_box=kin.safety_box, action_scale=ActionScale(0.01, 0.06),
                           control_hz=control_hz, max_steps=40, settle_time=0.0)
    return RealRobotEnv(arm, settings, gripper=FakeGripper(), keys=QueueKeySource()), arm


def test_an_unreachable_learner_holds_the_robot_then_the_run_resumes(tmp_path):
    env, arm = sim_arm_env()
    # A timeout well above a busy learner's ordinary answer time (and no multi-second first
    # compile), so the drill's silence is the only one.
    cfg = TrainConfig(total_steps=120, learning_starts=20, eval_every=0, progress=False,
                      ray_address="local", sync_every=10, learner_timeout=1.0,
                      learner_threads=1)
    trainer = Trainer(env, record_demo(), tmp_path, interventions=InterventionConfig(),
                      sac=SACConfig(batch_size=32, compile=False), config=cfg)
    drill = {}

    def partition():
        # Mid-episode (episodes are 40 steps): at a step count of 40 the drill fell on the
        # reset's move home, which makes no learner call, and a 3 s silence could pass unseen.
        while trainer.learner is None or trainer.step < 50:
            time.sleep(0.005)
        drill["start"] = time.monotonic()
        trainer.learner.server.hold_for.remote(3.0)

    threading.Thread(target=partition, daemon=True).start()
    try:
        result = trainer.run()
    finally:
        env.close()
    assert result.steps == 120 and not result.interrupted
    holds = trainer.learner.holds
    assert len(holds) == 1 and 2.0 < holds[0] < 4.0
    # the arm was stopped once a call had gone unanswered for learner_timeout ...
    call = trainer.learner.hold_starts[0]
    assert call >= drill["start"]
    stops = [t for t in arm.stop_times if t >= call]
    assert stops and stops[0] - call < cfg.learner_timeout + env.settings.period + 0.5
    # ... and was sent nothing until the learner answered
    quiet = [t for t, _ in arm.commands if stops[0] < t < call + holds[0] - 0.2]
    assert quiet == []
    assert env.fault is None


def test_the_robot_commands_and_a_ray_training_run_on_the_sim_arm(tmp_path, capsys,
                                                                   write_cell):
    """record-demo → replay-demo → train --robot --ray → eval, all through RealRobotEnv on
    the simulated arm: the code path of a lab session, with the learner in another process."""
    from autoserl.cli import main
    from autoserl.demo import Demonstration

    cell = write_cell(max_steps=40, gripper="closed")
    operator = tmp_path / "operator.npz"  # what the operator's hand does: 1 cm/s down, twice
    down = np.tile(np.array([0, 0, -0.5, 0, 0, 0], np.float32), (12, 1))
    Demonstration(np.tile([0.5, 0.0, 0.25, 1, 0, 0, 0], (12, 1)), down, (0, 1)).save(operator)
    demo = tmp_path / "demo.npz"
    assert main(["record-demo", "--robot", str(cell), "--sim", "--teleop-actions", str(operator),
                 "-o", str(demo)]) == 0
    recorded = Demonstration.load(demo)
    assert 5 <= len(recorded) <= 12 and recorded.metadata["task"] == "plug_insertion"
    assert recorded.tcp_poses[-1][2] < 0.25 - 0.025  # it went down toward the region

    assert main(["replay-demo", "--robot", str(cell), "--sim", str(demo), "--rp0", "1",
                 "--rp1", "3"]) == 0  # the replay succeeds
    out = capsys.readouterr().out
    assert "replay succeeded" in out and "|F|=" in out and "suggested recover points" in out
    assert Demonstration.load(demo).recover_points == (1, 3)

    run = tmp_path / "run"
    assert main(["train", "--robot", str(cell), "--sim", "--demo", str(demo), "--run-dir",
                 str(run), "--ray", "local", "--steps", "120", "--learning-starts", "20",
                 "--sync-every", "10", "--learner-threads", "1", "--sac-batch-size", "32",
                 "--no-progress"]) == 0
    state, _, replay = load_checkpoint(run)
    assert state["step"] == 120 and replay.size == 120 and state["agent"]["num_updates"] > 0
    assert (run / "robot_config.toml").read_text() == cell.read_text()
    assert main(["eval", str(run), "--episodes", "2"]) == 0
    assert re.search(r"^plug_insertion \(autoserl, step 120, deterministic policy\): [012]/2 "
                     r"successes, mean length", capsys.readouterr().out, re.M)
