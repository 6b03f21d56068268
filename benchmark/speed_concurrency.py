"""Can the env and the learner work at once in one process? Rates alone and side by side.

Run: ``python -m benchmark.speed_concurrency [--task plug_insertion] [--seconds 20]``. Times,
for ``--seconds`` each:

* ``env``: env steps per second, the actor choosing each action (as the trainer's loop does);
* ``learner``: learner steps per second (``critic_actor_ratio`` SAC updates each, batch 256,
  half demo, half replay), at ``--threads`` torch threads;
* ``together``: both in two threads of one process, as ``--async-learner`` runs them (with its
  interpreter switch interval, ``LEARNER_SWITCH_INTERVAL``).

If the two overlapped, ``together`` would keep both rates; the fraction of each rate it keeps
says how much they serialize. The synchronous loop's rate is ``1 / (1/env + 1/learner)`` env
steps per second at one learner step per env step.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time

import numpy as np
import torch

from autoserl import tasks
from autoserl.actor_learner import LEARNER_SWITCH_INTERVAL
from autoserl.learner import MixedSampler, SACConfig
from autoserl.trainer import Trainer


def env_rate(trainer: Trainer, seconds: float, out: dict) -> None:
    env, agent = trainer.env, trainer.agent
    obs, _ = env.reset(seed=0)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        obs, _, terminated, truncated, _ = env.step(agent.act(obs))
        n += 1
        if terminated or truncated:
            obs, _ = env.reset(seed=n)
    out["env"] = n / (time.perf_counter() - t0)


def learner_rate(trainer: Trainer, sampler: MixedSampler, seconds: float, out: dict) -> None:
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        trainer.agent.train_step(sampler.sample)
        n += 1
    out["learner"] = n / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="plug_insertion")
    parser.add_argument("--seconds", type=float, default=20.0, help="length of each timing")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (the learner's)")
    parser.add_argument("--fill", type=int, default=600, help="replay transitions to collect first")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    demos = tasks.record_demos(args.task, 1, 40, obs_mode="state")
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = Trainer(tasks.make_env(args.task, obs_mode="state"), demos, run_dir,
                          interventions=None, sac=SACConfig())
        obs, _ = trainer.env.reset(seed=0)
        for i in range(args.fill):  # small random moves: a replay half to sample from
            action = np.random.default_rng(i).uniform(-0.2, 0.2, 6).astype(np.float32)
            next_obs, reward, terminated, truncated, _ = trainer.env.step(action)
            trainer.replay_buffer.add(obs, action, reward, next_obs, terminated, truncated)
            obs = next_obs if not (terminated or truncated) else trainer.env.reset(seed=i)[0]
        sampler = MixedSampler(trainer.demo_buffer, trainer.replay_buffer, 256, 0.5)
        for _ in range(3):  # compile and warm up
            trainer.agent.train_step(sampler.sample)
        alone: dict = {}
        env_rate(trainer, args.seconds, alone)
        learner_rate(trainer, sampler, args.seconds, alone)
        previous = sys.getswitchinterval()
        sys.setswitchinterval(min(previous, LEARNER_SWITCH_INTERVAL))  # as the learner thread does
        together: dict = {}
        threads = [threading.Thread(target=env_rate, args=(trainer, args.seconds, together)),
                   threading.Thread(target=learner_rate,
                                    args=(trainer, sampler, args.seconds, together))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        sys.setswitchinterval(previous)
    sync = 1.0 / (1.0 / alone["env"] + 1.0 / alone["learner"])
    print(f"{args.task}, torch threads {args.threads}, {args.seconds:.0f} s each")
    print(f"  alone:    env {alone['env']:6.1f} steps/s   learner {alone['learner']:6.1f} steps/s")
    print(f"  together: env {together['env']:6.1f} steps/s   learner "
          f"{together['learner']:6.1f} steps/s  (two threads, one process)")
    print(f"  kept:     env {together['env'] / alone['env']:.0%}   learner "
          f"{together['learner'] / alone['learner']:.0%}")
    print(f"  taking turns at 1 learner step per env step: {sync:.1f} env steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
