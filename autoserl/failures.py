"""How a run's failed evaluation episodes ended, read from per-episode evaluation rows.

A success rate says how many episodes failed, not how: a policy that has not learned the
approach ends its failures beside the target (for insertion, off the port's axis, often in the
clutter), one that has learned it ends them as near misses (on the axis, jammed or sitting on
the entry face, pressing). The mean final progress cannot tell the two apart, since depth is
measured along the port's axis wherever the plug is. ``autoserl failures RUN`` tallies, per
evaluation, the failed episodes of ``eval_episodes.csv`` (or of a replay's
``autoserl eval --episodes-csv`` table): where they ended, whether they touched the clutter and
whether they went into the opening and whether they sat still at the end.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from autoserl.plots import read_rows, read_run_config
from autoserl.tables import number_cell, run_title, table_lines

#: a failed episode that ended within this lateral offset (m) of the target's axis ended at
#: the opening (a USB shell's footprint is 12 × 4.5 mm): a near miss, not a search beside it
NEAR_AXIS = 0.002

#: a failed episode whose last this-many steps kept one progress (``stalled_steps``) sat still:
#: jammed or pressing on a face, not still searching
STALLED_STEPS = 50

#: a failed episode near the axis whose final insertion progress (depth along the target's
#: axis, m) is at least this went into the opening: jammed or short of full depth, not sitting
#: on the entry face. (Off the axis the depth says nothing: beside a port it is the plug's
#: height below the entry face's plane.)
WENT_IN = 0.001

#: the columns :func:`read_failures` needs in an episode table
REQUIRED_COLUMNS = ("success", "final_progress", "lateral_offset", "stalled_steps",
                    "contact_force", "clutter_contacts")


@dataclass(frozen=True)
class FailureCriteria:
    """The thresholds that sort a failed episode: near the axis, gone in, sat still."""

    #: lateral offset (m) under which a failure ended at the opening
    near_axis: float = NEAR_AXIS
    #: final steps with one progress from which a failure sat still
    stalled_steps: int = STALLED_STEPS
    #: depth (m) from which a failure near the axis went into the opening
    went_in: float = WENT_IN

    def header(self) -> list[str]:
        return ["step", "failed", "lateral offset at the end, median (range)",
                f"near the axis (< {self.near_axis * 1000:g} mm)",
                f"of them gone in (≥ {self.went_in * 1000:g} mm)",
                "touched the clutter", f"sat still (≥ {self.stalled_steps} steps)",
                "contact force, median"]


@dataclass(frozen=True)
class FailureTally:
    """The failed episodes of one evaluation (``step`` ``None`` for a replay table, which
    holds one evaluation's episodes and no step)."""

    step: int | None
    episodes: int
    failed: int
    #: lateral offsets (m) of the failed episodes at their end, for those that report one
    lateral_offsets: tuple[float, ...]
    near_axis: int
    #: of the ``near_axis`` ones, those that ended at least ``went_in`` deep
    went_in: int
    clutter: int
    stalled: int
    #: median contact force (N) at the end of the failed episodes; ``None`` when none reports it
    median_force: float | None

    @property
    def median_lateral_offset(self) -> float | None:
        return statistics.median(self.lateral_offsets) if self.lateral_offsets else None

    def offset_text(self) -> str:
        """``"median (min–max)"`` in mm, or ``"–"`` with no offsets to show."""
        if not self.lateral_offsets:
            return "–"
        return (f"{self.median_lateral_offset * 1000:.1f} mm "
                f"({min(self.lateral_offsets) * 1000:.1f}–{max(self.lateral_offsets) * 1000:.1f})")

    def cells(self) -> list[str]:
        force = "–" if self.median_force is None else f"{self.median_force:.1f} N"
        step = "replay" if self.step is None else str(self.step)
        return [step, f"{self.failed} of {self.episodes}", self.offset_text(),
                str(self.near_axis), str(self.went_in), str(self.clutter), str(self.stalled),
                force]


def _number(row: dict[str, str], key: str) -> float | None:
    return number_cell(row[key])


def tally(rows: Sequence[dict[str, str]], step: int | None = None,
          criteria: FailureCriteria = FailureCriteria()) -> FailureTally:
    """The :class:`FailureTally` of one evaluation's episode rows."""
    failed = [r for r in rows if not int(r["success"])]
    with_offset = [(r, v) for r in failed if (v := _number(r, "lateral_offset")) is not None]
    offsets = [v for _, v in with_offset]
    near = [r for r, v in with_offset if v < criteria.near_axis]
    depths = [v for v in (_number(r, "final_progress") for r in near) if v is not None]
    forces = [v for v in (_number(r, "contact_force") for r in failed) if v is not None]
    return FailureTally(
        step=step, episodes=len(rows), failed=len(failed), lateral_offsets=tuple(offsets),
        near_axis=len(near),
        went_in=sum(v >= criteria.went_in for v in depths),
        clutter=sum(int(r["clutter_contacts"]) > 0 for r in failed),
        stalled=sum(int(r["stalled_steps"]) >= criteria.stalled_steps for r in failed),
        median_force=statistics.median(forces) if forces else None)


def episode_groups(path: str | Path, required: Sequence[str] = REQUIRED_COLUMNS
                   ) -> list[tuple[int | None, list[dict[str, str]]]]:
    """The per-episode rows of a run directory's ``eval_episodes.csv``, or of an episode table,
    by evaluation step: ``(step, rows)`` per evaluation, or one group with step ``None`` for a
    replay's table (it holds one evaluation and no step). ``required``: the columns the caller
    reads, named in the error when the table lacks them."""
    path = Path(path)
    table = path / "eval_episodes.csv" if path.is_dir() else path
    if not table.is_file():
        if path.is_dir():
            raise ValueError(
                f"{path} has no eval_episodes.csv: runs trained before per-episode evaluation "
                f"rows were logged have none. Replay one of its evaluations with `autoserl eval "
                f"{path} --index K --episodes-csv TABLE.csv` and pass TABLE.csv instead")
        raise ValueError(f"{path}: no such run directory or episode table")
    rows = read_rows(table)
    missing = [c for c in required if rows and c not in rows[0]]
    if missing:
        raise ValueError(f"{table} lacks the column(s) {', '.join(missing)}: pass an "
                         f"eval_episodes.csv or a table written by `autoserl eval "
                         f"--episodes-csv`")
    if not rows:
        return []
    if "step" not in rows[0]:
        return [(None, rows)]
    steps: dict[int, list[dict[str, str]]] = {}
    for row in rows:
        steps.setdefault(int(row["step"]), []).append(row)
    return list(steps.items())


def read_failures(path: str | Path,
                  criteria: FailureCriteria = FailureCriteria()) -> list[FailureTally]:
    """One :class:`FailureTally` per evaluation of a run directory's ``eval_episodes.csv``, or
    of an episode table file (a replay's, which gives one tally with ``step`` ``None``)."""
    return [tally(rows, step, criteria) for step, rows in episode_groups(path)]


@dataclass
class RunFailures:
    """The failure tallies of one run directory or episode table."""

    source: str
    task: str | None
    seed: int | None
    tallies: list[FailureTally]
    criteria: FailureCriteria = FailureCriteria()

    def title(self) -> str:
        return run_title(self.source, self.task, self.seed, "failed evaluation episodes")

    def lines(self, markdown: bool = False) -> list[str]:
        return table_lines(self.title(), self.criteria.header(),
                           [t.cells() for t in self.tallies], markdown)

    def to_dict(self) -> dict:
        return {"source": self.source, "task": self.task, "seed": self.seed,
                **asdict(self.criteria),
                "evaluations": [{**asdict(t), "median_lateral_offset": t.median_lateral_offset}
                                for t in self.tallies]}


def run_failures(path: str | Path,
                 criteria: FailureCriteria = FailureCriteria()) -> RunFailures:
    """:func:`read_failures` with the run's task and seed (from the run directory the table is
    in, where it has a ``run_config.json``)."""
    path = Path(path)
    config = read_run_config(path if path.is_dir() else path.parent)
    return RunFailures(source=path.name, task=config.get("task"),
                       seed=config.get("train", {}).get("seed"),
                       tallies=read_failures(path, criteria), criteria=criteria)
