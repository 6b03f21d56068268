"""The paper's evaluation protocol: interventions off, ``k/50`` success.

The paper does not say how the policy acts in an evaluation. SERL's simulated evaluation plays
the deterministic ``tanh(μ)``; the authors' AutoSERL code (a HIL-SERL fork) and HIL-SERL sample
from the policy (``sample_actions(argmax=False)``). The trainer offers both
(``TrainConfig.eval_policy``, :data:`EVAL_POLICIES`); :func:`evaluate` plays whatever policy
it is given.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

#: how an evaluated SAC policy acts: its mean action ``tanh(μ)``, or a draw from the policy
EVAL_POLICIES = ("deterministic", "sampled")

#: an action component at or beyond this magnitude (of the normalized [-1, 1]) is "saturated"
SATURATED = 0.95

#: an episode's last steps whose progress stayed within this (m) of its final progress are
#: "stalled": a jammed insertion sits still at one depth for most of its 300 steps
STALL_TOLERANCE = 1e-4

#: a penetration deeper than this (m) is no contact a millimetre's clearance can make: the
#: contact solver's phantom (docs/results/phantom_contacts/), named in a failed episode's line
PHANTOM_PENETRATION = 0.002

#: each per-episode column of :meth:`EvalResult.episode_rows` and the
#: :class:`EvalResult` list it is read from, by name
_EPISODE_FIELDS = {
    "seed": "seeds", "success": "success", "length": "lengths", "return": "returns",
    "final_progress": "final_progress", "lateral_offset": "lateral_offset",
    "stalled_steps": "stalled_steps", "contact_force": "contact_force",
    "clutter_contacts": "clutter_contacts", "box_clipped": "box_clipped",
    "action_saturation": "action_saturation", "max_penetration": "max_penetration",
}

#: the columns of :meth:`EvalResult.episode_rows` (and of ``eval_episodes.csv``)
EPISODE_COLUMNS = ("episode", *_EPISODE_FIELDS)


def finite_mean(values: list[float]) -> float:
    """Mean of the finite values (NaN marks an env that does not report one); NaN if none."""
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def rounded(value: float, digits: int) -> float | None:
    """``value`` rounded, or ``None`` (an empty CSV cell, JSON ``null``) when it is NaN."""
    return round(float(value), digits) if np.isfinite(value) else None


def stalled_steps(progress: Sequence[float], tolerance: float = STALL_TOLERANCE) -> int:
    """How many of an episode's last steps (the last one included) ended with ``progress``
    within ``tolerance`` of its final value; 0 for an env that reports no progress."""
    if not len(progress) or not np.isfinite(progress[-1]):
        return 0
    final, count = progress[-1], 0
    for value in reversed(progress):
        if not abs(value - final) <= tolerance:
            break
        count += 1
    return count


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
    #: per episode, the deepest ``info["penetration"]`` (m) at the end of any of its steps (NaN
    #: for an env without it): a contact solver that lets a part sink centimetres into a
    #: fixture can wedge it there for good, which no policy can get out of
    max_penetration: list[float] = field(default_factory=list)
    #: per episode: its reset seed, whether it succeeded, the task's ``info["lateral_offset"]``
    #: (m) and ``info["contact_force"]`` (N) at its end (NaN for an env without them), and its
    #: :func:`stalled_steps`
    seeds: list[int] = field(default_factory=list)
    success: list[bool] = field(default_factory=list)
    lateral_offset: list[float] = field(default_factory=list)
    contact_force: list[float] = field(default_factory=list)
    stalled_steps: list[int] = field(default_factory=list)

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

    def episode_rows(self) -> list[dict[str, Any]]:
        """One row per episode played, with the :data:`EPISODE_COLUMNS` (NaN as ``None``).

        Raises ``ValueError`` when the per-episode lists differ in length (an episode recorded
        in some of them only), rather than dropping the episodes that a shorter list lacks."""
        columns = {column: getattr(self, name) for column, name in _EPISODE_FIELDS.items()}
        played = {len(values) for values in columns.values()}
        if len(played) > 1:
            lengths = ", ".join(f"{_EPISODE_FIELDS[c]} {len(v)}" for c, v in columns.items())
            raise ValueError(f"EvalResult's per-episode lists differ in length ({lengths}); "
                             f"every episode must be recorded in each of them")
        rows = []
        for episode in range(played.pop()):
            row: dict[str, Any] = {"episode": episode}
            row.update((column, values[episode]) for column, values in columns.items())
            row["success"] = int(row["success"])
            for key in ("final_progress", "lateral_offset", "contact_force", "max_penetration"):
                row[key] = rounded(row[key], 6)
            for key in ("box_clipped", "action_saturation"):
                row[key] = round(row[key], 4)
            rows.append(row)
        return rows

    def describe_failures(self, limit: int = 10) -> list[str]:
        """A line for each failed episode (the first ``limit``): how long it ran, where it
        ended and whether it sat still there, so a near miss reads apart from a lost policy."""
        lines = []
        for row in self.episode_rows():
            if row["success"]:
                continue
            if len(lines) == limit:
                lines.append(f"... and {self.episodes - self.successes - limit} more")
                break
            parts = [f"{row['length']} step{'' if row['length'] == 1 else 's'}"]
            if row["final_progress"] is not None:
                parts.append(f"final progress {row['final_progress'] * 1000:.1f} mm, within "
                             f"{STALL_TOLERANCE * 1000:.1f} mm of it for the last "
                             f"{row['stalled_steps']} steps")
            if row["lateral_offset"] is not None:
                parts.append(f"lateral offset {row['lateral_offset'] * 1000:.2f} mm")
            if row["contact_force"] is not None:
                parts.append(f"contact force {row['contact_force']:.1f} N")
            parts.append(f"clutter touched on {row['clutter_contacts']} steps")
            parts.append(f"box clipped {row['box_clipped']:.0%} of steps")
            deepest = row["max_penetration"]
            if deepest is not None and deepest > PHANTOM_PENETRATION:
                parts.append(f"a penetration {deepest * 1000:.1f} mm deep (a phantom contact?)")
            lines.append(f"episode {row['episode']} (reset seed {row['seed']}): "
                         + ", ".join(parts))
        return lines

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
        reset_seed = episode_seed(seed, ep)
        obs, _ = env.reset(seed=reset_seed)
        total, steps, clipped, saturated, info = 0.0, 0, 0, 0.0, {}
        progress_per_step: list[float] = []
        penetration = float("nan")
        while True:
            action = policy(obs)
            magnitudes = np.abs(np.asarray(action, dtype=np.float64))
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            steps += 1
            clipped += int(bool(info.get("position_clipped", False)))
            saturated += float(np.mean(magnitudes >= SATURATED)) if magnitudes.size else 0.0
            progress_per_step.append(float(info.get("progress", float("nan"))))
            if "penetration" in info:
                penetration = np.fmax(penetration, float(info["penetration"]))
            if terminated or truncated:
                break
        success = bool(info.get("success"))
        result.successes += int(success)
        result.seeds.append(reset_seed)
        result.success.append(success)
        result.lateral_offset.append(float(info.get("lateral_offset", float("nan"))))
        result.contact_force.append(float(info.get("contact_force", float("nan"))))
        result.stalled_steps.append(stalled_steps(progress_per_step))
        result.lengths.append(steps)
        result.returns.append(total)
        result.clutter_contacts.append(int(info.get("clutter_contacts", 0)))
        result.final_progress.append(float(info.get("progress", float("nan"))))
        result.box_clipped.append(clipped / steps)
        result.action_saturation.append(saturated / steps)
        result.max_penetration.append(float(penetration))
        if progress is not None:
            progress(ep + 1, result.successes)
        if screen is not None and ep + 1 == screen and result.successes < screen:
            result.episodes = screen
            break
    return result
