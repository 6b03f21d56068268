"""The policy and the critic ensemble, reading dict observations.

* Proprioception: the ``state`` keys, **sorted by name**, each flattened and concatenated, go
  through one Linear → LayerNorm → tanh of width ``encoder_width`` (SERL's proprio encoder). No
  code ever slices a flat vector by index. A fixed :class:`StateNormalizer` (identity unless
  set, e.g. from the demo's statistics) standardizes the flat state first.
* Images (optional): one small CNN per camera key, its output through Linear → LayerNorm → tanh;
  :func:`random_shift` is the DrQ augmentation the agent applies to a batch's
  images before its update (the same shifted images feed the actor and the critic).
* :class:`TanhGaussianActor`: encoder → MLP (Linear → LayerNorm → tanh) → mean and log std;
  actions ``tanh(mean + std·ε)`` in ``[-1, 1]``.
* :class:`EnsembleCritic`: ``E`` critics held as stacked ``(E, in, out)`` weights and evaluated
  together with batched matmuls — one module, no Python loop over critics. Each critic has its
  own proprio encoder (as in SERL, where the encoder sits inside each ensemble member); the image
  CNNs, if any, are shared by the members (they are the expensive part).
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from autoserl.learner.config import SACConfig
from autoserl.learner.spec import IMAGES, STATE, ObsSpec

TensorObs = Mapping[str, Mapping[str, Tensor]]
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def flatten_state(obs: TensorObs, keys: Sequence[str]) -> Tensor:
    """Concatenate ``obs["state"][k]`` for ``k`` in ``keys`` (already sorted) → ``(B, D)``."""
    try:
        state = obs[STATE]
        parts = [state[k] for k in keys]
    except KeyError as exc:
        raise KeyError(f"observation lacks state key {exc}; the networks were built for "
                       f"state keys {list(keys)}") from None
    batch = parts[0].shape[0]
    return torch.cat([p.reshape(batch, -1) for p in parts], dim=-1)


def random_shift(images: Tensor, pad: int, generator: torch.Generator | None = None) -> Tensor:
    """DrQ random shift on ``(B, H, W, C)`` images of any dtype (uint8 stays uint8): as if each
    image were replicate-padded by ``pad`` pixels and cropped back to ``H × W`` at an independent
    integer offset per sample. Exact pixel copies, no interpolation."""
    if pad <= 0:
        return images
    b, h, w = images.shape[:3]
    offsets = torch.randint(-pad, pad + 1, (b, 2), device=images.device, generator=generator)
    rows = (offsets[:, :1] + torch.arange(h, device=images.device)).clamp_(0, h - 1)  # (B, H)
    cols = (offsets[:, 1:] + torch.arange(w, device=images.device)).clamp_(0, w - 1)  # (B, W)
    batch = torch.arange(b, device=images.device)[:, None, None]
    return images[batch, rows[:, :, None], cols[:, None, :]]


def _init_weight_(weight: Tensor) -> Tensor:
    """``U(±1/√fan_in)`` over the last two dims ``(in, out)`` — PyTorch's ``nn.Linear``
    default scale; each leading index (ensemble member) is drawn independently.

    Measured on the point-mass check: Xavier-uniform (SERL's ``variance_scaling(1, fan_avg)``)
    gives the 256→1 critic head ~2.5× larger weights, and a two-critic SAC then overestimated Q
    above its bound of 1 from the first few hundred updates and never recovered on some seeds;
    with this scale the same seeds learn."""
    bound = 1.0 / math.sqrt(weight.shape[-2])
    with torch.no_grad():
        return weight.uniform_(-bound, bound)


def _linear(n_in: int, n_out: int) -> nn.Linear:
    layer = nn.Linear(n_in, n_out)
    _init_weight_(layer.weight.data.T)
    nn.init.zeros_(layer.bias)
    return layer


class StateNormalizer(nn.Module):
    """A fixed affine map of the flat state, ``clip((x − mean) / std, ±clip)``: identity until
    :meth:`set` is called (e.g. with the demo buffer's statistics). Its numbers are buffers, not
    parameters: saved with the network, never trained."""

    def __init__(self, dim: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("inv_std", torch.ones(dim))
        self.register_buffer("clip", torch.tensor(float("inf")))

    def set(self, mean: Tensor, std: Tensor, clip: float = float("inf")) -> None:
        with torch.no_grad():
            self.mean.copy_(mean)
            self.inv_std.copy_(1.0 / std)
            self.clip.fill_(clip)

    def forward(self, x: Tensor) -> Tensor:
        x = (x - self.mean) * self.inv_std
        return x.clamp(-self.clip, self.clip)


class MLP(nn.Module):
    """Linear → LayerNorm → tanh for each hidden width (the last hidden layer is activated too)."""

    def __init__(self, n_in: int, hidden_dims: Sequence[int]):
        super().__init__()
        layers: list[nn.Module] = []
        for width in hidden_dims:
            layers += [_linear(n_in, width), nn.LayerNorm(width), nn.Tanh()]
            n_in = width
        self.net = nn.Sequential(*layers)
        self.out_dim = n_in

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)


class ImageEncoder(nn.Module):
    """A small CNN for one ``H×W×3`` uint8 camera: four 3×3 convolutions (the first with stride
    2, then stride 2, 2, 1), ReLU, flatten, then Linear → LayerNorm → tanh to ``width``."""

    def __init__(self, shape: tuple[int, int, int], width: int, channels: int = 32):
        super().__init__()
        strides = (2, 2, 2, 1)
        convs: list[nn.Module] = []
        c_in = 3
        for stride in strides:
            convs += [nn.Conv2d(c_in, channels, 3, stride=stride), nn.ReLU()]
            c_in = channels
        self.convs = nn.Sequential(*convs)
        with torch.no_grad():
            n_flat = self.convs(torch.zeros(1, 3, shape[0], shape[1])).numel()
        self.head = nn.Sequential(_linear(n_flat, width), nn.LayerNorm(width), nn.Tanh())

    def forward(self, images: Tensor) -> Tensor:
        """``images``: ``(B, C, H, W)`` float in ``[0, 1]`` → ``(B, width)``."""
        return self.head(self.convs(images).flatten(1))


def images_to_float(images: Tensor) -> Tensor:
    """``(B, H, W, 3)`` uint8 → ``(B, 3, H, W)`` float32 in ``[0, 1]``."""
    return images.permute(0, 3, 1, 2).float().div_(255.0)


class ImageEncoders(nn.Module):
    """One :class:`ImageEncoder` per camera key (sorted); outputs concatenated."""

    def __init__(self, spec: ObsSpec, keys: Sequence[str], width: int, channels: int):
        super().__init__()
        self.keys = tuple(sorted(keys))
        self.encoders = nn.ModuleDict({
            k: ImageEncoder(spec.image_shape(k), width, channels) for k in self.keys})
        self.out_dim = width * len(self.keys)

    def forward(self, obs: TensorObs) -> Tensor:
        try:
            images = obs[IMAGES]
            return torch.cat(
                [self.encoders[k](images_to_float(images[k])) for k in self.keys], dim=-1)
        except KeyError as exc:
            raise KeyError(f"observation lacks image {exc}; the networks were built for "
                           f"cameras {list(self.keys)}") from None


class ObservationEncoder(nn.Module):
    """Dict observation → features: the proprio encoder (sorted state keys → Linear → LayerNorm →
    tanh) and, if configured, the image CNNs, concatenated."""

    def __init__(self, spec: ObsSpec, config: SACConfig):
        super().__init__()
        self.state_keys = spec.state_keys
        if not self.state_keys:
            raise ValueError(f"the observation has no 'state' keys (fields {list(spec.paths)})")
        self.normalizer = StateNormalizer(spec.state_dim)
        self.proprio = nn.Sequential(
            _linear(spec.state_dim, config.encoder_width), nn.LayerNorm(config.encoder_width),
            nn.Tanh())
        self.images = (ImageEncoders(spec, config.image_keys, config.encoder_width,
                                     config.cnn_channels) if config.image_keys else None)
        self.out_dim = config.encoder_width + (self.images.out_dim if self.images else 0)

    def forward(self, obs: TensorObs) -> Tensor:
        feats = self.proprio(self.normalizer(flatten_state(obs, self.state_keys)))
        if self.images is None:
            return feats
        return torch.cat([feats, self.images(obs)], dim=-1)


class TanhGaussianActor(nn.Module):
    """The policy: ``a = tanh(μ + σ·ε)``, ``σ = exp(clip(log σ))`` (SERL's ``exp`` std)."""

    def __init__(self, spec: ObsSpec, action_dim: int, config: SACConfig):
        super().__init__()
        self.encoder = ObservationEncoder(spec, config)
        self.trunk = MLP(self.encoder.out_dim, config.hidden_dims)
        self.head = _linear(self.trunk.out_dim, 2 * action_dim)
        self.action_dim = action_dim
        self.log_std_min = config.log_std_min
        self.log_std_max = config.log_std_max

    def forward(self, obs: TensorObs, deterministic: bool = False,
                generator: torch.Generator | None = None, noise: Tensor | None = None
                ) -> tuple[Tensor, Tensor]:
        """Returns ``(action (B, A), log_prob (B,))``. The Gaussian noise ``ε`` is ``noise`` if
        given, else drawn from ``generator``; deterministic actions are ``tanh(μ)`` (their
        log-prob is that of the mean, for reference only)."""
        mean, log_std = self.head(self.trunk(self.encoder(obs))).chunk(2, dim=-1)
        log_std = log_std.clamp(self.log_std_min, self.log_std_max)
        if deterministic:
            eps = torch.zeros_like(mean)
        elif noise is not None:
            eps = noise
        else:
            eps = torch.randn(mean.shape, device=mean.device, dtype=mean.dtype,
                              generator=generator)
        u = mean + log_std.exp() * eps
        # log N(u; μ, σ) − Σ log(1 − tanh(u)²), the latter as 2·(log 2 − u − softplus(−2u)).
        log_prob = (-0.5 * eps.square() - log_std - _LOG_SQRT_2PI
                    - 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))).sum(-1)
        return torch.tanh(u), log_prob


class _RowSplitBaddbmm(torch.autograd.Function):
    """``bias + x @ w`` whose ``w``/``bias`` gradients come from the first ``n`` rows only.

    Lets one pass evaluate the critic on ``[batch actions; policy actions]``: the critic loss
    (first rows) trains the weights, while the actor loss (last rows) reaches only its actions,
    as if the weights were detached for those rows."""

    @staticmethod
    def forward(ctx, bias: Tensor, x: Tensor, w: Tensor, n: int) -> Tensor:  # type: ignore
        ctx.save_for_backward(x, w)
        ctx.n = n
        return torch.baddbmm(bias, x, w)

    @staticmethod
    def backward(ctx, grad: Tensor):  # type: ignore[override]
        x, w = ctx.saved_tensors
        n = ctx.n
        grad_bias = grad_x = grad_w = None
        if ctx.needs_input_grad[1]:
            grad_x = torch.bmm(grad, w.transpose(1, 2))
        if ctx.needs_input_grad[2]:
            grad_w = torch.bmm(x[:, :n].transpose(1, 2), grad[:, :n])
        if ctx.needs_input_grad[0]:
            grad_bias = grad[:, :n].sum(1, keepdim=True)
        return grad_bias, grad_x, grad_w, None


class _RowSplitAffine(torch.autograd.Function):
    """``bias + x * w`` (per-member LayerNorm affine) with ``w``/``bias`` gradients from the
    first ``n`` rows only (see :class:`_RowSplitBaddbmm`)."""

    @staticmethod
    def forward(ctx, bias: Tensor, x: Tensor, w: Tensor, n: int) -> Tensor:  # type: ignore
        ctx.save_for_backward(x, w)
        ctx.n = n
        return torch.addcmul(bias, x, w)

    @staticmethod
    def backward(ctx, grad: Tensor):  # type: ignore[override]
        x, w = ctx.saved_tensors
        n = ctx.n
        grad_bias = grad_x = grad_w = None
        if ctx.needs_input_grad[1]:
            grad_x = grad * w
        if ctx.needs_input_grad[2]:
            grad_w = (grad[:, :n] * x[:, :n]).sum(1, keepdim=True)
        if ctx.needs_input_grad[0]:
            grad_bias = grad[:, :n].sum(1, keepdim=True)
        return grad_bias, grad_x, grad_w, None


class EnsembleLinear(nn.Module):
    """``E`` independent linear layers as one ``(E, in, out)`` weight: ``x @ W_e + b_e``.

    ``x`` is ``(E, B, in)`` (or ``(B, in)``, shared by all members). ``members`` picks a subset
    of the ensemble. ``grad_rows = n`` makes only the first ``n`` rows of the batch contribute
    to the weights' gradients (:class:`_RowSplitBaddbmm`)."""

    def __init__(self, ensemble: int, n_in: int, n_out: int):
        super().__init__()
        self.weight = nn.Parameter(_init_weight_(torch.empty(ensemble, n_in, n_out)))
        self.bias = nn.Parameter(torch.zeros(ensemble, 1, n_out))

    def forward(self, x: Tensor, members: Tensor | None = None, grad_rows: int | None = None,
                weight: Tensor | None = None) -> Tensor:
        w = self.weight if weight is None else weight
        b = self.bias
        if members is not None:
            w, b = w.index_select(0, members), b.index_select(0, members)
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(w.shape[0], -1, -1)
        if grad_rows is None:
            return torch.baddbmm(b, x, w)
        return _RowSplitBaddbmm.apply(b, x, w, grad_rows)


class EnsembleLayerNorm(nn.Module):
    """LayerNorm over the last dim with a separate affine per ensemble member."""

    def __init__(self, ensemble: int, width: int, eps: float = 1e-5):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(ensemble, 1, width))
        self.bias = nn.Parameter(torch.zeros(ensemble, 1, width))
        self.eps = eps

    def forward(self, x: Tensor, members: Tensor | None = None, grad_rows: int | None = None
                ) -> Tensor:
        w, b = self.weight, self.bias
        if members is not None:
            w, b = w.index_select(0, members), b.index_select(0, members)
        normed = F.layer_norm(x, x.shape[-1:], eps=self.eps)
        if grad_rows is None:
            return torch.addcmul(b, normed, w)
        return _RowSplitAffine.apply(b, normed, w, grad_rows)


