"""What a training run came to, read from its CSV logs: the evaluations, the first full
success (and, given an env-step budget, whether it came within it), whether the run held it
afterwards, when intervention termination fired and how many training episodes the policy
won after it, how many steps the interventions took (and whether they went to the demo buffer),
and, from a ``steps.csv`` step log, who acted on the steps that earned the reward.

These are the questions the issue's acceptance asks of every run (50/50 within a budget; once
at 50/50, at or above 45/50 in every later evaluation), answered the same way for every run
instead of read off the CSVs by hand. ``autoserl summary RUN [RUN ...]`` prints them, and for
several runs of one task and method, how many of them did each (:func:`group_totals`): the
acceptance asks "over three seeds", and a seed fixes one run only on one machine's kernels.
Runs of one task and method that were trained with different settings (``l_term 10`` beside
``l_term 50``) are counted apart, each group named by the settings that set it apart.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from autoserl.plots import (
    check_budget,
    read_rows,
    read_run_config,
    run_settings,
    termination_index,
)


@dataclass(frozen=True)
class Evaluation:
    step: int
    successes: int
    episodes: int

    @property
    def rate(self) -> float:
        return self.successes / max(1, self.episodes)

    def __str__(self) -> str:
        return f"{self.step}: {self.successes}/{self.episodes}"


@dataclass
class RunSummary:
    """One run directory's outcome. ``hold`` is the success rate a run must keep in every
    evaluation after its first full success (the acceptance's 45/50 = 0.9)."""

    run_dir: str
    task: str
    method: str
    seed: int | None
    #: the last env step any of the run's logs reached
    last_step: int
    hold: float
    #: env-step budget the acceptance sets (5,000); ``None`` leaves the budget line out
    budget: int | None = None
    evaluations: list[Evaluation] = field(default_factory=list)
    first_full: Evaluation | None = None
    #: evaluations after ``first_full`` (empty when it never came or was the last one)
    after_full: list[Evaluation] = field(default_factory=list)
    termination_step: int | None = None
    termination_episode: int | None = None
    training_episodes: int = 0
    training_wins: int = 0
    episodes_after_termination: int = 0
    wins_after_termination: int = 0
    #: training steps the interventions took, all and by kind (``episodes.csv``)
    intervention_steps: int = 0
    window_steps: int = 0
    recovery_steps: int = 0
    #: training steps that earned a reward, by who acted (``policy``, ``window``,
    #: ``recovery``); ``None`` when the run kept no ``steps.csv`` (``--log-steps``)
    rewarded_steps: dict[str, int] | None = None
    #: what the run was trained and judged with: ``run_config.json`` flattened to dotted keys
    #: (``interventions.l_term``) with JSON values, less :data:`NOT_SETTINGS`
    settings: dict[str, str] = field(default_factory=dict)

    @property
    def held(self) -> bool | None:
        """Whether every evaluation after the first full success kept ``hold``; ``None`` when
        no later evaluation exists to tell (never at full success, or only at the last one)."""
        if not self.after_full:
            return None
        return all(e.rate >= self.hold for e in self.after_full)

    @property
    def within_budget(self) -> list[Evaluation]:
        """The evaluations at or before ``budget`` env steps (all of them without a budget)."""
        return [e for e in self.evaluations if self.budget is None or e.step <= self.budget]

    @property
    def best_within_budget(self) -> Evaluation | None:
        """The highest success rate within the budget, the earliest of equal ones."""
        return max(self.within_budget, key=lambda e: (e.rate, -e.step), default=None)

    @property
    def full_within_budget(self) -> bool:
        """Whether an evaluation within the budget was a full success."""
        best = self.best_within_budget
        return best is not None and best.successes == best.episodes > 0

    def budget_verdict(self) -> str:
        best = self.best_within_budget
        if best is None:
            return "no evaluation yet"
        # the earliest of the best is the first full success whenever one came within budget
        if self.full_within_budget:
            return f"full success at step {best.step}"
        return f"no full success; best {best} (last {self.within_budget[-1]})"

    def stability(self) -> str:
        if self.first_full is None:
            return "never at full success"
        if self.held is None:
            return f"full success at step {self.first_full.step}, no later evaluation"
        low = min(self.after_full, key=lambda e: e.rate)
        later = len(self.after_full)
        if self.held:
            return (f"held: {later} later evaluation{'s' * (later != 1)}, lowest "
                    f"{low.successes}/{low.episodes}")
        return (f"fell below {self.hold:.0%}: {low.successes}/{low.episodes} at step {low.step}"
                f" ({later} later evaluation{'s' * (later != 1)})")

    def lines(self) -> list[str]:
        seed = f", seed {self.seed}" if self.seed is not None else ""
        out = [f"{self.run_dir}: {self.task}, {self.method}{seed}, logged to step {self.last_step}"]
        evals = " · ".join(str(e) for e in self.evaluations) or "none yet"
        out.append(f"  evaluations       {evals}")
        first = (f"step {self.first_full.step}" if self.first_full else "not reached")
        out.append(f"  first full        {first}")
        out.append(f"  after it          {self.stability()}")
        if self.budget is not None:
            out.append(f"  within {self.budget:<10} {self.budget_verdict()}")
        out.append(f"  training wins     {self.training_wins} of {self.training_episodes}")
        if self.termination_step is not None:
            out.append(f"  termination       step {self.termination_step} (episode "
                       f"{self.termination_episode}); won {self.wins_after_termination} of "
                       f"{self.episodes_after_termination} training episodes after it")
        elif self.method == "autoserl":
            out.append("  termination       not fired")
        if self.method == "autoserl":
            where = ("the demo buffer too" if self.settings.get("interventions.demo_buffer",
                                                                  "true") == "true"
                     else "the replay buffer only")
            out.append(f"  interventions     {self.intervention_steps} steps (window "
                       f"{self.window_steps}, recovery {self.recovery_steps}), to {where}")
        if self.rewarded_steps is not None:
            by = ", ".join(f"{actor} {n}" for actor, n in self.rewarded_steps.items())
            out.append(f"  rewarded steps    {sum(self.rewarded_steps.values())} ({by})")
        return out

    def to_dict(self) -> dict:
        best = self.best_within_budget
        return {**asdict(self), "held": self.held,
                "best_within_budget": asdict(best) if best else None}


#: run_config keys that do not change what a run learns or how it is judged: the seed (runs of
#: several seeds are what the totals count), how far it was followed, and its logging
NOT_SETTINGS = frozenset({"train.seed", "train.total_steps", "train.progress", "train.log_every",
                          "train.checkpoint_every", "train.log_steps"})


def summarize_run(run_dir: str | Path, hold: float = 0.9,
                  budget: int | None = None) -> RunSummary:
    """Read ``run_dir``'s ``evaluations.csv``, ``episodes.csv`` and ``run_config.json``.

    An evaluation counts as full success only at ``k == n``; a screening evaluation of fewer
    episodes (``--eval-screen``) counts like any other, by its rate."""
    if not 0.0 < hold <= 1.0:
        raise ValueError(f"hold must be a success rate in (0, 1], got {hold}")
    check_budget(budget)
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ValueError(f"{run_dir} is not a directory: pass a run directory of `autoserl "
                         "train`")
    episodes = read_rows(run_dir / "episodes.csv")
    if not episodes:
        raise ValueError(f"{run_dir} has no episodes.csv rows: is it a training run directory, "
                         "and has its first episode ended?")
    config = read_run_config(run_dir)
    evals = [Evaluation(int(r["step"]), int(r["successes"]), int(r["episodes"]))
             for r in read_rows(run_dir / "evaluations.csv")]
    summary = RunSummary(
        run_dir=str(run_dir), task=config.get("task", "?"), method=config.get("method", "?"),
        seed=config.get("train", {}).get("seed"), hold=hold, budget=budget, evaluations=evals,
        settings={key: json.dumps(value) for key, value in run_settings(config).items()
                  if key not in NOT_SETTINGS},
        last_step=max([int(r["step"]) for r in episodes] + [e.step for e in evals]
                      + [int(r["step"]) for r in read_rows(run_dir / "learner.csv")]))
    for i, e in enumerate(evals):
        if e.successes == e.episodes > 0:
            summary.first_full, summary.after_full = e, evals[i + 1:]
            break
    summary.training_episodes = len(episodes)
    for name in ("intervention_steps", "window_steps", "recovery_steps"):
        setattr(summary, name, sum(int(r.get(name) or 0) for r in episodes))
    if (run_dir / "steps.csv").is_file():
        rewarded = {"policy": 0, "window": 0, "recovery": 0}
        for r in read_rows(run_dir / "steps.csv"):
            if float(r["reward"]) > 0:
                rewarded[r["actor"]] = rewarded.get(r["actor"], 0) + 1
        summary.rewarded_steps = rewarded if summary.method == "autoserl" else {
            "policy": rewarded["policy"]}
    summary.training_wins = sum(r["success"] == "1" for r in episodes)
    fired = termination_index(episodes)
    if fired is not None and summary.method == "autoserl":
        later = episodes[fired + 1:]
        summary.termination_step = int(episodes[fired]["step"])
        summary.termination_episode = int(episodes[fired]["episode"])
        summary.episodes_after_termination = len(later)
        summary.wins_after_termination = sum(r["success"] == "1" for r in later)
    return summary


@dataclass
class Totals:
    """Several runs of one task and method counted together: how many reached full success (and
    within the budget), and how many of those with a later evaluation held it. ``settings``
    are the values that set these runs apart from the other runs of the same task and method
    that were summarized with them (empty when all were trained alike)."""

    task: str
    method: str
    runs: list[RunSummary]
    settings: dict[str, str] = field(default_factory=dict)

    @property
    def label(self) -> str:
        """The task, the method and the settings that set this group apart."""
        apart = ", ".join(f"{k} {v}" for k, v in self.settings.items())
        return f"{self.task}, {self.method}{f' ({apart})' if apart else ''}"

    def lines(self) -> list[str]:
        n = len(self.runs)
        seeds = ", ".join("?" if r.seed is None else str(r.seed) for r in self.runs)
        out = [f"{self.label}: {n} run{'s' * (n != 1)} (seed{'s' * (n != 1)} {seeds})"]
        full = sorted(r.first_full.step for r in self.runs if r.first_full is not None)
        steps = (f" (at step{'s' * (len(full) != 1)} {', '.join(map(str, full))})"
                 if full else "")
        out.append(f"  full success      {len(full)} of {n}{steps}")
        for budget in sorted({r.budget for r in self.runs if r.budget is not None}):
            judged = [r for r in self.runs if r.budget == budget]
            reached = sum(r.full_within_budget for r in judged)
            line = f"  within {budget:<10} {reached} of {len(judged)}"
            bests = [(r.best_within_budget, r) for r in judged if r.best_within_budget]
            if bests:
                best, run = max(bests, key=lambda b: (b[0].rate, -b[0].step))
                seed = "" if run.seed is None else f"seed {run.seed}, "
                line += f"; best {best.successes}/{best.episodes} ({seed}step {best.step})"
            out.append(line)
        if full:
            told = [r for r in self.runs if r.held is not None]
            held = (f"{sum(bool(r.held) for r in told)} of {len(told)} with a later evaluation"
                    if told else "no run has an evaluation after its first full success")
            out.append(f"  held after it     {held}")
        return out


def group_totals(summaries: Sequence[RunSummary]) -> list[Totals]:
    """The runs grouped by task and method, in the order each pair first appears; within a pair,
    by the settings whose values differ between its runs, so that runs trained differently are
    never counted as seeds of one configuration. A setting one run records and another does not
    (an env option set in one run only, or a run config of older code) differs too, shown as
    ``–`` where it is missing: two runs are counted together only when nothing tells them
    apart."""
    pairs: dict[tuple[str, str], list[RunSummary]] = {}
    for s in summaries:
        pairs.setdefault((s.task, s.method), []).append(s)
    totals = []
    for (task, method), runs in pairs.items():
        keys = set().union(*(r.settings for r in runs))
        apart = sorted(k for k in keys if len({r.settings.get(k, "–") for r in runs}) > 1)
        groups: dict[tuple[str, ...], list[RunSummary]] = {}
        for r in runs:
            groups.setdefault(tuple(r.settings.get(k, "–") for k in apart), []).append(r)
        totals += [Totals(task, method, group, dict(zip(apart, values)))
                   for values, group in groups.items()]
    return totals


def totals_lines(summaries: Sequence[RunSummary]) -> list[str]:
    """The ``totals`` block ``autoserl summary`` prints after several runs."""
    return ["totals"] + ["  " + line for t in group_totals(summaries) for line in t.lines()]
