"""Learner throughput: SAC updates per second at batch 256 on state observations.

Run ``python -m autoserl.learner.bench`` (``--help`` for options). It measures, after a warm-up:

* ``full``: full updates (critic + actor + temperature + target) per second — the unit a plain
  SAC implementation calls "one update";
* ``critic``: critic-only updates per second;
* ``step``: learner steps per second, each ``critic_actor_ratio − 1`` critic-only updates plus
  one full update drawn from a :class:`MixedSampler` over a demo and a replay buffer (sampling
  included), with ``grad/s`` the critic gradient steps per second that makes;
* ``baseline``: the straightforward PyTorch SAC the issue compares against — two critic modules
  looped in Python, separate critic/actor/temperature optimizer steps (default Adam), a Python
  loop for the soft target update, ``.item()`` on the losses every update.

Each figure is repeated (``--repeats``) and quoted as best and median: the machines are shared,
so other load only ever slows a run down.

The defaults measure what the trainer runs: ``hil`` is ``SACConfig()`` as it stands (HIL-SERL's
two critics, ``torch.compile`` on, float32 matmuls) and the thread count is torch's default, as
the trainer leaves it (``TrainConfig.learner_threads = 0``). ``hil+eager`` is the same without
``torch.compile``; ``@medium`` allows bfloat16 matmuls (AMX), an opt-in.

Threads: ``--threads N`` calls ``torch.set_num_threads(N)`` (intra-op threads) before anything
runs; the default is torch's own (one per core). On a 2-CPU machine shared with an env process,
1 thread is the robust choice: an OpenMP thread that loses its core stalls every op.
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import time
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from autoserl.learner.buffers import Batch, MixedSampler, ReplayBuffer
from autoserl.learner.config import SACConfig
from autoserl.learner.networks import flatten_state
from autoserl.learner.sac import SACAgent, metrics_to_floats
from autoserl.learner.spec import ObsSpec

#: The Franka state observation of DESIGN.md.
STATE_OBS = {"state": {"tcp_pose": np.zeros(7), "tcp_vel": np.zeros(6),
                       "tcp_wrench": np.zeros(6), "gripper": np.zeros(1)}}
ACTION_DIM = 6


def random_buffers(n: int = 2000, seed: int = 0, device: str | torch.device = "cpu"
                   ) -> tuple[ReplayBuffer, ReplayBuffer]:
    """A demo-sized and a replay buffer filled with random state transitions."""
    spec = ObsSpec.from_observation(STATE_OBS)
    rng = np.random.default_rng(seed)
    bufs = []
    for size in (n // 4, n):
        buf = ReplayBuffer(size * 2, spec, ACTION_DIM, device=device, seed=seed)
        for _ in range(size):
            obs = {"state": {k: rng.normal(size=v.shape) for k, v in STATE_OBS["state"].items()}}
            nxt = {"state": {k: rng.normal(size=v.shape) for k, v in STATE_OBS["state"].items()}}
            buf.add(obs, rng.uniform(-1, 1, ACTION_DIM), float(rng.random() < 0.05), nxt,
                    bool(rng.random() < 0.05), bool(rng.random() < 0.01))
        bufs.append(buf)
    return bufs[0], bufs[1]


def _time(fn: Callable[[], object], n: int, repeats: int, warmup: int) -> list[float]:
    """Calls per second of ``fn`` over ``repeats`` runs of ``n`` calls (after ``warmup``, which
    also absorbs any compilation)."""
    for _ in range(max(warmup, 1)):
        fn()
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(n):
            out = fn()
        if isinstance(out, dict) and all(isinstance(v, torch.Tensor) for v in out.values()):
            metrics_to_floats(out)  # wait for any queued device work before stopping the clock
        rates.append(n / (time.perf_counter() - start))
    return rates


# --- the straightforward reference implementation ------------------------------------------


class _Encoder(nn.Module):
    def __init__(self, keys: tuple[str, ...], dim: int, width: int):
        super().__init__()
        self.keys = keys
        self.net = nn.Sequential(nn.Linear(dim, width), nn.LayerNorm(width), nn.Tanh())

    def forward(self, obs):
        return self.net(flatten_state(obs, self.keys))


def _mlp(n_in: int, hidden: tuple[int, ...], n_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(n_in, h), nn.LayerNorm(h), nn.Tanh()]
        n_in = h
    return nn.Sequential(*layers, nn.Linear(n_in, n_out))


class _QNet(nn.Module):
    def __init__(self, keys, dim, cfg: SACConfig):
        super().__init__()
        self.enc = _Encoder(keys, dim, cfg.encoder_width)
        self.mlp = _mlp(cfg.encoder_width + ACTION_DIM, cfg.hidden_dims, 1)

    def forward(self, obs, a):
        return self.mlp(torch.cat([self.enc(obs), a], -1)).squeeze(-1)


class _Actor(nn.Module):
    def __init__(self, keys, dim, cfg: SACConfig):
        super().__init__()
        self.enc = _Encoder(keys, dim, cfg.encoder_width)
        self.mlp = _mlp(cfg.encoder_width, cfg.hidden_dims, 2 * ACTION_DIM)

    def forward(self, obs):
        mean, log_std = self.mlp(self.enc(obs)).chunk(2, -1)
        std = log_std.clamp(-11.5, 1.6).exp()
        dist = torch.distributions.Normal(mean, std)
        u = dist.rsample()
        log_prob = (dist.log_prob(u) - 2 * (np.log(2) - u - F.softplus(-2 * u))).sum(-1)
        return torch.tanh(u), log_prob


class NaiveSAC:
    """Plain two-critic SAC as one would first write it (the comparison point only)."""

    def __init__(self, spec: ObsSpec, cfg: SACConfig):
        keys, dim = spec.state_keys, spec.state_dim
        self.cfg = cfg
        self.actor = _Actor(keys, dim, cfg)
        self.qfs = [_QNet(keys, dim, cfg) for _ in range(2)]
        self.targets = [copy.deepcopy(q) for q in self.qfs]
        self.q_opt = torch.optim.Adam([p for q in self.qfs for p in q.parameters()], cfg.critic_lr)
        self.a_opt = torch.optim.Adam(self.actor.parameters(), cfg.actor_lr)
        self.log_alpha = torch.tensor(np.log(cfg.init_temperature), requires_grad=True)
        self.t_opt = torch.optim.Adam([self.log_alpha], cfg.temperature_lr)

    def update(self, b: Batch) -> dict[str, float]:
        alpha = self.log_alpha.exp().item()
        with torch.no_grad():
            na, _ = self.actor(b.next_observations)
            nq = torch.min(*[t(b.next_observations, na) for t in self.targets])
            y = b.rewards + self.cfg.discount * (1 - b.terminated) * nq
        q_loss = sum(F.mse_loss(q(b.observations, b.actions), y) for q in self.qfs)
        self.q_opt.zero_grad()
        q_loss.backward()
        self.q_opt.step()
        a, logp = self.actor(b.observations)
        q_pi = torch.stack([q(b.observations, a) for q in self.qfs]).mean(0)
        a_loss = (alpha * logp - q_pi).mean()
        self.a_opt.zero_grad()
        a_loss.backward()
        self.a_opt.step()
        t_loss = self.log_alpha.exp() * (-logp.detach().mean() + 0.5 * ACTION_DIM)
        self.t_opt.zero_grad()
        t_loss.backward()
        self.t_opt.step()
        with torch.no_grad():
            for q, t in zip(self.qfs, self.targets):
                for p, tp in zip(q.parameters(), t.parameters()):
                    tp.data.mul_(1 - self.cfg.tau).add_(self.cfg.tau * p.data)
        return {"q_loss": q_loss.item(), "a_loss": a_loss.item(), "t_loss": t_loss.item()}


# --- the benchmark ---------------------------------------------------------------------------


def measure(name: str, demo: ReplayBuffer, replay: ReplayBuffer, batch_size: int = 256,
            updates: int = 200, repeats: int = 5, warmup: int = 30, device: str = "auto"
            ) -> dict[str, list[float]]:
    """Rates of one named config (``hil``, ``serl`` or ``baseline``, optionally ``+compile`` or
    ``+eager`` and ``@medium``/``@high``) on batches drawn half from ``demo`` and half from
    ``replay``."""
    base, precision, compiled = _parse(name)
    make = SACConfig.serl if base == "serl" else SACConfig
    options: dict = {} if compiled is None else {"compile": compiled}
    cfg = make(batch_size=batch_size, device=device, matmul_precision=precision, **options)
    torch.set_float32_matmul_precision(precision)
    sampler = MixedSampler(demo, replay, batch_size, cfg.demo_fraction,
                           device=cfg.resolved_device())
    batch = sampler()
    if base == "baseline":
        naive = NaiveSAC(demo.obs_spec, cfg)
        return {"full": _time(lambda: naive.update(batch), updates, repeats, warmup)}
    agent = SACAgent(demo.obs_spec, ACTION_DIM, cfg, seed=0)
    res = {
        "full": _time(lambda: agent.update(batch), updates, repeats, warmup),
        "critic": _time(lambda: agent.update(batch, update_actor=False), updates, repeats,
                        warmup),
        "step": _time(lambda: agent.train_step(sampler), max(1, updates // 2), repeats,
                      warmup // 2),
    }
    res["grad"] = [r * cfg.critic_actor_ratio for r in res["step"]]
    res["compiled"] = [float(agent.compiled)]  # whether compiling worked (else eager fallback)
    return res


def run(configs: list[str], batch_size: int = 256, updates: int = 200, repeats: int = 5,
        warmup: int = 30, device: str = "auto") -> dict[str, dict[str, list[float]]]:
    """Measure each named config (see :func:`measure`) on the same random buffers."""
    demo, replay = random_buffers()
    return {name: measure(name, demo, replay, batch_size, updates, repeats, warmup, device)
            for name in configs}


def _parse(name: str) -> tuple[str, str, bool | None]:
    """``"hil+compile@medium"`` → ``("hil", "medium", True)``; ``+eager`` → ``False``; no flag
    → ``None`` (``SACConfig``'s default)."""
    head, _, precision = name.partition("@")
    base, _, flag = head.partition("+")
    if flag not in ("", "compile", "eager"):
        raise ValueError(f"unknown option {flag!r} in {name!r} (+compile or +eager)")
    return base, precision or "highest", {"": None, "compile": True, "eager": False}[flag]


def _fmt(rates: list[float]) -> str:
    return f"best {max(rates):7.1f}  median {statistics.median(rates):7.1f}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--configs", default="hil,baseline",
                        help="comma-separated: hil (ensemble 2, SACConfig() as the trainer uses "
                             "it), serl (10 critics, subsample 2), baseline (straightforward "
                             "two-critic SAC); append +compile or +eager to force "
                             "torch.compile on or off (default: SACConfig's, on), and @medium "
                             "or @high for that float32 matmul precision (default @highest), "
                             "e.g. hil+eager,hil@medium")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--updates", type=int, default=200, help="updates per timed repeat")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=30)
    parser.add_argument("--threads", type=int, default=None,
                        help="torch.set_num_threads(N) before running (default: torch's choice)")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--json", default=None, help="also write the raw rates to this file")
    args = parser.parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    device = SACConfig(device=args.device).resolved_device()
    print(f"torch {torch.__version__}, device {device}, intra-op threads "
          f"{torch.get_num_threads()}, batch {args.batch_size}, state obs "
          f"({ObsSpec.from_observation(STATE_OBS).state_dim} dims), {args.updates} updates x "
          f"{args.repeats} repeats")
    results = run(args.configs.split(","), args.batch_size, args.updates, args.repeats,
                  args.warmup, args.device)
    labels = {"full": "full updates/s", "critic": "critic-only updates/s",
              "step": "learner steps/s (with sampling)", "grad": "  = critic grad steps/s"}
    for name, res in results.items():
        base, precision, _ = _parse(name)
        title = {"hil": "ensemble 2 (HIL-SERL, ratio 2)", "serl": "ensemble 10, subsample 2 "
                 "(SERL, ratio 4)", "baseline": "baseline: plain two-critic SAC"}.get(base, base)
        title += f" [{name}], float32 matmul precision {precision}"
        if base != "baseline":
            title += ", torch.compile" if res["compiled"][0] else ", eager"
        print(f"\n{title}")
        for key, rates in res.items():
            if key == "compiled":
                continue
            print(f"  {labels[key]:<34} {_fmt(rates)}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"threads": torch.get_num_threads(), "device": str(device),
                       "results": results}, fh, indent=1)


if __name__ == "__main__":
    main()
