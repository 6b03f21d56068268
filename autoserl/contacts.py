"""Where a run's training touched the clutter, read from its step log (``steps.csv``).

An evaluation says how the finished policy fails; it does not say what training went through.
With ``autoserl train --log-steps`` every env step is a row of ``steps.csv``: who acted (the
policy, the window, the recovery), the contact with the clutter around the target, the lateral
offset from the target's axis and the contact force. ``autoserl contacts RUN`` tallies them per
stretch of env steps (``--bin``, 1,000 by default): how many steps each actor took, how many of
them touched the clutter and whose they were, in how many unbroken bouts, how far off the axis
and how hard, and how many of the episodes that touched it were won anyway.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from autoserl.plots import read_rows, read_run_config
from autoserl.tables import StretchReport, number_cell, run_title

STEP_LOG = "steps.csv"
ACTORS = ("policy", "window", "recovery")
#: the columns :func:`read_step_log` needs
REQUIRED_COLUMNS = ("step", "episode", "t", "actor", "reward", "clutter_contact",
                    "lateral_offset", "contact_force")


@dataclass(frozen=True)
class ContactTally:
    """The env steps ``first``…``last`` of one run."""

    first: int
    last: int
    #: steps taken by each actor (``ACTORS`` order, then any other, e.g. a simulated human)
    acted: dict[str, int]
    #: of those, the steps that ended touching the clutter, by actor
    touching: dict[str, int]
    #: unbroken runs of touching steps within one episode, and the longest
    bouts: int
    longest_bout: int
    #: medians over the touching steps (m, N); ``None`` with no touching step
    median_lateral_offset: float | None
    median_force: float | None
    #: episodes with a touching step in this stretch, and how many of them were won
    episodes_touching: int
    episodes_touching_won: int
    #: whether the env reported clutter contact at all (the kinematic cell has no clutter)
    reported: bool = True

    @property
    def touching_steps(self) -> int:
        return sum(self.touching.values())

    def cells(self) -> list[str]:
        def split(counts: dict[str, int]) -> str:
            return " / ".join(str(counts.get(a, 0)) for a in ACTORS)

        steps = f"{self.first}–{self.last}"
        if not self.reported:
            return [steps, split(self.acted), *["–"] * (len(HEADER) - 2)]
        lateral = ("–" if self.median_lateral_offset is None
                   else f"{self.median_lateral_offset * 1000:.1f} mm")
        force = "–" if self.median_force is None else f"{self.median_force:.1f} N"
        return [steps, split(self.acted), str(self.touching_steps), split(self.touching),
                str(self.bouts), str(self.longest_bout), lateral, force,
                f"{self.episodes_touching} ({self.episodes_touching_won})"]


HEADER = ["steps", "acted: policy / window / recovery", "touching the clutter",
          "of them policy / window / recovery", "bouts", "longest bout", "lateral offset, median",
          "contact force, median", "episodes touching (won)"]


def tally(rows: Sequence[dict[str, str]], won: set[str], first: int, last: int) -> ContactTally:
    """The :class:`ContactTally` of the step rows of one stretch; ``won`` holds the episodes
    (as logged) that ended in success."""
    acted: dict[str, int] = {a: 0 for a in ACTORS}
    touching: dict[str, int] = {a: 0 for a in ACTORS}
    bouts, longest, current = 0, 0, 0
    previous: dict[str, str] | None = None
    lateral, force, episodes = [], [], set()
    for row in rows:
        actor = row["actor"]
        acted[actor] = acted.get(actor, 0) + 1
        touches = row["clutter_contact"] == "1"
        follows = (previous is not None and previous["episode"] == row["episode"]
                   and int(previous["t"]) + 1 == int(row["t"]))
        if touches:
            touching[actor] = touching.get(actor, 0) + 1
            current = current + 1 if (current and follows) else 1
            bouts += current == 1
            longest = max(longest, current)
            episodes.add(row["episode"])
            if (v := number_cell(row["lateral_offset"])) is not None:
                lateral.append(v)
            if (v := number_cell(row["contact_force"])) is not None:
                force.append(v)
        else:
            current = 0
        previous = row
    return ContactTally(
        first=first, last=last, acted=acted, touching=touching, bouts=bouts,
        longest_bout=longest,
        median_lateral_offset=statistics.median(lateral) if lateral else None,
        median_force=statistics.median(force) if force else None,
        episodes_touching=len(episodes), episodes_touching_won=len(episodes & won),
        reported=any(row["clutter_contact"] != "" for row in rows))


def read_step_log(run_dir: str | Path) -> list[dict[str, str]]:
    """The rows of a run directory's ``steps.csv``; ``ValueError`` says how to get one."""
    run_dir = Path(run_dir)
    path = run_dir / STEP_LOG
    if not run_dir.is_dir():
        raise ValueError(f"{run_dir}: no such run directory")
    if not path.is_file():
        raise ValueError(f"{run_dir} has no {STEP_LOG}: train with `autoserl train --log-steps` "
                         f"to log every env step")
    rows = read_rows(path)
    missing = [c for c in REQUIRED_COLUMNS if rows and c not in rows[0]]
    if missing:
        raise ValueError(f"{path} lacks the column(s) {', '.join(missing)}: pass a run "
                         f"directory whose steps.csv `autoserl train --log-steps` wrote")
    return rows


def read_step_log_until(run_dir: str | Path, until: int | None,
                        bin_steps: int) -> list[dict[str, str]]:
    """:func:`read_step_log`'s rows to step ``until`` (``None``: all), after checking the
    arguments of a report in stretches of ``bin_steps``."""
    if bin_steps < 1:
        raise ValueError(f"the stretch must be at least 1 env step, got {bin_steps}")
    if until is not None and until < 1:
        raise ValueError(f"until must be a positive env step, got {until}")
    rows = read_step_log(run_dir)
    return rows if until is None else [r for r in rows if int(r["step"]) <= until]


@dataclass
class RunContacts(StretchReport):
    """The contact tallies of one run: one per stretch of ``bin`` env steps, and the total."""

    tallies: list[ContactTally]
    total: ContactTally
    header: ClassVar[Sequence[str]] = HEADER

    def title(self) -> str:
        return run_title(self.source, self.task, self.seed, "training steps touching the clutter")


def run_contacts(run_dir: str | Path, until: int | None = None,
                 bin_steps: int = 1000) -> RunContacts:
    """Tally a run's ``steps.csv`` to step ``until`` (default: all of it) in stretches of
    ``bin_steps`` env steps."""
    run_dir = Path(run_dir)
    rows = read_step_log_until(run_dir, until, bin_steps)
    won = {r["episode"] for r in rows if float(r["reward"]) > 0}
    last = int(rows[-1]["step"]) if rows else 0
    stretches: dict[int, list[dict[str, str]]] = {}
    for row in rows:
        stretches.setdefault((int(row["step"]) - 1) // bin_steps, []).append(row)
    tallies = [tally(group, won, k * bin_steps + 1, min((k + 1) * bin_steps, last))
               for k, group in sorted(stretches.items())]
    config = read_run_config(run_dir)
    return RunContacts(source=run_dir.name, task=config.get("task"),
                       seed=config.get("train", {}).get("seed"), tallies=tallies,
                       total=tally(rows, won, 1 if rows else 0, last))
