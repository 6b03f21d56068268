"""The SAC learner: ensemble against a per-critic reference, targets, checkpoints, and a
point mass it must solve from a few demonstrations with sparse reward, every seed tried."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch.func import functional_call

import autoserl
from autoserl.demo import Demonstration
from autoserl.learner import (
    DemoBuffer,
    MixedSampler,
    ObsSpec,
    ReplayBuffer,
    SACAgent,
    SACConfig,
    metrics_to_floats,
    random_shift,
    to_batch,
)
from autoserl.learner.spec import flatten_obs

QUAT = np.array([1.0, 0.0, 0.0, 0.0])


@contextmanager
def torch_threads(n: int):
    """One intra-op thread: on a shared 2-CPU machine it is faster and far steadier."""
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


# --- a point mass keeping the observation and action contract --------------------------------


class PointMass:
    """A TCP point in 3-D: ``a[:3]·step`` moves it (rotation ``a[3:]`` does nothing); reward 1
    and termination inside the goal ball around the origin; truncation after ``horizon`` steps.
    Observations are DESIGN.md's absolute ``tcp_pose`` (xyz + a constant quaternion) and
    ``tcp_vel`` — a random policy almost never reaches the goal."""

    step_size, goal_radius, horizon = 0.05, 0.08, 25
    start, jitter = np.array([0.0, 0.0, 0.3]), 0.1

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)

    def reset(self) -> dict:
        self.p = self.start + self.rng.uniform(-self.jitter, self.jitter, 3)
        self.v = np.zeros(6)
        self.t = 0
        return self.obs()

    def obs(self) -> dict:
        return {"state": {"tcp_pose": np.concatenate([self.p, QUAT]), "tcp_vel": self.v.copy()}}

    def step(self, action):
        delta = self.step_size * np.clip(action, -1.0, 1.0)[:3]
        self.p = self.p + delta
        self.v = np.concatenate([delta / 0.1, np.zeros(3)])
        self.t += 1
        success = bool(np.linalg.norm(self.p) <= self.goal_radius)
        return self.obs(), float(success), success, (not success) and self.t >= self.horizon


def scripted_demo(seed: int) -> Demonstration:
    """A noisy straight-line demo (all six action dims carry teleoperator-like noise)."""
    env = PointMass(seed)
    obs = env.reset()
    poses, actions, observations = [], [], [obs]
    while True:
        a = np.clip(env.rng.normal(0.0, 0.3, 6) + np.r_[np.clip(-env.p / env.step_size * 0.7,
                                                                 -0.7, 0.7), 0, 0, 0], -1, 1)
        poses.append(np.concatenate([env.p, QUAT]))
        actions.append(a)
        obs, _, terminated, truncated = env.step(a)
        observations.append(obs)
        assert not truncated
        if terminated:
            break
    stacked = {"state": {k: np.stack([o["state"][k] for o in observations])
                         for k in observations[0]["state"]}}
    rewards = np.zeros(len(actions))
    rewards[-1] = 1.0
    return Demonstration(np.array(poses), np.array(actions), (0, 1), (0.05, 0.1), stacked, rewards)


def evaluate(agent: SACAgent, seed: int, episodes: int = 20) -> int:
    env, wins = PointMass(seed), 0
    for _ in range(episodes):
        obs = env.reset()
        while True:
            obs, _, terminated, truncated = env.step(agent.act(obs, deterministic=True))
            if terminated or truncated:
                break
        wins += terminated
    return wins


def train_point_mass(seed: int, budget: int, config: SACConfig, eval_every: int = 150
                     ) -> tuple[int | None, list[int]]:
    """Env steps until a 20/20 deterministic evaluation (``None`` if not within ``budget``)."""
    env = PointMass(seed)
    demos = [scripted_demo(1000 + 10 * seed + i) for i in range(3)]
    demo_buffer = DemoBuffer.from_demonstrations(demos, capacity=5000, seed=seed)
    replay = ReplayBuffer(5000, demo_buffer.obs_spec, 6, seed=seed)
    agent = SACAgent(demo_buffer.obs_spec, 6, config, seed=seed)
    agent.fit_state_normalizer(demo_buffer)
    sampler = MixedSampler(demo_buffer, replay, config.batch_size, config.demo_fraction)
    obs, curve = env.reset(), []
    for step in range(1, budget + 1):
        action = agent.act(obs)
        next_obs, reward, terminated, truncated = env.step(action)
        replay.add(obs, action, reward, next_obs, terminated, truncated)
        obs = env.reset() if terminated or truncated else next_obs
        if step >= 50:
            agent.train_step(sampler)
        if step % eval_every == 0:
            curve.append(evaluate(agent, 99 + seed))
            if curve[-1] == 20:
                return step, curve
    return None, curve


def test_random_policy_rarely_solves_the_point_mass():
    env, rng, wins = PointMass(0), np.random.default_rng(0), 0
    for _ in range(100):
        env.reset()
        while True:
            _, _, terminated, truncated = env.step(np.tanh(rng.normal(size=6)))
            if terminated or truncated:
                break
        wins += terminated
    assert wins <= 5


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_learner_solves_point_mass_from_three_demos(seed):
    """Default learner config (HIL-SERL: two critics, ratio 2, batch 256 half demo): a 20/20
    deterministic evaluation within 1,200 env steps (measured: 450–750) for every seed."""
    with torch_threads(1):
        solved_at, curve = train_point_mass(seed, budget=1200, config=SACConfig(device="cpu"))
    assert solved_at is not None, f"seed {seed} not solved in 1,200 steps; evaluations {curve}"


# --- the ensemble against a per-critic reference -----------------------------------------


def state_batch(n: int, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    return {"state": {"tcp_pose": torch.randn(n, 7, generator=g),
                      "tcp_vel": torch.randn(n, 6, generator=g),
                      "tcp_wrench": torch.randn(n, 6, generator=g),
                      "gripper": torch.rand(n, 1, generator=g)}}


SPEC = ObsSpec.from_observation({"state": {k: np.zeros(v.shape[1:]) for k, v in
                                           state_batch(1)["state"].items()}})


def reference_q(critic, obs, action, e: int) -> torch.Tensor:
    """Critic ``e`` computed on its own with plain ``F.linear``/``F.layer_norm``."""
    x = torch.cat([obs["state"][k] for k in sorted(obs["state"])], dim=-1)
    x = critic.normalizer(x)

    def dense(layer, h):
        return F.linear(h, layer.weight[e].T, layer.bias[e, 0])

    def norm(layer, h):
        return F.layer_norm(h, h.shape[-1:], layer.weight[e, 0], layer.bias[e, 0])

    h = torch.tanh(norm(critic.enc_norm, dense(critic.enc_linear, x)))
    h = torch.cat([h, action], dim=-1)
    for linear, ln in zip(critic.linears, critic.norms):
        h = torch.tanh(norm(ln, dense(linear, h)))
    return dense(critic.out, h).squeeze(-1)


@pytest.mark.parametrize("ensemble", [2, 10])
def test_ensemble_matches_per_critic_reference(ensemble):
    agent = SACAgent(SPEC, 6, SACConfig(critic_ensemble_size=ensemble, device="cpu", compile=False,
                                        hidden_dims=(64, 32)), seed=0)
    critic = agent.critic
    obs, action = state_batch(33), torch.rand(33, 6) * 2 - 1
    q = critic(obs, action)
    assert q.shape == (ensemble, 33)
    for e in range(ensemble):
        torch.testing.assert_close(q[e], reference_q(critic, obs, action, e), rtol=1e-5,
                                   atol=1e-5)
    members = torch.tensor([ensemble - 1, 0])
    torch.testing.assert_close(critic(obs, action, members), q[members], rtol=1e-5, atol=1e-5)
    # the members really differ (independent initialisation)
    assert (q[0] - q[1]).abs().max() > 1e-3


def test_one_pass_critic_and_actor_gradients_match_separate_passes():
    """``q_and_policy_q``: weight gradients from the critic loss only, the actor's Q-gradient
    reaching the policy actions only — exactly as two passes with detached weights."""
    agent = SACAgent(SPEC, 6, SACConfig(device="cpu", compile=False, hidden_dims=(32, 32)), seed=1)
    critic = agent.critic
    obs, data_a = state_batch(16, seed=1), torch.rand(16, 6) * 2 - 1
    policy_a = (torch.rand(16, 6) * 2 - 1).requires_grad_()
    target = torch.randn(16)
    params = list(critic.parameters())

    q, q_pi = critic.q_and_policy_q(critic.encode(obs), data_a, policy_a)
    got = torch.autograd.grad((q - target).square().mean() - q_pi.mean(), params + [policy_a])

    detached = {k: v.detach() for k, v in critic.named_parameters()}
    q_ref = critic(obs, data_a)
    q_pi_ref = functional_call(critic, detached, (obs, policy_a))
    want = torch.autograd.grad((q_ref - target).square().mean() - q_pi_ref.mean(),
                               params + [policy_a])
    torch.testing.assert_close(q, q_ref)
    torch.testing.assert_close(q_pi, q_pi_ref)
    for g, w in zip(got, want):
        torch.testing.assert_close(g, w, rtol=1e-5, atol=1e-6)


def test_network_input_is_independent_of_dict_key_order():
    agent = SACAgent(SPEC, 6, SACConfig(device="cpu", compile=False), seed=0)
    obs = {"state": {k: v.numpy()[0] for k, v in state_batch(1)["state"].items()}}
    shuffled = {"state": dict(reversed(list(obs["state"].items())))}
    np.testing.assert_array_equal(agent.act(obs, deterministic=True),
                                  agent.act(shuffled, deterministic=True))
    t, ts = agent.obs_to_tensors(obs), agent.obs_to_tensors(shuffled)
    a = torch.zeros(1, 6)
    torch.testing.assert_close(agent.critic(t, a), agent.critic(ts, a))


# --- targets, updates, checkpoints --------------------------------------------------------


def filled_replay(n: int = 64, seed: int = 0) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(256, SPEC, 6, seed=seed)
    for i in range(n):
        obs = {"state": {k: rng.normal(size=s) for k, s, _ in
                         [(p.split("/")[1], sh, d) for p, sh, d in SPEC.fields]}}
        nxt = {"state": {k: rng.normal(size=v.shape) for k, v in obs["state"].items()}}
        buf.add(obs, rng.uniform(-1, 1, 6), float(i % 7 == 0), nxt, i % 5 == 0, i % 3 == 0)
    return buf


def test_td_target_bootstraps_through_truncation_not_termination():
    agent = SACAgent(SPEC, 6, SACConfig(device="cpu", compile=False), seed=0)
    batch = to_batch(filled_replay().gather(np.arange(64)))
    state = agent.generator.get_state()
    target = agent.td_target(batch)
    agent.generator.set_state(state)  # replay the same a' ~ π(s')
    next_a, _ = agent.actor(batch.next_observations, generator=agent.generator)
    with torch.no_grad():
        next_q = agent.target_critic(batch.next_observations, next_a).amin(0)
    term, trunc = batch.terminated.bool(), batch.truncated.bool()
    torch.testing.assert_close(target[term], batch.rewards[term])
    torch.testing.assert_close(target[~term], batch.rewards[~term] + 0.97 * next_q[~term])
    assert bool((trunc & ~term).any())  # truncated rows exist and bootstrap


def test_update_returns_tensors_and_moves_targets_softly():
    agent = SACAgent(SPEC, 6, SACConfig(device="cpu", compile=False), seed=0)
    batch = filled_replay().sample(64)
    before = [p.detach().clone() for p in agent.target_critic.parameters()]
    online_before = [p.detach().clone() for p in agent.critic.parameters()]
    actor_before = [p.detach().clone() for p in agent.actor.parameters()]
    m = agent.update(batch, update_actor=False)
    assert set(m) == {"critic_loss", "q_mean", "target_q_mean"}
    assert all(isinstance(v, torch.Tensor) and v.dim() == 0 for v in m.values())
    for p, a in zip(agent.actor.parameters(), actor_before):
        assert torch.equal(p, a)  # a critic-only update leaves the actor alone
    for t, b, o in zip(agent.target_critic.parameters(), before, agent.critic.parameters()):
        torch.testing.assert_close(t, b + 0.005 * (o.detach() - b))
    assert any(not torch.equal(p, b) for p, b in zip(agent.critic.parameters(), online_before))
    m = agent.train_step(lambda: batch)
    assert agent.num_updates == 3
    floats = metrics_to_floats(m)
    assert {"actor_loss", "temperature", "entropy", "temperature_loss"} <= set(floats)
    assert all(np.isfinite(v) for v in floats.values())


def test_temperature_and_entropy_target_defaults():
    agent = SACAgent(SPEC, 6, SACConfig(device="cpu", compile=False), seed=0)
    assert agent.target_entropy == -3.0
    assert float(agent.temperature) == pytest.approx(0.01)


def test_serl_subsampled_target_uses_two_of_ten():
    agent = SACAgent(SPEC, 6, SACConfig.serl(device="cpu", compile=False), seed=0)
    assert agent.config.critic_actor_ratio == 4
    members = agent._target_members()
    assert members is not None and members.shape == (2,) and members.unique().numel() == 2
    m = agent.train_step(lambda: filled_replay().sample(32))
    assert agent.num_updates == 4 and np.isfinite(metrics_to_floats(m)["critic_loss"])


def test_state_dict_round_trip_continues_identically(tmp_path):
    cfg = SACConfig(device="cpu", compile=False, hidden_dims=(64, 64))
    buf = filled_replay()
    agent = SACAgent(SPEC, 6, cfg, seed=0)
    agent.fit_state_normalizer(buf)
    for _ in range(3):
        agent.train_step(lambda: buf.sample(32))
    torch.save(agent.state_dict(), tmp_path / "agent.pt")
    restored = SACAgent.from_state_dict(torch.load(tmp_path / "agent.pt", weights_only=False))
    batch = buf.sample(32)
    a, b = metrics_to_floats(agent.update(batch)), metrics_to_floats(restored.update(batch))
    assert a == b  # same weights, optimizer moments, temperature, generator → same update
    assert restored.num_updates == agent.num_updates
    obs = {"state": {k: v.numpy()[0] for k, v in state_batch(1)["state"].items()}}
    np.testing.assert_array_equal(agent.act(obs), restored.act(obs))
    other = SACAgent(ObsSpec.from_observation({"state": {"x": np.zeros(3)}}), 6, cfg)
    with pytest.raises(ValueError, match="observation layout"):
        other.load_state_dict(agent.state_dict())


def test_state_normalizer_uses_demo_statistics_with_a_floor():
    buf = filled_replay()
    first = f"state/{SPEC.state_keys[0]}"
    buf._obs[first][:buf.size, 0] = 0.7  # a dim the demo never moves (a constant quaternion)
    agent = SACAgent(SPEC, 6, SACConfig(device="cpu", compile=False), seed=0)
    mean, std = agent.fit_state_normalizer(buf)
    flat = np.concatenate([buf.stored_observations(f"state/{k}") for k in SPEC.state_keys], 1)
    np.testing.assert_allclose(mean.numpy(), flat.mean(0), rtol=1e-5, atol=1e-6)
    assert float(std[0]) == pytest.approx(0.01)  # the floor, not the dim's std of 0
    np.testing.assert_allclose(std[1:].numpy(), flat.std(0)[1:], rtol=1e-5)
    torch.testing.assert_close(agent.target_critic.normalizer.mean, mean)
    x = torch.as_tensor(flat[:4], dtype=torch.float32)
    torch.testing.assert_close(agent.critic.normalizer(x),
                               ((x - mean) / std).clamp(-agent.config.state_norm_clip,
                                                        agent.config.state_norm_clip))


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="critic_subsample_size"):
        SACConfig(critic_ensemble_size=2, critic_subsample_size=3)
    with pytest.raises(ValueError, match="discount"):
        SACConfig(discount=1.0)
    with pytest.raises(ValueError, match="unknown SACConfig fields"):
        SACConfig.from_dict({"batchsize": 3})
    assert SACConfig.from_dict(SACConfig.serl().to_dict()) == SACConfig.serl()


# --- images ----------------------------------------------------------------------------------


def test_random_shift_is_an_integer_crop_of_the_replicate_padded_image():
    g = torch.Generator().manual_seed(0)
    images = torch.randint(0, 255, (8, 16, 16, 3), dtype=torch.uint8, generator=g)
    assert torch.equal(random_shift(images, 0), images)
    shifted = random_shift(images, 4, generator=g)
    assert shifted.dtype == torch.uint8 and shifted.shape == images.shape
    padded = F.pad(images.permute(0, 3, 1, 2).float(), (4, 4, 4, 4), mode="replicate")
    for i in range(8):
        crops = [padded[i, :, dy:dy + 16, dx:dx + 16] for dy in range(9) for dx in range(9)]
        target = shifted[i].permute(2, 0, 1).float()
        assert any(torch.equal(c, target) for c in crops)


def test_image_agent_acts_and_updates():
    obs = {"state": {"tcp_pose": np.zeros(7), "gripper": np.zeros(1)},
           "images": {"wrist_1": np.zeros((32, 32, 3), np.uint8),
                      "wrist_2": np.zeros((32, 32, 3), np.uint8)}}
    spec = ObsSpec.from_observation(obs)
    cfg = SACConfig(device="cpu", compile=False, image_keys=("wrist_1", "wrist_2"), cnn_channels=8,
                    hidden_dims=(32, 32))
    agent = SACAgent(spec, 6, cfg, seed=0)
    buf = ReplayBuffer(64, spec, 6, seed=0)
    rng = np.random.default_rng(0)
    for _ in range(16):
        o = {"state": {k: rng.normal(size=v.shape) for k, v in obs["state"].items()},
             "images": {k: rng.integers(0, 255, v.shape, dtype=np.uint8)
                        for k, v in obs["images"].items()}}
        buf.add(o, rng.uniform(-1, 1, 6), 0.0, o, False)
    assert agent.act(o).shape == (6,)
    floats = metrics_to_floats(agent.train_step(lambda: buf.sample(8)))
    assert all(np.isfinite(v) for v in floats.values())
    assert flatten_obs(obs).keys() == {"images/wrist_1", "images/wrist_2", "state/gripper",
                                       "state/tcp_pose"}


def test_benchmark_script_runs():
    out = subprocess.run(
        [sys.executable, "-m", "autoserl.learner.bench", "--configs", "hil,baseline",
         "--updates", "3", "--repeats", "1", "--warmup", "1", "--threads", "1"],
        capture_output=True, text=True, timeout=300, check=True).stdout
    assert "full updates/s" in out and "baseline" in out


def test_policy_copy_acts_like_the_agent_and_follows_it():
    buf = filled_replay()
    agent = SACAgent(SPEC, 6, SACConfig(device="cpu", compile=False, hidden_dims=(32, 32)), seed=0)
    agent.fit_state_normalizer(buf)
    policy = agent.make_policy(seed=5)
    obs = {"state": {k: v.numpy()[0] for k, v in state_batch(1)["state"].items()}}
    np.testing.assert_array_equal(policy.act(obs, True), agent.act(obs, True))
    agent.train_step(lambda: buf.sample(32))
    assert not np.array_equal(policy.act(obs, True), agent.act(obs, True))
    policy.load_from(agent)
    np.testing.assert_array_equal(policy.act(obs, True), agent.act(obs, True))
    assert policy.act(obs).shape == (6,)


# --- torch.compile, the direct fused Adam step -------------------------------------------------


def test_compiled_update_matches_eager():
    """Same seed, same batches: the compiled update gives the eager one's losses and weights
    (to float rounding: inductor fuses and reorders, and its tanh is 2/(1+exp(−2x))−1)."""
    buf = filled_replay()
    batches = [buf.sample(64) for _ in range(6)]
    agents = {c: SACAgent(SPEC, 6, SACConfig(device="cpu", compile=c), seed=3)
              for c in (False, True)}
    for agent in agents.values():
        agent.fit_state_normalizer(buf)
    assert agents[True].compiled and not agents[False].compiled
    with torch_threads(1):
        for i, batch in enumerate(batches):
            got = {c: metrics_to_floats(a.update(batch, update_actor=i % 2 == 1))
                   for c, a in agents.items()}
            assert got[True].keys() == got[False].keys()
            for key in got[False]:
                assert got[True][key] == pytest.approx(got[False][key], rel=1e-4, abs=1e-5), key
    for net in ("critic", "target_critic", "actor"):
        for p, q in zip(getattr(agents[True], net).parameters(),
                        getattr(agents[False], net).parameters()):
            torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(agents[True].log_temperature, agents[False].log_temperature)


def test_compiled_state_dict_round_trip_continues_identically(tmp_path):
    buf = filled_replay()
    agent = SACAgent(SPEC, 6, SACConfig(device="cpu"), seed=0)  # compile is the default
    agent.fit_state_normalizer(buf)
    with torch_threads(1):
        for _ in range(2):
            agent.train_step(lambda: buf.sample(64))
        torch.save(agent.state_dict(), tmp_path / "agent.pt")
        restored = SACAgent.from_state_dict(torch.load(tmp_path / "agent.pt", weights_only=False))
        assert agent.compiled and restored.compiled and restored.config.compile
        batch = buf.sample(64)
        a, b = metrics_to_floats(agent.update(batch)), metrics_to_floats(restored.update(batch))
    assert a == b
    for p, q in zip(agent.critic.parameters(), restored.critic.parameters()):
        assert torch.equal(p, q)
    # an eager agent continues from the compiled agent's checkpoint
    eager = SACAgent.from_state_dict({**agent.state_dict(),
                                      "config": {**agent.config.to_dict(), "compile": False}})
    assert not eager.compiled and eager.num_updates == agent.num_updates


def test_compile_failure_falls_back_to_eager(monkeypatch):
    def broken_compile(fn, **kwargs):
        def call(*args):
            raise RuntimeError("simulated: inductor found no working C++ compiler")
        return call

    buf = filled_replay()
    batch = buf.sample(32)
    reference = SACAgent(SPEC, 6, SACConfig(device="cpu", compile=False), seed=0)
    monkeypatch.setattr(torch, "compile", broken_compile)
    agent = SACAgent(SPEC, 6, SACConfig(device="cpu", compile=True), seed=0)
    assert agent.compiled  # not known until the first update
    with pytest.warns(RuntimeWarning, match="continuing eagerly"):
        m = agent.update(batch)
    assert not agent.compiled
    assert metrics_to_floats(m) == metrics_to_floats(reference.update(batch))
    assert agent.num_updates == 1
    for p, q in zip(agent.critic.parameters(), reference.critic.parameters()):
        assert torch.equal(p, q)
    # an error that eager mode raises too is the caller's
    agent2 = SACAgent(SPEC, 6, SACConfig(device="cpu", compile=True), seed=0)
    bad = buf.sample(32)
    bad = bad._replace(actions=bad.actions[:, :3])
    with pytest.raises(RuntimeError):
        agent2.update(bad)
    assert agent2.compiled


def _miscompiling(kind: str):
    """A stand-in for an inductor that compiles without error and computes the wrong thing
    (NaN gradients, or a loss off by half), as torch 2.13 did under ``ATEN_CPU_CAPABILITY``."""
    def compile_(fn, **kwargs):
        def call(*args):
            loss, metrics = fn(*args)
            return loss * (float("nan") if kind == "nan" else 1.5), metrics
        return call
    return compile_


@pytest.mark.parametrize("kind", ["nan", "scaled"])
def test_miscompiled_update_is_caught_and_runs_eagerly(monkeypatch, kind):
    buf = filled_replay()
    batches = [buf.sample(32) for _ in range(4)]
    reference = SACAgent(SPEC, 6, SACConfig(device="cpu", compile=False), seed=0)
    monkeypatch.setattr(torch, "compile", _miscompiling(kind))
    agent = SACAgent(SPEC, 6, SACConfig(device="cpu", compile=True), seed=0)
    with pytest.warns(RuntimeWarning, match="compiled critic update disagrees with eager"):
        m = agent.update(batches[0], update_actor=False)
    assert not agent.compiled
    assert metrics_to_floats(m) == metrics_to_floats(reference.update(batches[0],
                                                                      update_actor=False))
    for batch in batches[1:]:
        assert metrics_to_floats(agent.update(batch)) == metrics_to_floats(reference.update(batch))
    for net in ("critic", "target_critic", "actor"):
        for p, q in zip(getattr(agent, net).parameters(), getattr(reference, net).parameters()):
            assert torch.equal(p, q)


def test_verifying_the_compiled_update_keeps_its_numbers():
    """The check against eager leaves the compiled run's numbers as they were: an agent that
    checks and one told both graphs are checked take bit-identical steps."""
    buf = filled_replay()
    batches = [buf.sample(64) for _ in range(4)]
    checked, unchecked = (SACAgent(SPEC, 6, SACConfig(device="cpu"), seed=5) for _ in "ab")
    unchecked._loss_fn.verified.update({"critic", "full"})
    with torch_threads(1):
        for i, batch in enumerate(batches):
            a = metrics_to_floats(checked.update(batch, update_actor=i % 2 == 1))
            b = metrics_to_floats(unchecked.update(batch, update_actor=i % 2 == 1))
            assert a == b
    assert checked.compiled and checked._loss_fn.verified == {"critic", "full"}
    for p, q in zip(checked.critic.parameters(), unchecked.critic.parameters()):
        assert torch.equal(p, q)


def test_compiled_update_is_finite_with_a_forced_cpu_capability(tmp_path):
    """The real case: with ``ATEN_CPU_CAPABILITY=avx2`` on an AVX-512 CPU, torch 2.13's compiled
    update returned NaN; the agent must end with finite weights equal to eager's (on a CPU
    without AVX-512 the setting is its native one and compiling is checked to agree)."""
    script = tmp_path / "forced_isa.py"
    script.write_text(textwrap.dedent("""
        import torch, warnings
        from autoserl.learner import MixedSampler, SACAgent, SACConfig
        from autoserl.learner.bench import random_buffers
        torch.set_num_threads(1)
        warnings.simplefilter("ignore")
        demo, replay = random_buffers()
        sample = MixedSampler(demo, replay, 64, 0.5)
        batches = [sample() for _ in range(4)]
        agents = [SACAgent(demo.obs_spec, 6, SACConfig(compile=c), seed=0) for c in (True, False)]
        for agent in agents:
            for i, batch in enumerate(batches):
                agent.update(batch, update_actor=i % 2 == 1)
        for net in ("actor", "critic"):
            for p, q in zip(getattr(agents[0], net).parameters(),
                            getattr(agents[1], net).parameters()):
                assert torch.isfinite(p).all(), net
                torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-5)
        mode = "compiled" if agents[0].compiled else "eager"
        print(mode, torch.backends.cpu.get_cpu_capability())
        """))
    # the subprocess imports the autoserl this test imported, not another install's
    root = str(Path(autoserl.__file__).resolve().parents[1])
    env = {**os.environ, "ATEN_CPU_CAPABILITY": "avx2",
           "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    run = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True,
                         timeout=500)
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.split()[-1] == "AVX2"


def test_direct_fused_adam_step_matches_optimizer_step(monkeypatch):
    """The update's direct ``torch._fused_adam_`` calls are ``Adam(fused=True).step()``,
    bit for bit, including the critic-only updates that leave the actor's moments alone."""
    import autoserl.learner.sac as sac

    buf = filled_replay()
    batches = [buf.sample(32) for _ in range(4)]
    agents = [SACAgent(SPEC, 6, SACConfig(device="cpu", compile=False), seed=0) for _ in "ab"]
    assert agents[0].optimizer.defaults["fused"]
    for i, batch in enumerate(batches):
        agents[0].update(batch, update_actor=i % 2 == 1)
        with monkeypatch.context() as m:
            m.setattr(sac, "_fused_adam_step", lambda opt: opt.step())
            agents[1].update(batch, update_actor=i % 2 == 1)
    for net in ("critic", "actor", "target_critic"):
        for p, q in zip(getattr(agents[0], net).parameters(),
                        getattr(agents[1], net).parameters()):
            assert torch.equal(p, q)
    sa, sb = (a.optimizer.state_dict()["state"] for a in agents)
    assert sa.keys() == sb.keys()
    for k in sa:
        for name in ("step", "exp_avg", "exp_avg_sq"):
            assert torch.equal(sa[k][name], sb[k][name]), (k, name)


