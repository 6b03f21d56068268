"""The SAC agent in the style of SERL/RLPD: batched critic ensemble, automatic temperature.

One **full update** computes, on one batch and the same parameters (as SERL does):

* critic loss ``mean_e (Q_e(s, a) − y)²``, target
  ``y = r + γ·(1 − terminated)·min_{e∈K} Q̄_e(s', a')``, ``a' ~ π(s')``, ``Q̄`` the target
  ensemble and ``K`` all critics or a random subsample (SERL's 2 of 10);
* actor loss ``mean(α·log π(ã|s) − mean_e Q_e(s, ã))``, ``ã ~ π(s)`` (critic weights held);
* temperature loss ``α·(−mean log π(ã|s) − H_target)``;

then one backward pass, one fused Adam step over all three parameter groups (the
``torch._fused_adam_`` kernel called directly, without ``Optimizer.step``'s per-parameter Python
bookkeeping — the same arithmetic, the optimizer's own state), and a fused soft update of the
target critic (``torch._foreach_lerp_``). A **critic-only update** skips the actor and
temperature. :meth:`SACAgent.train_step` does ``critic_actor_ratio − 1`` critic-only updates and
one full one. With ``config.compile`` the loss computation (forward and backward) runs through
``torch.compile``; all randomness is drawn outside it from the agent's generator. If compiling
fails (no C++ compiler, no Triton, an unsupported torch), or the first compiled update of each
kind disagrees with the same update run eagerly, the agent warns once and continues eagerly
with the same numbers.

Updates return their metrics as 0-d tensors, never calling ``.item()``: convert them only when
logging (:func:`metrics_to_floats`, one host sync for all of them).
"""

from __future__ import annotations

import copy
import json
import logging
import threading
import types
import warnings
from typing import Any, Callable, Mapping

import numpy as np
import torch
from torch import Tensor, nn

from autoserl.learner.buffers import Batch, ReplayBuffer
from autoserl.learner.config import SACConfig
from autoserl.learner.networks import EnsembleCritic, TanhGaussianActor, random_shift
from autoserl.learner.spec import IMAGES, ObsSpec, flatten_obs, unflatten_obs

CHECKPOINT_VERSION = 1
log = logging.getLogger(__name__)


def metrics_to_floats(metrics: Mapping[str, Tensor]) -> dict[str, float]:
    """Update metrics (0-d tensors) → Python floats, with one device-to-host transfer."""
    if not metrics:
        return {}
    values = torch.stack([v.detach().float().reshape(()) for v in metrics.values()]).tolist()
    return dict(zip(metrics.keys(), values))


def obs_to_tensors(obs: Mapping[str, Any], spec: ObsSpec, device: torch.device | str = "cpu",
                   batched: bool = False) -> dict[str, Any]:
    """A numpy observation (unbatched unless ``batched``) → nested dict of ``device`` tensors in
    the storage dtypes the networks read (float32, uint8 images), fields as in ``spec``."""
    flat = flatten_obs(obs)
    out = {}
    for path, shape, dtype in spec.fields:
        try:
            value = flat[path]
        except KeyError:
            raise KeyError(f"observation lacks {path!r}; the networks were built for "
                           f"{list(spec.paths)}") from None
        t = torch.as_tensor(np.asarray(value, dtype=dtype), device=device)
        out[path] = t if batched else t.reshape(1, *shape)
    return unflatten_obs(out)


