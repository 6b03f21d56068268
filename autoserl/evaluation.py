"""The paper's evaluation protocol: interventions off, ``k/50`` success.

The paper does not say how the policy acts in an evaluation. SERL's simulated evaluation plays
the deterministic ``tanh(μ)``; the authors' AutoSERL code (a HIL-SERL fork) and HIL-SERL sample
from the policy (``sample_actions(argmax=False)``). The trainer offers both
(``TrainConfig.eval_policy``, :data:`EVAL_POLICIES`); :func:`evaluate` plays whatever policy
it is given.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

#: how an evaluated SAC policy acts: its mean action ``tanh(μ)``, or a draw from the policy
EVAL_POLICIES = ("deterministic", "sampled")

#: an action component at or beyond this magnitude (of the normalized [-1, 1]) is "saturated"
SATURATED = 0.95


def finite_mean(values: list[float]) -> float:
    """Mean of the finite values (NaN marks an env that does not report one); NaN if none."""
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


@dataclass
class EvalResult:
    """Outcome of an evaluation: ``successes`` of ``episodes``, with per-episode details."""

    successes: int
    episodes: int
    lengths: list[int] = field(default_factory=list)
    returns: list[float] = field(default_factory=list)
    #: per episode, the steps that touched the clutter around the target
    #: (``info["clutter_contacts"]`` at the episode's end; 0 for an env without clutter)
    clutter_contacts: list[int] = field(default_factory=list)
    #: per episode, the task's ``info["progress"]`` (m) at its end (NaN for an env without it):
    #: how far a failed episode got, for insertion the depth past the entry face
    final_progress: list[float] = field(default_factory=list)
    #: per episode, the share of steps whose commanded position the safety box clipped
    #: (``info["position_clipped"]``): a policy pressing against the box's walls (a turn past
    #: the box's ±0.01 rad is clipped too, and so common that it would say nothing)
    box_clipped: list[float] = field(default_factory=list)
    #: per episode, the share of action components at ``|a| >= SATURATED``: an actor that
    #: climbs its critic's extrapolation ends at the squashing bounds
    action_saturation: list[float] = field(default_factory=list)

    @property
    def success_rate(self) -> float:
        return self.successes / max(1, self.episodes)

    @property
    def mean_final_progress(self) -> float:
        return finite_mean(self.final_progress)

    @property
    def mean_box_clipped(self) -> float:
        return float(np.mean(self.box_clipped)) if self.box_clipped else float("nan")

    @property
    def mean_action_saturation(self) -> float:
        return float(np.mean(self.action_saturation)) if self.action_saturation else float("nan")

    @property
    def mean_clutter_contacts(self) -> float:
        return float(np.mean(self.clutter_contacts)) if self.clutter_contacts else 0.0

    def __str__(self) -> str:
        mean_len = float(np.mean(self.lengths)) if self.lengths else float("nan")
        text = f"{self.successes}/{self.episodes} successes, mean length {mean_len:.1f} steps"
        if np.isfinite(self.mean_final_progress):
            text += f", final progress {self.mean_final_progress * 1000:.1f} mm"
        if self.box_clipped:
            text += (f", position clipped by the box {self.mean_box_clipped:.0%} of steps, "
                     f"saturated action components {self.mean_action_saturation:.0%}")
        return text


def episode_seed(seed: int, episode: int) -> int:
    """Seed of one episode's reset, so any episode can be reproduced (and a resumed run
    continues with the episodes it would have had)."""
    return int(np.random.SeedSequence([seed, episode]).generate_state(1)[0])


def require_no_intervention(env: Any, what: str) -> None:
    """Raise if ``env`` is an enabled :class:`~autoserl.intervention.InterventionWrapper`:
    ``what`` (an evaluation, a takeover profile) measures the policy alone."""
    if getattr(env, "enabled", False) and hasattr(env, "controller"):
        raise ValueError(f"{what} must not intervene: pass the unwrapped env or a wrapper "
                         f"with enabled=False")


def evaluate(
    policy: Callable[[Any], np.ndarray],
    env: Any,
    episodes: int = 50,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
    screen: int | None = None,
) -> EvalResult:
    """Run ``episodes`` episodes of ``policy(obs) -> action`` on ``env`` with no intervention.

    ``env`` must not be wrapped by an enabled :class:`~autoserl.intervention.InterventionWrapper`
    (evaluation never intervenes). Each episode resets with its own seed, so the env's reset
    perturbations differ between episodes: 50 episodes are 50 samples.

    ``screen``: a sequential evaluation for training curves. After the first ``screen``
    episodes it stops unless every one of them succeeded (the result is then ``k/screen``);
    a policy that passes the screen plays all ``episodes``, so a reported ``50/50`` is always
    measured on 50 episodes. The episodes are the first ones of the full evaluation (same
    seeds), and a failing policy costs ``screen`` instead of ``episodes`` 300-step episodes.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if screen is not None and not 1 <= screen <= episodes:
        raise ValueError(f"screen must be between 1 and episodes ({episodes}), got {screen}")
    require_no_intervention(env, "evaluation")
    result = EvalResult(0, episodes)
    for ep in range(episodes):
        obs, _ = env.reset(seed=episode_seed(seed, ep))
        total, steps, clipped, saturated, info = 0.0, 0, 0, 0.0, {}
        while True:
            action = policy(obs)
            magnitudes = np.abs(np.asarray(action, dtype=np.float64))
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            steps += 1
            clipped += int(bool(info.get("position_clipped", False)))
            saturated += float(np.mean(magnitudes >= SATURATED)) if magnitudes.size else 0.0
            if terminated or truncated:
                break
        result.successes += int(bool(info.get("success")))
        result.lengths.append(steps)
        result.returns.append(total)
        result.clutter_contacts.append(int(info.get("clutter_contacts", 0)))
        result.final_progress.append(float(info.get("progress", float("nan"))))
        result.box_clipped.append(clipped / steps)
        result.action_saturation.append(saturated / steps)
        if progress is not None:
            progress(ep + 1, result.successes)
        if screen is not None and ep + 1 == screen and result.successes < screen:
            result.episodes = screen
            break
    return result
