"""One-shot imitation in the spirit of MILES (Papagiannis & Johns, 2024): from one
demonstration, collect **return-to-demo** data by itself — go to a demo pose, get perturbed by up
to ±4 cm / ±4°, come back under a closed-loop controller — then behaviour-clone the demonstration
together with the returns. Every env step of the collection counts against the run's budget.

A simplification of the original, stated so the comparison is read right: the original replays
the rest of the demonstration open loop once back on it; here one closed-loop policy does both
(the same network and evaluation as :mod:`benchmark.baselines.bc`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from autoserl import tasks
from autoserl.intervention.moves import Move
from autoserl.pose import ActionScale, quat_from_rotvec, quat_multiply, slerp_path
from benchmark.baselines.bc import bc_config, evaluate_agent, fit_bc, make_agent
from benchmark.suite.experiments import RunSpec

__all__ = ["collect_returns", "run_miles"]

PERTURBATION = (0.04, np.radians(4.0))  # m, rad


def _move(env, obs, goal, scale: ActionScale, budget: int, record: list | None):
    """Closed-loop move to ``goal``; returns (obs, steps, episode_over)."""
    start = np.asarray(obs["state"]["tcp_pose"], dtype=np.float64)
    d = np.linalg.norm(goal[:3] - start[:3]) / scale.translation
    n = max(1, int(np.ceil(d)))
    move = Move(slerp_path(start, goal, n), scale, 0.002, 0.0005, 0.005)
    steps = 0
    while steps < budget:
        action = move.next_action(np.asarray(obs["state"]["tcp_pose"], dtype=np.float64))
        if action is None:
            break
        next_obs, reward, terminated, truncated, _ = env.step(action)
        steps += 1
        if record is not None:
            record.append((obs, action, reward, next_obs, terminated, truncated))
        obs = next_obs
        if terminated or truncated:
            return obs, steps, True
    return obs, steps, False


def collect_returns(env, demo, budget: int, seed: int) -> list[tuple]:
    """Return-to-demo transitions from ``budget`` env steps of self-supervised collection."""
    rng = np.random.default_rng(seed)
    scale = ActionScale.of(demo.action_scale)
    poses = demo.tcp_poses
    data: list[tuple] = []
    used, episode = 0, 0
    while used < budget:
        obs, _ = env.reset(seed=seed + 7919 * episode)
        episode += 1
        target = poses[int(rng.integers(0, len(poses) - 1))]
        obs, n, over = _move(env, obs, target, scale, budget - used, None)
        used += n
        if over or used >= budget:
            continue
        away = target.copy()
        away[:3] += rng.uniform(-PERTURBATION[0], PERTURBATION[0], 3)
        away[3:] = quat_multiply(quat_from_rotvec(rng.uniform(-PERTURBATION[1],
                                                              PERTURBATION[1], 3)), away[3:])
        obs, n, over = _move(env, obs, away, scale, budget - used, None)
        used += n
        if over or used >= budget:
            continue
        obs, n, over = _move(env, obs, target, scale, budget - used, data)
        used += n
    return data


def run_miles(spec: RunSpec, directory: Path) -> dict:
    env = tasks.make_env(spec.task, **spec.settings["env_options"])
    demos = tasks.record_demos(spec.task, 1, spec.seed)
    agent, data = make_agent(env, demos, spec.seed, spec.settings["sac"])
    returns = collect_returns(env, demos[0], spec.steps, spec.seed)
    for transition in returns:
        data.add(*transition)
    losses = fit_bc(agent, data, bc_config(spec))
    torch.save(agent.actor.state_dict(), directory / "miles_actor.pt")
    eval_env = tasks.make_eval_env(spec.task, **spec.settings["env_options"])
    return {"env_steps": spec.steps, "episodes": 0, "terminated_at_step": None,
            "return_transitions": len(returns),
            "evaluations": evaluate_agent(agent, eval_env, spec, spec.steps),
            "episode_curve": [],
            "bc_losses": losses, "trajectory": None,
            "demo_positions": demos[0].positions.tolist()}