def _adam(groups: list[dict[str, Any]], device: torch.device) -> torch.optim.Adam:
    """Adam over several parameter groups, fused where this torch supports it (CPU and CUDA in
    torch >= 2.4), else the multi-tensor ``foreach`` implementation."""
    try:
        return torch.optim.Adam(groups, fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.Adam(groups, foreach=device.type == "cuda")


def _fused_adam_step(optimizer: torch.optim.Optimizer) -> None:
    """``optimizer.step()`` for a fused, plain Adam, with less host work: one
    ``torch._fused_adam_`` call per parameter group on the optimizer's own state (parameters
    without a gradient are skipped, as ``Adam.step`` skips them). The same kernel and arithmetic
    as ``Adam(fused=True).step()``; it saves ~0.4 ms of Python per update on a 2-CPU machine.
    Falls back to ``optimizer.step()`` for anything else (another optimizer or option, state not
    created yet, step hooks)."""
    defaults = optimizer.defaults
    if (type(optimizer) is not torch.optim.Adam or not defaults.get("fused")
            or optimizer._optimizer_step_pre_hooks or optimizer._optimizer_step_post_hooks
            or not hasattr(torch, "_fused_adam_")):
        optimizer.step()
        return
    work = []
    state = optimizer.state
    for group in optimizer.param_groups:
        if (group["amsgrad"] or group["maximize"] or group["differentiable"]
                or group["capturable"] or group.get("decoupled_weight_decay")):
            optimizer.step()
            return
        params = [p for p in group["params"] if p.grad is not None]
        if not params:
            continue
        states = [state.get(p) for p in params]
        if not all(states):  # first step: let Adam create its state
            optimizer.step()
            return
        work.append((group, params, states))
    with torch.no_grad():
        for group, params, states in work:
            steps = [st["step"] for st in states]
            torch._foreach_add_(steps, 1)
            beta1, beta2 = group["betas"]
            torch._fused_adam_(
                params, [p.grad for p in params], [st["exp_avg"] for st in states],
                [st["exp_avg_sq"] for st in states], [], steps, amsgrad=False, lr=group["lr"],
                beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"], eps=group["eps"],
                maximize=False)


def _compile_options(device: torch.device) -> dict[str, Any]:
    """Inductor options for the update, on CPU:

    * ``tanh`` as ``2 / (1 + exp(−2x)) − 1``: inductor's vectorised ``tanh`` (SLEEF) is ~4×
      slower than that form on these Xeons, and the networks are chains of LayerNorm → tanh
      (error ~1e-7 absolute);
    * ``cpp_wrapper``: the compiled graph calls its ~30 kernels and matmuls from C++ instead of
      a Python wrapper (~0.5–1 ms less host work per update; longer first compile)."""
    if device.type != "cpu":
        return {}
    return {"cpp.use_decompose_tanh": True, "cpp_wrapper": True}


_LOSS_CODE: dict[str, types.CodeType] = {}


def _per_layout(method: Callable[..., Any], layout: str) -> Callable[..., Any]:
    """``method`` bound to its own copy of the function's code object for each observation
    layout and config. Dynamo caches compiled graphs per code object: agents of one layout share
    theirs, and an agent of another layout compiles its own instead of recompiling the shared
    one (torch 2.13's recompile-reason check then evaluates the old graph's guards on the new
    inputs and raises ``KeyError`` for an observation key the new layout lacks)."""
    func = method.__func__
    code = _LOSS_CODE.setdefault(layout, func.__code__.replace())
    own = types.FunctionType(code, func.__globals__, func.__name__, func.__defaults__,
                             func.__closure__)
    return types.MethodType(own, method.__self__)


class _LossFn:
    """The update's loss function, through ``torch.compile`` when asked, else eager.

    Compilation happens on the first calls (forward, then backward); if it fails the same
    inputs are recomputed eagerly — the loss is a pure function of them — and a warning says
    so; from then on this agent runs eagerly. An error that eager mode raises too is the
    caller's and propagates.

    The first compiled call of each kind (``"critic"``, ``"full"``) is also checked against
    eager on the same inputs: metrics and gradients must be finite where eager's are and agree
    to ``VERIFY_RTOL`` (float rounding differs by ~1e-6). A compiled graph that disagrees is
    dropped the same way, with the eager numbers used for that update. Inductor can miscompile
    silently: torch 2.13 on an AVX-512 CPU with ``ATEN_CPU_CAPABILITY=avx2`` returned NaN from
    the first update, which surfaced 100 env steps later as a non-finite action."""

    VERIFY_RTOL = 1e-2

    def __init__(self, fn: Callable[..., Any], compile: bool, device: torch.device):
        self.eager = fn
        self.compiled: Callable[..., Any] | None = None
        self.error: BaseException | None = None
        self.verified: set[str] = set()
        if compile:
            try:
                self.compiled = torch.compile(fn, dynamic=False,
                                              options=_compile_options(device))
            except Exception as exc:  # torch.compile itself unavailable
                self._give_up(exc)

    @property
    def is_compiled(self) -> bool:
        return self.compiled is not None

    def _give_up(self, exc: BaseException) -> None:
        self.compiled, self.error = None, exc
        msg = (f"torch.compile of the SAC update failed ({type(exc).__name__}: "
               f"{str(exc).strip().splitlines()[0] if str(exc).strip() else ''}); "
               "continuing eagerly (same results, slower)")
        log.warning(msg)
        warnings.warn(msg, RuntimeWarning, stacklevel=3)

    def backward(self, optimizer: torch.optim.Optimizer, *args: Any, kind: str = "full"
                 ) -> dict[str, Tensor]:
        """Loss of ``args``, its gradients in the parameters' ``.grad`` (zeroed first); returns
        the metrics. ``kind`` names the graph (one per distinct set of inputs) for the check
        against eager."""
        if self.compiled is not None:
            try:
                loss, metrics = self.compiled(*args)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
            except Exception as exc:
                optimizer.zero_grad(set_to_none=True)
                loss, metrics = self.eager(*args)  # raises if the error is not the compiler's
                self._give_up(exc)
                loss.backward()
                return metrics
            if kind in self.verified:
                return metrics
            return self._verify(optimizer, args, kind, metrics)
        loss, metrics = self.eager(*args)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        return metrics

    def _verify(self, optimizer: torch.optim.Optimizer, args: tuple[Any, ...], kind: str,
                metrics: dict[str, Tensor]) -> dict[str, Tensor]:
        """Recompute the compiled call eagerly; keep the compiled gradients if the two agree,
        else give up compiling and keep eager's."""
        params = [p for group in optimizer.param_groups for p in group["params"]]
        grads = [p.grad for p in params]
        optimizer.zero_grad(set_to_none=True)
        loss, eager_metrics = self.eager(*args)
        loss.backward()
        problem = _disagreement(metrics, eager_metrics, grads, [p.grad for p in params],
                                self.VERIFY_RTOL)
        if problem is not None:
            self._give_up(RuntimeError(f"the compiled {kind} update disagrees with eager: "
                                       f"{problem}"))
            return eager_metrics
        for p, g in zip(params, grads):
            p.grad = g
        self.verified.add(kind)
        return metrics


def _disagreement(metrics: Mapping[str, Tensor], eager_metrics: Mapping[str, Tensor],
                  grads: list[Tensor | None], eager_grads: list[Tensor | None], rtol: float
                  ) -> str | None:
    """Why the compiled results differ from eager's beyond ``rtol`` (None if they agree):
    each metric, and the gradient as one vector (relative to its norm, since single entries
    near zero differ relatively by more than the rounding)."""
    if metrics.keys() != eager_metrics.keys():
        return f"metrics {sorted(metrics)} vs {sorted(eager_metrics)}"
    got_metrics, want_metrics = metrics_to_floats(metrics), metrics_to_floats(eager_metrics)
    for key, got in got_metrics.items():
        want = want_metrics[key]
        if not np.isfinite(got) and np.isfinite(want) or abs(got - want) > rtol * abs(want) + 1e-6:
            return f"{key} {got:.6g} vs {want:.6g}"
    if [g is None for g in grads] != [g is None for g in eager_grads]:
        return "different parameters received gradients"
    pairs = [(g.flatten(), e.flatten()) for g, e in zip(grads, eager_grads) if e is not None]
    if not pairs:
        return None
    got = torch.cat([g for g, _ in pairs]).double()
    want = torch.cat([e for _, e in pairs]).double()
    if not torch.isfinite(got).all() and torch.isfinite(want).all():
        return "non-finite gradients"
    error, scale = float((got - want).norm()), float(want.norm())
    if error > rtol * scale + 1e-8:
        return f"gradient differs by {error / max(scale, 1e-12):.3g} of its norm"
    return None


class SACAgent:
    """SAC with a batched critic ensemble over dict observations.

    Args:
        obs_spec: the observation layout (``ObsSpec.from_space(env.observation_space)``).
        action_dim: size of the action in ``[-1, 1]`` (6 for the DESIGN.md delta pose).
        config: hyperparameters (:class:`SACConfig`, defaults from the paper and HIL-SERL).
        seed: seeds the network initialisation and the agent's own sampling generator.
    """

    def __init__(self, obs_spec: ObsSpec, action_dim: int, config: SACConfig | None = None,
                 seed: int | None = None):
        self.config = config = config or SACConfig()
        self.obs_spec = obs_spec
        self.action_dim = int(action_dim)
        self.device = config.resolved_device()
        if config.num_threads is not None:
            torch.set_num_threads(config.num_threads)
        torch.set_float32_matmul_precision(config.matmul_precision)
        for key in config.image_keys:
            obs_spec.image_shape(key)  # raises with the fields listed if a camera is missing
        init_seed = int(np.random.SeedSequence(seed).generate_state(1)[0])
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(init_seed)
            self.actor = TanhGaussianActor(obs_spec, self.action_dim, config).to(self.device)
            self.critic = EnsembleCritic(obs_spec, self.action_dim, config).to(self.device)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_temperature = nn.Parameter(
            torch.tensor(float(np.log(config.init_temperature)), device=self.device))
        self.target_entropy = config.resolved_target_entropy(self.action_dim)
        self.optimizer = _adam([
            {"params": list(self.critic.parameters()), "lr": config.critic_lr, "name": "critic"},
            {"params": list(self.actor.parameters()), "lr": config.actor_lr, "name": "actor"},
            {"params": [self.log_temperature], "lr": config.temperature_lr,
             "name": "temperature"},
        ], self.device)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(init_seed + 1)
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.target_critic.parameters())
        self.num_updates = 0
        """Gradient steps taken (critic-only and full)."""
        layout = json.dumps([obs_spec.to_dict(), self.action_dim, config.to_dict()],
                            sort_keys=True, default=str)
        self._loss_fn = _LossFn(_per_layout(self._losses, layout), config.compile, self.device)

    @property
    def compiled(self) -> bool:
        """Whether updates run through ``torch.compile`` (``config.compile`` and it worked)."""
        return self._loss_fn.is_compiled

    # --- construction helpers ----------------------------------------------------------------

    @classmethod
    def from_env(cls, env: Any, config: SACConfig | None = None, seed: int | None = None
                 ) -> "SACAgent":
        """An agent for a gymnasium env's Dict observation space and Box action space."""
        return cls(ObsSpec.from_space(env.observation_space), int(np.prod(env.action_space.shape)),
                   config, seed)

    @property
    def temperature(self) -> Tensor:
        """α, detached (0-d tensor)."""
        return self.log_temperature.detach().exp()

    def fit_state_normalizer(self, buffer: "ReplayBuffer") -> tuple[Tensor, Tensor]:
        """Standardize the flat state (sorted keys) with the mean and std of ``buffer``'s
        observations — typically the demo buffer, once, before training. Dims whose std is below
        ``config.state_norm_min_std`` use that floor; results are clipped to
        ``±config.state_norm_clip``. Saved in :meth:`state_dict`. Returns ``(mean, std)``.

        Absolute base-frame poses vary by millimetres around a large offset, and a constant
        quaternion would dominate the proprio encoder's input without this."""
        flat = np.concatenate([
            buffer.stored_observations(f"state/{k}").reshape(buffer.size, -1)
            for k in self.obs_spec.state_keys], axis=1).astype(np.float64)
        mean = torch.as_tensor(flat.mean(axis=0), dtype=torch.float32, device=self.device)
        std = torch.as_tensor(np.maximum(flat.std(axis=0), self.config.state_norm_min_std),
                              dtype=torch.float32, device=self.device)
        for net in (self.actor.encoder, self.critic, self.target_critic):
            net.normalizer.set(mean, std, self.config.state_norm_clip)
        return mean, std

    # --- acting ------------------------------------------------------------------------------

    def obs_to_tensors(self, obs: Mapping[str, Any], batched: bool = False) -> dict[str, Any]:
        """See :func:`obs_to_tensors` (on this agent's layout and device)."""
        return obs_to_tensors(obs, self.obs_spec, self.device, batched)

    @torch.no_grad()
    def act(self, obs: Mapping[str, Any], deterministic: bool = False,
            generator: torch.Generator | None = None) -> np.ndarray:
        """The policy's action for one unbatched numpy observation: ``(A,)`` float32 in
        ``[-1, 1]``; sampled, or ``tanh(mean)`` when ``deterministic``. A sample draws from
        ``generator`` if given (an evaluation's own, which leaves training's draws alone), else
        from the agent's."""
        action, _ = self.actor(self.obs_to_tensors(obs), deterministic,
                               self.generator if generator is None else generator)
        return action[0].cpu().numpy().astype(np.float32)

    @torch.no_grad()
    def act_batch(self, obs: Mapping[str, Any], deterministic: bool = False) -> Tensor:
        """Actions ``(B, A)`` for a batch of tensor observations (as in :class:`Batch`)."""
        return self.actor(obs, deterministic, self.generator)[0]

    def make_policy(self, device: str | torch.device = "cpu", seed: int | None = None
                    ) -> "Policy":
        """A separate copy of the actor for acting while this agent learns (another thread or
        process): its own weights, device and random generator. Refresh it with
        :meth:`Policy.load_from` (SERL's actors get new weights every 50 steps)."""
        policy = Policy(copy.deepcopy(self.actor).to(device).requires_grad_(False),
                        self.obs_spec, seed)
        return policy

    # --- learning ----------------------------------------------------------------------------

    def _augment(self, obs: Mapping[str, Any]) -> Mapping[str, Any]:
        if not self.config.image_keys or self.config.image_pad <= 0:
            return obs
        images = dict(obs[IMAGES])
        for key in self.config.image_keys:
            images[key] = random_shift(images[key], self.config.image_pad, self.generator)
        return {**obs, IMAGES: images}

    def _target_members(self) -> Tensor | None:
        k, e = self.config.critic_subsample_size, self.config.critic_ensemble_size
        if k is None or k == e:
            return None
        return torch.randperm(e, device=self.device, generator=self.generator)[:k]

    @torch.no_grad()
    def td_target(self, batch: Batch) -> Tensor:
        """The critic target ``r + γ·(1 − terminated)·min_{e∈K} Q̄_e(s', a')``, ``a' ~ π(s')``,
        ``(B,)``, as :meth:`update` computes it. Truncated transitions bootstrap like any other;
        only ``terminated`` stops it."""
        noise = self._noise(batch.size)
        return self._target(batch.next_observations, batch.rewards, batch.terminated, noise,
                            self._target_members())

    def _noise(self, n: int) -> Tensor:
        return torch.randn((n, self.action_dim), device=self.device, generator=self.generator)

    def _target(self, next_obs: Mapping[str, Any], rewards: Tensor, terminated: Tensor,
                noise: Tensor, members: Tensor | None) -> Tensor:
        with torch.no_grad():
            next_actions, next_log_prob = self.actor(next_obs, noise=noise)
            next_q = self.target_critic(next_obs, next_actions, members).amin(dim=0)
            if self.config.backup_entropy:
                next_q = next_q - self.log_temperature.exp() * next_log_prob
            return rewards + self.config.discount * (1.0 - terminated) * next_q

    def _losses(self, obs: Mapping[str, Any], actions: Tensor, rewards: Tensor,
                next_obs: Mapping[str, Any], terminated: Tensor, next_noise: Tensor,
                noise: Tensor, members: Tensor | None, update_actor: bool
                ) -> tuple[Tensor, dict[str, Tensor]]:
        """The summed loss of one update and its metrics: a pure function of its tensor inputs
        (all randomness passed in), so it can run under ``torch.compile``."""
        cfg = self.config
        alpha = self.log_temperature.detach().exp()
        target = self._target(next_obs, rewards, terminated, next_noise, members)
        features = self.critic.encode(obs)
        if update_actor:
            policy_actions, log_prob = self.actor(obs, noise=noise)
            q, q_pi = self.critic.q_and_policy_q(features, actions, policy_actions)
        else:
            q = self.critic.head(features, actions)
        critic_loss = (q - target).square().mean()
        metrics = {"critic_loss": critic_loss.detach(), "q_mean": q.detach().mean(),
                   "target_q_mean": target.mean()}
        if not update_actor:
            return critic_loss, metrics
        q_pi = q_pi.mean(dim=0) if cfg.actor_q_aggregate == "mean" else q_pi.amin(dim=0)
        actor_loss = (alpha * log_prob - q_pi).mean()
        entropy = -log_prob.detach().mean()
        temperature_loss = self.log_temperature.exp() * (entropy - self.target_entropy)
        metrics.update(actor_loss=actor_loss.detach(), temperature_loss=temperature_loss.detach(),
                       temperature=alpha, entropy=entropy)
        return critic_loss + actor_loss + temperature_loss, metrics

    def update(self, batch: Batch, *, update_actor: bool = True) -> dict[str, Tensor]:
        """One gradient step on ``batch``: the critic always, the actor and temperature too when
        ``update_actor``. Returns detached 0-d tensors (``critic_loss``, ``q_mean``,
        ``target_q_mean``, and with the actor ``actor_loss``, ``temperature_loss``,
        ``temperature``, ``entropy``)."""
        obs, next_obs = self._augment(batch.observations), self._augment(batch.next_observations)
        n = batch.size
        next_noise = self._noise(n)
        noise = self._noise(n) if update_actor else next_noise
        metrics = self._loss_fn.backward(
            self.optimizer, obs, batch.actions, batch.rewards, next_obs, batch.terminated,
            next_noise, noise, self._target_members(), update_actor,
            kind="full" if update_actor else "critic")
        _fused_adam_step(self.optimizer)
        with torch.no_grad():
            torch._foreach_lerp_(self._target_params, self._critic_params, self.config.tau)
        self.num_updates += 1
        return metrics

    def train_step(self, sample: Callable[[], Batch]) -> dict[str, Tensor]:
        """One learner step: ``critic_actor_ratio − 1`` critic-only updates and one full update,
        each on a fresh batch from ``sample()`` (e.g. a :class:`MixedSampler`). Returns the full
        update's metrics."""
        for _ in range(self.config.critic_actor_ratio - 1):
            self.update(sample(), update_actor=False)
        return self.update(sample(), update_actor=True)

    # --- checkpoints -------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly: networks, target critic, temperature, the
        optimizer (all groups), the update count and the sampling generator, plus the config
        and observation layout (so :meth:`from_state_dict` can rebuild the agent)."""
        return {
            "version": CHECKPOINT_VERSION,
            "config": self.config.to_dict(),
            "obs_spec": self.obs_spec.to_dict(),
            "action_dim": self.action_dim,
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "target_critic": self.target_critic.state_dict(),
            "log_temperature": self.log_temperature.detach().clone(),
            "optimizer": self.optimizer.state_dict(),
            "num_updates": self.num_updates,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict`'s output into this agent (same layout and action size)."""
        if state.get("version") != CHECKPOINT_VERSION:
            raise ValueError(f"agent checkpoint version {state.get('version')!r}; this AutoSERL "
                             f"reads {CHECKPOINT_VERSION}")
        if ObsSpec.from_dict(state["obs_spec"]) != self.obs_spec:
            raise ValueError("the checkpoint's observation layout differs from this agent's: "
                             f"{state['obs_spec']} vs {self.obs_spec.to_dict()}")
        if int(state["action_dim"]) != self.action_dim:
            raise ValueError(f"the checkpoint's action size {state['action_dim']} differs from "
                             f"this agent's {self.action_dim}")
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.target_critic.load_state_dict(state["target_critic"])
        with torch.no_grad():
            self.log_temperature.copy_(state["log_temperature"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.num_updates = int(state["num_updates"])
        self.generator.set_state(state["generator"].cpu())

    @classmethod
    def from_state_dict(cls, state: Mapping[str, Any], device: str | None = None) -> "SACAgent":
        """Rebuild an agent from :meth:`state_dict`'s output (``device`` overrides the saved
        config's, e.g. ``"cpu"`` to evaluate a GPU-trained checkpoint)."""
        values = dict(state["config"])
        if device is not None:
            values["device"] = device
        agent = cls(ObsSpec.from_dict(state["obs_spec"]), int(state["action_dim"]),
                    SACConfig.from_dict(values))
        agent.load_state_dict(state)
        return agent


class Policy:
    """A stand-alone copy of the policy for acting (see :meth:`SACAgent.make_policy`).

    :meth:`act` and :meth:`load_from` take one lock, so an env thread may act while the learner
    thread refreshes the weights between its updates."""

    def __init__(self, actor: TanhGaussianActor, obs_spec: ObsSpec, seed: int | None = None):
        self.actor = actor
        self.obs_spec = obs_spec
        self.device = next(actor.parameters()).device
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(int(np.random.SeedSequence(seed).generate_state(1)[0]))
        self._lock = threading.Lock()

    @torch.no_grad()
    def load_from(self, agent: SACAgent) -> None:
        """Copy the agent's current actor weights (and state normalizer) into this policy."""
        with self._lock:
            for mine, theirs in zip(self.actor.state_dict().values(),
                                    agent.actor.state_dict().values()):
                mine.copy_(theirs)

    @torch.no_grad()
    def load_actor_state(self, state: Mapping[str, Tensor]) -> None:
        """Load actor weights sent from elsewhere (e.g. a learner process on Ray)."""
        with self._lock:
            self.actor.load_state_dict(state)

    @torch.no_grad()
    def act(self, obs: Mapping[str, Any], deterministic: bool = False) -> np.ndarray:
        """As :meth:`SACAgent.act`: ``(A,)`` float32 in ``[-1, 1]``."""
        tensors = obs_to_tensors(obs, self.obs_spec, self.device)
        with self._lock:
            action, _ = self.actor(tensors, deterministic, self.generator)
        return action[0].cpu().numpy().astype(np.float32)
