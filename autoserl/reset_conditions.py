"""Do a run's failed evaluation episodes start from harder resets than its successes?

Each evaluation episode resets from its own seed (``eval_episodes.csv``'s ``seed``), and the
simulated cell draws everything an episode starts with from that seed: where the arm settles at
home (the reset error, and the positional variation where it is on) and how the held object sits
in the hand (the grasp variation). :func:`reset_conditions` resets the run's env with each seed
and reads those draws back; :func:`contrast` sets the won episodes' draws against the failed
ones', per draw: the two means, how often a failure's value exceeds a success's (``P(f > s)``,
0.5 when the two are alike) and the two-sided Mann-Whitney U p-value. A policy that has learned
the task for some starts fails from the others, and a draw separates them; one whose failures
come from what happens along the way (the noise on its readings, contacts) shows none.

Only evaluations with both outcomes tell anything (:data:`MIN_EACH` wins and failures at least);
the draws are the same distribution in every evaluation, so the episodes of several evaluations,
or runs, are pooled. ``autoserl failures RUN --resets`` prints the contrast.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autoserl.failures import episode_groups
from autoserl.plots import read_run_config
from autoserl.pose import quat_to_rotvec, rotation_distance
from autoserl.tables import table_lines

__all__ = ["MIN_EACH", "ConditionContrast", "ResetCondition", "ResetContrast", "contrast",
           "matrix_lines", "reset_conditions", "reset_contrasts"]

#: an evaluation contributes its episodes when it has at least this many wins and failures
MIN_EACH = 5

#: a draw whose values span less than this is constant (a variation switched off) and left out
_NO_SPREAD = 1e-9


@dataclass(frozen=True)
class ResetCondition:
    """What one reset seed drew.

    Attributes:
        seed: the reset seed.
        start_offset_mm: the TCP position the arm settled at, minus the nominal reset pose's,
            base frame (mm); without a reset error it is the same small settling offset for
            every seed.
        start_rotation_deg: the angle between the start and the nominal orientation (degrees).
        grasp_offset_mm: the held object's offset from its nominal seat in the TCP frame (mm);
            ``None`` where the env has no grasp variation.
        grasp_rotation_deg: that offset's rotation vector, TCP frame (degrees); ``None`` with it.
    """

    seed: int
    start_offset_mm: tuple[float, float, float]
    start_rotation_deg: float
    grasp_offset_mm: tuple[float, float, float] | None
    grasp_rotation_deg: tuple[float, float, float] | None


def reset_conditions(env: Any, seeds: Iterable[int]) -> list[ResetCondition]:
    """Reset ``env`` with each seed and read back what it drew (see :class:`ResetCondition`).

    ``env`` keeps the DESIGN.md contract and exposes, on ``env.unwrapped``, ``reset_pose`` (the
    nominal start), ``start_pose`` (this episode's) and, where the held object's seat varies,
    ``grasp_offset``: the benchmark's insertion and hanging envs do.

    Raises:
        ValueError: an env without ``reset_pose`` and ``start_pose``.
    """
    base = env.unwrapped
    if not (hasattr(base, "reset_pose") and hasattr(base, "start_pose")):
        raise ValueError(f"{type(base).__name__} does not expose reset_pose and start_pose: its "
                         f"resets' draws cannot be read back")
    out = []
    for seed in seeds:
        env.reset(seed=int(seed))
        nominal, start = np.asarray(base.reset_pose), np.asarray(base.start_pose)
        grasp = getattr(base, "grasp_offset", None)
        out.append(ResetCondition(
            seed=int(seed),
            start_offset_mm=tuple(float(v) for v in (start[:3] - nominal[:3]) * 1e3),
            start_rotation_deg=float(np.degrees(rotation_distance(start, nominal))),
            grasp_offset_mm=None if grasp is None else tuple(float(v) for v in grasp[:3] * 1e3),
            grasp_rotation_deg=None if grasp is None else tuple(
                float(v) for v in np.degrees(quat_to_rotvec(grasp[3:])))))
    return out


def _draws() -> list[tuple[str, str, Callable[[ResetCondition], float | None]]]:
    """(name, unit, value) of each draw a contrast compares, signed and, per axis, absolute."""
    draws: list[tuple[str, str, Callable[[ResetCondition], float | None]]] = []
    for i, axis in enumerate("xyz"):
        draws.append((f"start {axis}", "mm", lambda c, i=i: c.start_offset_mm[i]))
        draws.append((f"abs(start {axis})", "mm", lambda c, i=i: abs(c.start_offset_mm[i])))
    draws.append(("start rotation", "deg", lambda c: c.start_rotation_deg))
    for i, axis in enumerate("xyz"):
        draws.append((f"grasp {axis}", "mm", lambda c, i=i: None if c.grasp_offset_mm is None
                      else c.grasp_offset_mm[i]))
        draws.append((f"abs(grasp {axis})", "mm", lambda c, i=i: None if c.grasp_offset_mm is None
                      else abs(c.grasp_offset_mm[i])))
    for i, axis in enumerate("xyz"):
        draws.append((f"grasp rotation {axis}", "deg",
                      lambda c, i=i: None if c.grasp_rotation_deg is None
                      else c.grasp_rotation_deg[i]))
        draws.append((f"abs(grasp rotation {axis})", "deg",
                      lambda c, i=i: None if c.grasp_rotation_deg is None
                      else abs(c.grasp_rotation_deg[i])))
    return draws


@dataclass(frozen=True)
class ConditionContrast:
    """One draw, the won episodes' against the failed ones'.

    Attributes:
        name: the draw (``"start x"``, ``"abs(grasp x)"``, ...).
        unit: ``"mm"`` or ``"deg"``.
        wins_mean, failures_mean: its mean over the won and over the failed episodes.
        p_fail_greater: how often a failed episode's value exceeds a won one's (ties count
            half): the Mann-Whitney U of the failures over ``wins × failures``.
        p_value: the two-sided Mann-Whitney U test's.
    """

    name: str
    unit: str
    wins_mean: float
    failures_mean: float
    p_fail_greater: float
    p_value: float


def contrast(conditions: Sequence[ResetCondition],
             success: Sequence[bool]) -> list[ConditionContrast]:
    """:class:`ConditionContrast` per draw that varies, for episodes ``conditions`` with
    outcomes ``success``.

    Raises:
        ValueError: lengths that differ, or no won or no failed episode.
    """
    # scipy here, not at the top: the CLI imports MIN_EACH for its --resets-min-each default
    from scipy.stats import mannwhitneyu

    if len(conditions) != len(success):
        raise ValueError(f"{len(conditions)} reset conditions for {len(success)} outcomes")
    won = np.asarray(success, dtype=bool)
    if won.all() or not won.any():
        raise ValueError("a contrast needs won and failed episodes; these are all "
                         + ("won" if won.all() else "failed"))
    out = []
    for name, unit, value in _draws():
        values = [value(c) for c in conditions]
        if any(v is None for v in values):
            continue
        v = np.asarray(values, dtype=np.float64)
        if np.ptp(v) < _NO_SPREAD:
            continue
        fails, wins = v[~won], v[won]
        u = mannwhitneyu(fails, wins, alternative="two-sided")
        out.append(ConditionContrast(
            name=name, unit=unit, wins_mean=float(wins.mean()), failures_mean=float(fails.mean()),
            p_fail_greater=float(u.statistic) / (len(fails) * len(wins)),
            p_value=float(u.pvalue)))
    return out


@dataclass
class ResetContrast:
    """The reset contrast of one run (or of several pooled): which evaluations went in, how
    many episodes won and failed, and one :class:`ConditionContrast` per draw."""

    source: str
    task: str | None
    evaluations: list[tuple[str, int | None, int, int]]  # (source, step, wins, episodes)
    wins: int
    failures: int
    contrasts: list[ConditionContrast]
    min_each: int = MIN_EACH

    def title(self) -> str:
        task = f" ({self.task})" if self.task else ""
        return (f"{self.source}{task}: the resets of won and failed evaluation episodes "
                f"({self.wins} won, {self.failures} failed, from {len(self.evaluations)} "
                f"evaluation{'s' * (len(self.evaluations) != 1)} with at least "
                f"{self.min_each} of each)")

    def lines(self, markdown: bool = False) -> list[str]:
        if not self.contrasts:
            return [self.title(), "  no evaluation has both outcomes often enough to contrast"
                    if not self.evaluations else "  no draw varies between these resets"]
        header = ["draw", "won, mean", "failed, mean", "P(failed > won)", "p (Mann-Whitney)"]
        body = [[c.name, f"{c.wins_mean:+.3f} {c.unit}", f"{c.failures_mean:+.3f} {c.unit}",
                 f"{c.p_fail_greater:.2f}", f"{c.p_value:.3g}"] for c in self.contrasts]
        return table_lines(self.title(), header, body, markdown)

    def to_dict(self) -> dict:
        return {"source": self.source, "task": self.task, "wins": self.wins,
                "failures": self.failures, "min_each": self.min_each,
                "evaluations": [{"source": s, "step": st, "wins": w, "episodes": n}
                                for s, st, w, n in self.evaluations],
                "contrasts": [asdict(c) for c in self.contrasts]}


def _run_env_factory() -> Callable[[dict], Any]:
    """Build (once per distinct cell) the env a run config describes, in state mode: the
    resets' draws do not depend on rendering."""
    from autoserl import tasks

    cache: dict[str, Any] = {}

    def env_of(config: dict) -> Any:
        if config.get("robot"):
            raise ValueError("a robot run's resets happened in the real cell and were not "
                             "recorded; --resets reads simulated runs only")
        if "task" not in config:
            raise ValueError("the run directory has no run_config.json naming its task")
        kwargs = {**tasks.run_env_kwargs(config), "obs_mode": "state"}
        key = json.dumps([config["task"], kwargs], sort_keys=True, default=str)
        if key not in cache:
            cache[key] = tasks.make_env(config["task"], **kwargs)
        return cache[key]

    return env_of


@dataclass
class _Episodes:
    """The qualifying evaluations' episodes of one source: their draws and outcomes."""

    source: str
    task: str | None
    conditions: list[ResetCondition]
    success: list[bool]
    evaluations: list[tuple[str, int | None, int, int]]

    def contrast(self, min_each: int) -> ResetContrast:
        return ResetContrast(
            source=self.source, task=self.task, evaluations=self.evaluations,
            wins=sum(self.success), failures=len(self.success) - sum(self.success),
            contrasts=contrast(self.conditions, self.success) if self.evaluations else [],
            min_each=min_each)


def _episodes(source: Path, env_of: Callable[[dict], Any], min_each: int) -> _Episodes:
    config = read_run_config(source if source.is_dir() else source.parent)
    out = _Episodes(source.name, config.get("task"), [], [], [])
    for step, rows in episode_groups(source, ("seed", "success")):
        won = [bool(int(r["success"])) for r in rows]
        if sum(won) < min_each or len(won) - sum(won) < min_each:
            continue
        out.conditions += reset_conditions(env_of(config), (int(r["seed"]) for r in rows))
        out.success += won
        out.evaluations.append((source.name, step, sum(won), len(won)))
    return out


def reset_contrasts(sources: Sequence[str | Path], min_each: int = MIN_EACH
                    ) -> tuple[list[ResetContrast], ResetContrast]:
    """The reset contrast of each of ``sources`` (run directories, or episode tables inside
    one) over its evaluations with at least ``min_each`` wins and failures, and of all of them
    pooled; each source's resets are drawn in the env its run config describes.

    Pooling suits a draw whose effect has one direction in every run; a policy that handles
    one sign of a draw worse than the other, a different sign in another run, shows it per run
    and not pooled.

    Raises:
        ValueError: ``min_each`` below 1, sources of different tasks, a source without an
            episode table, or one whose resets cannot be drawn again (a robot run, no run
            config).
    """
    if min_each < 1:
        raise ValueError(f"min_each must be at least 1, got {min_each}")
    env_of = _run_env_factory()
    each = [_episodes(Path(s), env_of, min_each) for s in sources]
    tasks_seen = {e.task for e in each if e.evaluations}
    if len(tasks_seen) > 1:
        raise ValueError(f"--resets pools one task's runs; these are of {sorted(tasks_seen)}")
    pooled = _Episodes(
        source=each[0].source if len(each) == 1 else f"{len(each)} runs",
        task=next(iter(tasks_seen), None),
        conditions=[c for e in each for c in e.conditions],
        success=[s for e in each for s in e.success],
        evaluations=[v for e in each for v in e.evaluations])
    return [e.contrast(min_each) for e in each], pooled.contrast(min_each)


def matrix_lines(contrasts: Sequence[ResetContrast], markdown: bool = False) -> list[str]:
    """One row per source and one column per draw: ``P(failed > won)``, starred where the
    two-sided p-value passes 5 % corrected for the draws compared (Bonferroni), and a last row
    counting the sources where each draw passes 5 % uncorrected."""
    names = list(dict.fromkeys(c.name for r in contrasts for c in r.contrasts))
    if not names:
        return ["no source has an evaluation with both outcomes often enough to contrast"]
    level = 0.05 / len(names)
    body = []
    for r in contrasts:
        cells = {c.name: f"{c.p_fail_greater:.2f}{'*' if c.p_value < level else ''}"
                 for c in r.contrasts}
        body.append([r.source, f"{r.wins}/{r.wins + r.failures}",
                     *(cells.get(n, "–") for n in names)])
    counted = [r for r in contrasts if r.contrasts]
    body.append([f"p < 0.05 in (of {len(counted)})", "",
                 *(str(sum(c.p_value < 0.05 for r in counted for c in r.contrasts
                           if c.name == n)) for n in names)])
    title = (f"P(failed > won) per run and draw (0.5: alike; * p < {level:.2g}, 5 % over "
             f"{len(names)} draws)")
    return table_lines(title, ["run", "won", *names], body, markdown)
