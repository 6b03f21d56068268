"""The critic check (``autoserl.diagnostics``, ``autoserl critic``): returns, ring order, and a
critic known to over- or under-estimate caught as such."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from autoserl.diagnostics import check_critic, chronological_indices, discounted_returns
from autoserl.intervention import InterventionConfig
from autoserl.learner import SACConfig
from autoserl.learner.buffers import ReplayBuffer
from autoserl.learner.spec import ObsSpec
from autoserl.trainer import TrainConfig, Trainer
from benchmark.kinematic import KinematicInsertionEnv, record_demo

BIN = Path(sys.executable).parent


def test_returns_are_exact_only_for_episodes_that_terminated():
    #         episode A (success at its 3rd step)  B (truncated)  unfinished
    rewards = [0, 0, 1, 0, 0, 0]
    terminated = [0, 0, 1, 0, 0, 0]
    truncated = [0, 0, 0, 0, 1, 0]
    returns, exact = discounted_returns(np.array(rewards), np.array(terminated),
                                        np.array(truncated), 0.5)
    np.testing.assert_allclose(returns, [0.25, 0.5, 1.0, 0.0, 0.0, 0.0])
    assert exact.tolist() == [True, True, True, False, False, False]


def test_a_wrapped_ring_is_read_from_its_oldest_transition():
    obs = {"state": {"x": np.zeros(1, np.float32)}}
    buf = ReplayBuffer(4, ObsSpec.from_observation(obs), action_dim=1, check_memory=False)
    for i in range(6):
        buf.add(obs, np.zeros(1), float(i), obs, False, False)
    order = chronological_indices(buf)
    assert buf.gather(order)["rewards"].tolist() == [2.0, 3.0, 4.0, 5.0]


def _collected(tmp_path) -> Trainer:
    """A run whose episodes end in success (the interventions lift a jammed start) and in
    truncation; no updates: the tests set the critic themselves."""
    env = KinematicInsertionEnv(start_offset=(0.003, 0.0, 0.0))
    trainer = Trainer(env, record_demo(), tmp_path, interventions=InterventionConfig(),
                      sac=SACConfig(batch_size=32, compile=False),
                      config=TrainConfig(total_steps=400, learning_starts=10_000, eval_every=0,
                                         progress=False))
    trainer.run()
    return trainer


@pytest.mark.parametrize("value, over", [(5.0, True), (-5.0, False)])
def test_a_critic_set_to_a_constant_is_measured_against_the_returns(tmp_path, value, over):
    trainer = _collected(tmp_path)
    demo = trainer.demos[0]
    with torch.no_grad():  # Q(s, a) = value everywhere
        trainer.agent.critic.out.weight.zero_()
        trainer.agent.critic.out.bias.fill_(value)
    check = check_critic(trainer.agent, trainer.replay_buffer, demo.tcp_poses[-1, :3],
                         float(demo.action_scale[0]))
    assert check.transitions > 0 and check.start_states > 0
    assert check.q_mean == pytest.approx(value, abs=1e-5)
    assert check.policy_margin == pytest.approx(0.0, abs=1e-5)
    assert 0.0 <= check.return_mean <= 1.0
    assert (check.q_mean > check.return_mean) is over
    assert check.start_over_bound == (1.0 if over else 0.0)


def test_autoserl_critic_reports_a_runs_checkpoint(tmp_path, kinematic_run):
    out = subprocess.run([str(BIN / "autoserl"), "critic", str(kinematic_run), "--json",
                          str(tmp_path / "critic.json")], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr
    assert "at step 300" in out.stdout and "discounted return" in out.stdout
    numbers = json.loads((tmp_path / "critic.json").read_text())
    assert numbers["start_states"] >= 1 and np.isfinite(numbers["start_q_mean"])