class EnsembleCritic(nn.Module):
    """``E`` Q-functions ``Q_e(s, a)`` computed at once → ``(E, B)``.

    Each member: proprio encoder (Linear → LayerNorm → tanh, width ``encoder_width``) ⊕ shared
    image features ⊕ action → ``hidden_dims`` of Linear → LayerNorm → tanh → Linear → scalar.
    :meth:`encode` and :meth:`head` are split so an update encodes the observation once;
    :meth:`q_and_policy_q` evaluates the batch's actions (for the critic loss) and the policy's
    (for the actor loss, weights held fixed) in one pass."""

    def __init__(self, spec: ObsSpec, action_dim: int, config: SACConfig):
        super().__init__()
        e = config.critic_ensemble_size
        self.ensemble_size = e
        self.state_keys = spec.state_keys
        if not self.state_keys:
            raise ValueError(f"the observation has no 'state' keys (fields {list(spec.paths)})")
        self.normalizer = StateNormalizer(spec.state_dim)
        self.enc_linear = EnsembleLinear(e, spec.state_dim, config.encoder_width)
        self.enc_norm = EnsembleLayerNorm(e, config.encoder_width)
        self.images = (ImageEncoders(spec, config.image_keys, config.encoder_width,
                                     config.cnn_channels) if config.image_keys else None)
        self.feature_dim = config.encoder_width + (self.images.out_dim if self.images else 0)
        n_in = self.feature_dim + action_dim
        self.linears = nn.ModuleList()
        self.norms = nn.ModuleList()
        for width in config.hidden_dims:
            self.linears.append(EnsembleLinear(e, n_in, width))
            self.norms.append(EnsembleLayerNorm(e, width))
            n_in = width
        self.out = EnsembleLinear(e, n_in, 1)

    def encode(self, obs: TensorObs, members: Tensor | None = None) -> Tensor:
        """Observation features per member, ``(E, B, F)`` (``E`` = ``len(members)`` if given)."""
        x = self.normalizer(flatten_state(obs, self.state_keys))
        h = torch.tanh(self.enc_norm(self.enc_linear(x, members), members))
        if self.images is not None:
            img = self.images(obs)
            h = torch.cat([h, img.unsqueeze(0).expand(h.shape[0], -1, -1)], dim=-1)
        return h

    def head(self, features: Tensor, action: Tensor, members: Tensor | None = None) -> Tensor:
        """Q-values ``(E, B)`` from :meth:`encode`'s features and ``(B, A)`` actions."""
        a = action.unsqueeze(0).expand(features.shape[0], -1, -1)
        h = torch.cat([features, a], dim=-1)
        for linear, norm in zip(self.linears, self.norms):
            h = torch.tanh(norm(linear(h, members), members))
        return self.out(h, members).squeeze(-1)

    def q_and_policy_q(self, features: Tensor, actions: Tensor, policy_actions: Tensor
                       ) -> tuple[Tensor, Tensor]:
        """``(Q(s, actions), Q(s, policy_actions))``, each ``(E, B)``, from one pass over
        ``2B`` rows. The weights (and ``features``) get gradients from the first only; the
        second passes gradients to ``policy_actions`` alone — as if it were computed with
        detached weights — so the actor loss can be summed with the critic loss."""
        n = actions.shape[0]
        first = self.linears[0]
        w_obs, w_act = first.weight[:, :self.feature_dim], first.weight[:, self.feature_dim:]
        # The observation half of the first layer is the same for both action sets: do it once.
        obs_part = torch.bmm(features, w_obs)
        both = torch.cat([actions, policy_actions], dim=0)
        h = first(both, grad_rows=n, weight=w_act)
        h = h + torch.cat([obs_part, obs_part.detach()], dim=1)
        h = torch.tanh(self.norms[0](h, grad_rows=n))
        for linear, norm in zip(self.linears[1:], self.norms[1:]):
            h = torch.tanh(norm(linear(h, grad_rows=n), grad_rows=n))
        q = self.out(h, grad_rows=n).squeeze(-1)
        return q[:, :n], q[:, n:]

    def forward(self, obs: TensorObs, action: Tensor, members: Tensor | None = None) -> Tensor:
        return self.head(self.encode(obs, members), action, members)
