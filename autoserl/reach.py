"""Where a run's interventions could not reach the policy, read from its step log (``steps.csv``).

The sliding window pulls only toward a window point that lies ahead (paper §3.3: the angle between
the demo's tangent at ``cpoint`` and the vector to ``pipoint`` at most 90°), and the paper's
recovery starts only at a ``cpoint`` inside ``[rp0, rp1]``. A policy that strays beside the
demo's end — a part pushed down next to the port — is out of reach of both: every window point
lies behind it and ``cpoint`` is past ``rp1``. ``autoserl reach RUN`` replays the window's rule
at every step the policy took while the interventions were on (from the logged TCP position; the
window's start is the policy's steps so far in the episode, as in
:class:`~autoserl.intervention.window.SlidingWindow`) and counts, per stretch of env steps:

- strayed: the nearest window point was farther than ``th2``;
- behind: of those, the direction check discarded the pull;
- past rp1: of those, ``cpoint`` lay past ``rp1``, where the paper's rule starts no recovery;
- touching: of those, the step ended touching the clutter.

It also counts the recoveries, and those that started at a ``cpoint`` past ``rp1``: only
``InterventionConfig.recover_off_path`` starts those. A step the controller spent waiting after
a failed plan counts as the window would have judged it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from autoserl import tasks
from autoserl.contacts import read_step_log_until
from autoserl.intervention.config import InterventionConfig
from autoserl.intervention.reference import Reference
from autoserl.intervention.window import SlidingWindow
from autoserl.plots import read_rows, read_run_config
from autoserl.tables import StretchReport, run_title

HEADER = ["steps", "policy steps, interventions on", "strayed past th2", "window pull discarded",
          "of them past rp1", "of them touching", "recoveries", "started past rp1"]


@dataclass(frozen=True)
class ReachTally:
    """The env steps ``first``…``last`` of one run (see the module's docstring for the counts)."""

    first: int
    last: int
    policy_steps: int
    strayed: int
    behind: int
    past_rp1: int
    touching: int
    recoveries: int
    recoveries_past_rp1: int

    def cells(self) -> list[str]:
        counts = (self.policy_steps, self.strayed, self.behind, self.past_rp1, self.touching,
                  self.recoveries, self.recoveries_past_rp1)
        return [f"{self.first}–{self.last}", *(str(v) for v in counts)]


@dataclass
class RunReach(StretchReport):
    """The reach tallies of one run: one per stretch of ``bin`` env steps, and the total."""

    tallies: list[ReachTally]
    total: ReachTally
    #: the last env step with the interventions on (termination's step), ``None``: never off
    terminated_at: int | None = None
    header: ClassVar[Sequence[str]] = HEADER

    def title(self) -> str:
        off = ("" if self.terminated_at is None
               else f", interventions off after step {self.terminated_at}")
        return run_title(self.source, self.task, self.seed,
                         f"policy steps out of the interventions' reach{off}")


def _classify(rows: Sequence[dict[str, str]], reference: Reference, th2: float,
              last_active: int | None) -> list[tuple[int, str]]:
    """``(step, how far the window's rule reached)`` for each policy step with the interventions
    on: ``"near"``, ``"pulled"``, ``"behind"``, ``"past rp1"`` or ``"touching"`` (the last two
    are both behind and past rp1)."""
    out: list[tuple[int, str]] = []
    episode, policy_steps = None, 0
    window = SlidingWindow(reference, reference.rp1 - reference.rp0)
    for row in rows:
        step = int(row["step"])
        if last_active is not None and step > last_active:
            break
        if row["episode"] != episode:
            episode, policy_steps = row["episode"], 0
        if row["actor"] != "policy":
            continue
        policy_steps += 1  # the window advanced after this step: the next decision sees it
        window.start = min(policy_steps, len(reference) - 1)
        position = np.array([float(row[k]) for k in ("x", "y", "z")])
        cpoint = reference.nearest(position)
        pull, _, distance = window.should_intervene(position, cpoint, th2)
        if distance <= th2:
            how = "near"
        elif pull:
            how = "pulled"
        elif cpoint <= reference.rp1:
            how = "behind"
        else:
            how = "touching" if row["clutter_contact"] == "1" else "past rp1"
        out.append((step, how))
    return out


def _tally(steps: Sequence[tuple[int, str]], recoveries: Sequence[tuple[int, bool]],
           first: int, last: int) -> ReachTally:
    """``recoveries``: ``(env step it started, whether past rp1)``."""
    hows = [h for s, h in steps if first <= s <= last]
    return ReachTally(
        first=first, last=last, policy_steps=len(hows),
        strayed=sum(h != "near" for h in hows),
        behind=sum(h in ("behind", "past rp1", "touching") for h in hows),
        past_rp1=sum(h in ("past rp1", "touching") for h in hows),
        touching=sum(h == "touching" for h in hows),
        recoveries=sum(first <= s <= last for s, _ in recoveries),
        recoveries_past_rp1=sum(first <= s <= last and p for s, p in recoveries))


def run_reach(run_dir: str | Path, until: int | None = None, bin_steps: int = 1000) -> RunReach:
    """Tally an AutoSERL run's ``steps.csv`` to step ``until`` (default: all of it) in stretches
    of ``bin_steps`` env steps."""
    run_dir = Path(run_dir)
    rows = read_step_log_until(run_dir, until, bin_steps)
    config = read_run_config(run_dir)
    if config.get("interventions") is None:
        raise ValueError(f"{run_dir} ran without interventions (method "
                         f"{config.get('method', '?')!r}): pass an AutoSERL run directory")
    th2 = InterventionConfig(**config["interventions"]).th2
    reference = Reference(tasks.run_demos(config, obs_mode="state")[0])
    episodes = read_rows(run_dir / "episodes.csv")
    terminated_at = next((int(r["step"]) for r in episodes if r["interventions_active"] == "0"),
                         None)
    steps = _classify(rows, reference, th2, terminated_at)
    end = int(rows[-1]["step"]) if rows else 0
    # a recovery row names its episode and its first step in it (``start``, from 0)
    env_step = {(r["episode"], int(r["t"])): int(r["step"]) for r in rows}
    recoveries = [(env_step[key], bool(r["demo_start"]) and int(r["demo_start"]) > reference.rp1)
                  for r in read_rows(run_dir / "interventions.csv")
                  if r["kind"] == "recovery"
                  and (key := (r["episode"], int(r["start"]) + 1)) in env_step]
    tallies = [_tally(steps, recoveries, k * bin_steps + 1, min((k + 1) * bin_steps, end))
               for k in range((end + bin_steps - 1) // bin_steps)]
    return RunReach(source=run_dir.name, task=config.get("task"),
                    seed=config.get("train", {}).get("seed"), terminated_at=terminated_at,
                    tallies=tallies, total=_tally(steps, recoveries, 1 if rows else 0, end))
