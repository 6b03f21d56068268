"""Behaviour cloning: the SAC actor network regressed onto the demonstrations' actions.

The policy is the same network the RL methods act with (encoder, LayerNorm MLP, tanh head) and
the same state normalizer (fitted on the demonstrations), trained by mean squared error between
its deterministic action ``tanh(μ(s))`` and the demonstrated action — so the comparison with
AutoSERL isolates what RL and the interventions add, not a different architecture.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from autoserl import tasks
from autoserl.demo import Demonstration
from autoserl.evaluation import evaluate
from autoserl.learner import DemoBuffer, ReplayBuffer, SACAgent, SACConfig
from autoserl.learner.spec import ObsSpec
from benchmark.suite.experiments import RunSpec

__all__ = ["BCConfig", "fit_bc", "run_bc"]


@dataclass
class BCConfig:
    """Args:
        gradient_steps: Adam steps on the demonstration data (quick runs use fewer).
        batch_size: transitions per step, drawn with replacement.
        lr: Adam learning rate.
    """

    gradient_steps: int = 3000
    batch_size: int = 256
    lr: float = 3e-4


def fit_bc(agent: SACAgent, data: ReplayBuffer, config: BCConfig) -> list[float]:
    """Regress ``agent.actor`` onto the actions in ``data``; returns the loss every 100 steps."""
    optimizer = torch.optim.Adam(agent.actor.parameters(), lr=config.lr)
    losses = []
    for step in range(config.gradient_steps):
        batch = data.sample(config.batch_size)
        action, _ = agent.actor(batch.observations, deterministic=True)
        loss = torch.mean((action - batch.actions) ** 2)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if step % 100 == 0 or step == config.gradient_steps - 1:
            losses.append(float(loss.detach()))
    return losses


def make_agent(env, demos: Sequence[Demonstration], seed: int, sac: dict
               ) -> tuple[SACAgent, DemoBuffer]:
    spec = ObsSpec.from_space(env.observation_space)
    agent = SACAgent(spec, int(np.prod(env.action_space.shape)), SACConfig(**sac), seed=seed)
    data = DemoBuffer.from_demonstrations(list(demos), 200_000, obs_spec=spec,
                                          device=agent.device, seed=seed + 1)
    agent.fit_state_normalizer(data)
    return agent, data


def bc_config(spec: RunSpec) -> BCConfig:
    # The suite's quick mode trains RL for a few hundred steps; BC gets a proportionate budget.
    return BCConfig(gradient_steps=3000 if spec.steps >= 1000 else 200,
                    batch_size=int(spec.settings["sac"].get("batch_size", 256)))


def evaluate_agent(agent: SACAgent, env, spec: RunSpec, env_steps: int) -> list[dict]:
    episodes = int(spec.settings["train"]["eval_episodes"])
    # BC regresses tanh(μ) alone (its σ never trains), so it plays tanh(μ) whatever the
    # suite's eval_policy: a draw would add untrained noise
    result = evaluate(lambda obs: agent.act(obs, deterministic=True), env, episodes,
                      seed=spec.seed + 10_000)
    return [{"step": env_steps, "episode": 0, "successes": result.successes,
             "episodes": result.episodes, "success_rate": result.success_rate,
             "mean_length": float(np.mean(result.lengths))}]


def run_bc(spec: RunSpec, directory: Path, demo_files: Sequence[str] = ()) -> dict:
    env_options = spec.settings["env_options"]
    env = tasks.make_eval_env(spec.task, **env_options)  # BC only evaluates on it
    demos = ([Demonstration.load(p) for p in demo_files] if demo_files
             else tasks.record_demos(spec.task, spec.num_demos, spec.seed))
    agent, data = make_agent(env, demos, spec.seed, spec.settings["sac"])
    losses = fit_bc(agent, data, bc_config(spec))
    torch.save(agent.actor.state_dict(), directory / "bc_actor.pt")
    return {"env_steps": 0, "episodes": 0, "terminated_at_step": None,
            "evaluations": evaluate_agent(agent, env, spec, 0), "episode_curve": [],
            "bc_losses": losses, "trajectory": None,
            "demo_positions": demos[0].positions.tolist()}
