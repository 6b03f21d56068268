"""The critic check (``autoserl.diagnostics``, ``autoserl critic``): returns, ring order, a
critic known to over- or under-estimate caught as such, and the demo-action check on critics and
policies whose answers are known."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from autoserl.diagnostics import (
    check_critic,
    check_demo_actions,
    chronological_indices,
    discounted_returns,
    first_demo_arrays,
)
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


def test_the_demo_check_reads_the_first_demo_back_from_the_demo_buffer(tmp_path):
    trainer = _collected(tmp_path)
    arrays = first_demo_arrays(trainer)
    demo = trainer.demos[0]
    np.testing.assert_allclose(arrays["actions"], demo.actions, atol=1e-6)
    assert arrays["rewards"][-1] == 1.0 and arrays["terminated"][-1] == 1.0


def test_a_critic_that_wants_the_demo_action_is_read_as_such(tmp_path, monkeypatch):
    trainer = _collected(tmp_path)
    agent, arrays = trainer.agent, first_demo_arrays(trainer)
    demo_a = torch.as_tensor(arrays["actions"])
    # Q(s, a) = -||a - a_demo(s)||^2 for both critics; the policy doubles the demo's move
    monkeypatch.setattr(agent.critic, "head",
                        lambda features, a: -((a - demo_a) ** 2).sum(-1).expand(2, -1))
    monkeypatch.setattr(agent, "act_batch", lambda obs, deterministic=False: 2.0 * demo_a)
    check = check_demo_actions(agent, arrays)
    moving = np.linalg.norm(arrays["actions"][:, :3], axis=1) > 1e-6
    assert check.states == len(arrays["actions"]) and moving.any()
    assert check.q_demo == pytest.approx(0.0, abs=1e-6)
    assert check.q_policy == pytest.approx(-float((demo_a ** 2).sum(-1).mean()), rel=1e-5)
    assert check.q_reversed < check.q_demo and check.q_random < check.q_demo
    assert check.demo_beats_reversed == pytest.approx(float(
        (np.abs(arrays["actions"]).sum(1) > 0).mean()))
    assert check.demo_beats_random == 1.0
    assert check.translation_ratio == pytest.approx(2.0, rel=1e-5)
    assert check.translation_cosine == pytest.approx(1.0, abs=1e-5)


def test_a_flat_critic_and_a_reversing_policy_are_read_as_such(tmp_path, monkeypatch):
    trainer = _collected(tmp_path)
    agent, arrays = trainer.agent, first_demo_arrays(trainer)
    demo_a = torch.as_tensor(arrays["actions"])
    with torch.no_grad():  # Q(s, a) = 0.5 everywhere
        agent.critic.out.weight.zero_()
        agent.critic.out.bias.fill_(0.5)
    monkeypatch.setattr(agent, "act_batch", lambda obs, deterministic=False: -0.5 * demo_a)
    check = check_demo_actions(agent, arrays)
    for q in (check.q_demo, check.q_policy, check.q_reversed, check.q_random):
        assert q == pytest.approx(0.5, abs=1e-5)
    assert check.demo_beats_reversed == 0.0 and check.demo_beats_random == 0.0
    assert check.translation_ratio == pytest.approx(0.5, rel=1e-5)
    assert check.translation_cosine == pytest.approx(-1.0, abs=1e-5)


def test_autoserl_critic_reports_a_runs_checkpoint(tmp_path, kinematic_run):
    out = subprocess.run([str(BIN / "autoserl"), "critic", str(kinematic_run), "--json",
                          str(tmp_path / "critic.json")], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr
    assert "at step 300" in out.stdout and "discounted return" in out.stdout
    numbers = json.loads((tmp_path / "critic.json").read_text())
    assert numbers["start_states"] >= 1 and np.isfinite(numbers["start_q_mean"])
    assert "the demo's action beats its reverse" in out.stdout
    demo_check = numbers["demo_actions"]
    assert demo_check["states"] >= 1
    assert 0.0 <= demo_check["demo_beats_reversed"] <= 1.0
    assert demo_check["translation_ratio"] > 0.0
