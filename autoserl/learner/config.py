"""The learner's hyperparameters in one typed, documented dataclass.

Defaults are the paper's Table A.1 (proprio encoder 64, MLPs 256×256, discount 0.97, Adam 3e-4,
batch 256) and, where the paper is silent, HIL-SERL's SAC (two critics, temperature 0.01, target
entropy −|A|/2, soft target rate 0.005, critic-to-actor ratio 2, ``backup_entropy`` off, tanh +
LayerNorm MLPs, an ``exp`` std clipped to [1e-5, 5]). :meth:`SACConfig.serl` gives SERL's REDQ-style
variant (10 critics, a random 2 of them for the target, ratio 4).

Two choices differ from SERL, both measured on the point-mass check in ``tests/test_learner.py``:
weights start at PyTorch's ``U(±1/√fan_in)`` rather than Xavier (with Xavier a two-critic SAC
overestimated Q past its bound and never recovered on some seeds), and the flat state can be
standardized with the demo's statistics (:meth:`SACAgent.fit_state_normalizer`; absolute poses
with a constant quaternion otherwise leave the policy nearly blind to position).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import torch


@dataclass
class SACConfig:
    """SAC in the RLPD/SERL style. Every field is validated in ``__post_init__``."""

    encoder_width: int = 64
    """Width of the proprio encoder: the sorted, concatenated ``state`` keys go through
    Linear → LayerNorm → tanh to this many features (paper Table A.1)."""

    hidden_dims: tuple[int, ...] = (256, 256)
    """Hidden layers of the policy and of each critic MLP, each Linear → LayerNorm → tanh
    (paper Table A.1; LayerNorm and tanh as in SERL)."""

    discount: float = 0.97
    """Discount factor γ (paper Table A.1)."""

    actor_lr: float = 3e-4
    """Adam learning rate of the policy (paper Table A.1)."""

    critic_lr: float = 3e-4
    """Adam learning rate of the critic ensemble (paper Table A.1)."""

    temperature_lr: float = 3e-4
    """Adam learning rate of the log-temperature (SERL)."""

    batch_size: int = 256
    """Transitions per gradient step (paper Table A.1). The trainer draws ``demo_fraction`` of
    them from the demo buffer and the rest from the replay buffer (:class:`MixedSampler`)."""

    demo_fraction: float = 0.5
    """Share of each batch drawn from the demo buffer (SERL/RLPD: half)."""

    critic_ensemble_size: int = 2
    """Number of critics, computed together in one batched module (HIL-SERL: 2, SERL: 10)."""

    critic_subsample_size: int | None = None
    """Critics drawn at random (without replacement) for each target's minimum; ``None`` takes
    the minimum over all of them (HIL-SERL). SERL/REDQ: 2 of 10."""

    critic_actor_ratio: int = 2
    """Critic updates per actor update: each learner step does ``ratio − 1`` critic-only updates
    and one full update (HIL-SERL 2, SERL 4)."""

    actor_q_aggregate: str = "mean"
    """How the actor loss combines the ensemble's ``Q(s, ã)``: ``"mean"`` (SERL/HIL-SERL) or
    ``"min"`` (the original SAC's clipped double-Q, more pessimistic)."""

    target_entropy: float | None = None
    """Entropy target of the automatic temperature; ``None`` means −|A|/2 (SERL)."""

    init_temperature: float = 0.01
    """Starting temperature α (SERL/HIL-SERL)."""

    tau: float = 0.005
    """Soft target update rate: ``target ← (1 − τ)·target + τ·online`` after each critic update."""

    backup_entropy: bool = False
    """Subtract ``α·log π(a'|s')`` in the critic target (SERL leaves it off)."""

    log_std_min: float = -11.512925
    """Lower clip of the policy's log std (SERL's ``std_min = 1e-5``)."""

    log_std_max: float = 1.609438
    """Upper clip of the policy's log std (SERL's ``std_max = 5``)."""

    state_norm_min_std: float = 0.01
    """Floor of the per-dimension std used by :meth:`SACAgent.fit_state_normalizer` (a dim that
    is constant in the demo, like a fixed quaternion, is divided by this, not by zero)."""

    state_norm_clip: float = 10.0
    """Normalized state values are clipped to ``±state_norm_clip``."""

    image_keys: tuple[str, ...] = ()
    """Camera keys under ``obs["images"]`` the networks read (e.g. ``("wrist_1", "wrist_2")``);
    empty means state only. Each camera gets its own small CNN."""

    image_pad: int = 4
    """Random-shift augmentation: pad each image by this many pixels (replicate) and crop back at
    a random offset, per sample, for the critic and actor updates (DrQ). 0 disables it."""

    cnn_channels: int = 32
    """Channels of each layer of the small image CNN."""

    matmul_precision: str = "highest"
    """``torch.set_float32_matmul_precision`` applied when the agent is built (process-wide):
    ``"highest"`` keeps float32 matmuls exact; ``"high"`` allows TF32 on CUDA; ``"medium"``
    also allows bfloat16 internally — on CPUs with AMX (these Xeons) that makes the learner's
    matmuls ~3–5× faster at ~0.2 % relative error per product (a full update gains less:
    see the benchmark's ``@medium``). Weights, activations and Adam stay float32. Opt-in."""

    compile: bool = True
    """Run each update's loss, forward and backward, through ``torch.compile`` (inductor fuses
    the LayerNorm/tanh chains into a few C++ kernels; matmuls stay library calls). The first
    update of each kind (full, critic-only) compiles, ~20–40 s cold on these 2-CPU machines and
    a few seconds once inductor's on-disk cache is warm; agents with the same config and batch
    size share the compiled code. Needs a C++ compiler on CPU (Triton on CUDA): if compiling
    fails, or the first compiled update of each kind disagrees with the same update run
    eagerly (a silent miscompile), the agent warns and runs eagerly (same results).
    Checkpoints are the same either way.
    Measured ~1.5× the eager updates/s on these machines (``python -m autoserl.learner.bench``).
    Turn it off for short scripts and tests where the compile time dominates."""

    device: str = "auto"
    """``"auto"`` takes CUDA when present, else CPU; or any ``torch.device`` string."""

    num_threads: int | None = None
    """If set, ``torch.set_num_threads`` is called with it when the agent is built (CPU intra-op
    threads; the default leaves torch's choice, one per core)."""

    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form notes carried into checkpoints (not read by the learner)."""

    def __post_init__(self) -> None:
        self.hidden_dims = tuple(int(h) for h in self.hidden_dims)
        self.image_keys = tuple(self.image_keys)
        self._check_sizes()
        self._check_rates()
        choices = {"actor_q_aggregate": ("mean", "min"),
                   "matmul_precision": ("highest", "high", "medium")}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"SACConfig.{name} must be one of {allowed}, got "
                                 f"{getattr(self, name)!r}")
        if self.device != "auto":
            torch.device(self.device)  # raises on a malformed device string

    def _check_sizes(self) -> None:
        positive = {
            "encoder_width": self.encoder_width, "batch_size": self.batch_size,
            "critic_ensemble_size": self.critic_ensemble_size,
            "critic_actor_ratio": self.critic_actor_ratio, "cnn_channels": self.cnn_channels,
        }
        for name, value in positive.items():
            if int(value) != value or value < 1:
                raise ValueError(f"SACConfig.{name} must be a positive integer, got {value!r}")
        if not self.hidden_dims or min(self.hidden_dims) < 1:
            raise ValueError(
                f"SACConfig.hidden_dims must be positive widths, got {self.hidden_dims}")
        if self.critic_subsample_size is not None and not (
                1 <= self.critic_subsample_size <= self.critic_ensemble_size):
            raise ValueError(
                f"SACConfig.critic_subsample_size must be None or in [1, critic_ensemble_size="
                f"{self.critic_ensemble_size}], got {self.critic_subsample_size}")
        if self.image_pad < 0:
            raise ValueError(f"SACConfig.image_pad must be >= 0, got {self.image_pad}")

    def _check_rates(self) -> None:
        if not 0.0 <= self.discount < 1.0:
            raise ValueError(f"SACConfig.discount must lie in [0, 1), got {self.discount}")
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"SACConfig.tau must lie in (0, 1], got {self.tau}")
        if not 0.0 <= self.demo_fraction <= 1.0:
            raise ValueError(
                f"SACConfig.demo_fraction must lie in [0, 1], got {self.demo_fraction}")
        for name in ("actor_lr", "critic_lr", "temperature_lr", "init_temperature",
                     "state_norm_min_std", "state_norm_clip"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"SACConfig.{name} must be positive, got {getattr(self, name)}")
        if self.log_std_min >= self.log_std_max:
            raise ValueError("SACConfig.log_std_min must be below log_std_max")

    @classmethod
    def serl(cls, **overrides: Any) -> "SACConfig":
        """SERL's REDQ-style defaults: 10 critics, the minimum of a random 2, ratio 4."""
        values: dict[str, Any] = dict(
            critic_ensemble_size=10, critic_subsample_size=2, critic_actor_ratio=4)
        values.update(overrides)
        return cls(**values)

    def resolved_device(self) -> torch.device:
        """The device the agent runs on (``"auto"`` → CUDA if available, else CPU)."""
        if self.device == "auto":
            return torch.device("cuda" if torch.cuda.is_available() else "cpu")
        return torch.device(self.device)

    def resolved_target_entropy(self, action_dim: int) -> float:
        return -0.5 * action_dim if self.target_entropy is None else float(self.target_entropy)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "SACConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown SACConfig fields {unknown}; known: {sorted(known)}")
        return cls(**values)