def test_compiled_updates_run_in_a_learner_thread():
    """The trainer's async learner updates from a background thread (compiling there too)."""
    import threading

    buf = filled_replay()
    agent = SACAgent(SPEC, 6, SACConfig(device="cpu"), seed=0)
    policy = agent.make_policy(seed=1)
    out: dict = {}

    def learn():
        try:
            with torch_threads(1):
                for _ in range(3):
                    out["m"] = agent.train_step(lambda: buf.sample(64))
        except BaseException as exc:  # pragma: no cover - reported below
            out["error"] = exc

    thread = threading.Thread(target=learn)
    thread.start()
    obs = {"state": {k: v.numpy()[0] for k, v in state_batch(1)["state"].items()}}
    while thread.is_alive():
        assert policy.act(obs).shape == (6,)
        thread.join(timeout=0.05)
    assert "error" not in out, out.get("error")
    assert agent.compiled and agent.num_updates == 6
    assert all(np.isfinite(v) for v in metrics_to_floats(out["m"]).values())


def test_agents_of_different_layouts_each_stay_compiled():
    """A second agent whose observations lack a key of the first (a hand instead of a gripper,
    as when a suite worker moves from plug insertion to a UR5 task) compiles its own graph."""
    import warnings

    import gymnasium as gym

    def space(extra, n):
        def v(k):
            return gym.spaces.Box(-np.inf, np.inf, (k,), np.float64)
        return gym.spaces.Dict({"state": gym.spaces.Dict(
            {"tcp_pose": v(7), "tcp_vel": v(6), "tcp_wrench": v(6), extra: v(n)})})

    for extra, n in (("gripper", 1), ("hand", 6)):
        obs_space = space(extra, n)
        spec = ObsSpec.from_space(obs_space)
        agent = SACAgent(spec, 6, SACConfig(batch_size=16, hidden_dims=(32, 32)), seed=0)
        buffer = ReplayBuffer(64, spec, 6, seed=0)
        obs = {"state": {k: np.ones(s.shape) for k, s in obs_space["state"].spaces.items()}}
        for _ in range(20):
            buffer.add(obs, np.zeros(6, np.float32), 0.0, obs, False, False)
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)  # a fallback to eager warns
            agent.train_step(lambda b=buffer: b.sample(16))
        assert agent.compiled, extra
