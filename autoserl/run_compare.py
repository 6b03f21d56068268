"""Whether two training runs took the same path, read from their CSV logs.

A simulated run at a fixed pacing is reproducible bit for bit on one numerical path
(:mod:`autoserl.machine`), so a published run can be checked on another machine: train the same
config and seed, then compare the two run directories row by row. ``autoserl compare REFERENCE
RUN`` prints how far they agree and, where they part, the first log row and column that
differ, with the kernel levels each ran on.

Only rows logged before the shorter run's budget stopped it are compared: a run of 5,000 steps
ends with an evaluation at step 5,000 that a run of 8,000 never plays, and that is no
divergence. Two runs of one budget are compared to their last rows.
Timings (``wall_time``, steps per second) differ on every machine and are left out.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from autoserl.machine import MACHINE_LOG
from autoserl.plots import read_rows, read_run_config, run_settings

#: the logs compared, in the order a reader wants the first difference: what happened in the
#: episodes before what the learner logged
LOGS = ("episodes.csv", "interventions.csv", "evaluations.csv", "learner.csv")
#: logs compared when both runs wrote them from the same start (runs of older code wrote none,
#: and one resumed with newer code starts at a later evaluation), with the column that says it
OPTIONAL_LOGS = {"eval_episodes.csv": "evaluation"}
TIMING_COLUMNS = frozenset({"wall_time", "env_steps_per_s", "updates_per_s"})
#: settings that end or show a run without changing its path
PATH_NEUTRAL_SETTINGS = frozenset({"train.total_steps", "train.progress", "train.log_steps"})


@dataclass(frozen=True)
class Difference:
    """The first row of one log where the two runs differ."""

    log: str
    row: int  # 1-based data row of the log, as a spreadsheet counts below the header
    step: int
    column: str
    reference: str
    run: str

    def __str__(self) -> str:
        return (f"{self.log} row {self.row} (step {self.step}): {self.column} "
                f"{self.reference or '(none)'} in the reference, {self.run or '(none)'} here")


@dataclass
class RunComparison:
    """How far ``run`` followed ``reference``. ``rows`` counts, per log, the rows compared (both
    runs have them and both logged them before ``limit``)."""

    reference: str
    run: str
    #: rows at this env step or later are not compared: the shorter budget of the two, or one
    #: past the budget both runs had
    limit: int
    rows: dict[str, int] = field(default_factory=dict)
    #: the largest env step of a compared row that agreed
    agreed_to_step: int = 0
    difference: Difference | None = None
    #: ``(setting, reference value, run value)`` for every setting that differs
    settings: list[tuple[str, Any, Any]] = field(default_factory=list)
    reference_machines: list[str] = field(default_factory=list)
    run_machines: list[str] = field(default_factory=list)
    #: the code commits each run started or resumed with (``machine.jsonl``), where recorded
    reference_code: list[str] = field(default_factory=list)
    run_code: list[str] = field(default_factory=list)

    @property
    def same_path(self) -> bool:
        return self.difference is None and any(self.rows.values())

    def lines(self) -> list[str]:
        out = [f"{self.run} against {self.reference}"]
        for setting, ref, here in self.settings:
            out.append(f"  setting differs   {setting}: {ref!r} in the reference, {here!r} here")
        out.append(f"  reference ran on  {'; '.join(self.reference_machines) or 'not recorded'}")
        out.append(f"  this ran on       {'; '.join(self.run_machines) or 'not recorded'}")
        if self.reference_code or self.run_code:
            out.append(f"  reference code    {', '.join(self.reference_code) or 'not recorded'}")
            out.append(f"  this code         {', '.join(self.run_code) or 'not recorded'}")
        counted = ", ".join(f"{log.removesuffix('.csv')} {n}" for log, n in self.rows.items())
        out.append(f"  rows compared     {counted} (to step {self.limit - 1})")
        if self.difference is not None:
            agreed = (f"agree to step {self.agreed_to_step}, then part"
                      if self.agreed_to_step else "part from the first row")
            out.append(f"  verdict           another path: the runs {agreed}")
            out.append(f"  first difference  {self.difference}")
            ref_kernels = self._kernels(self.reference_machines)
            run_kernels = self._kernels(self.run_machines)
            if ref_kernels and run_kernels and ref_kernels != run_kernels:
                out.append("  note              the kernel levels differ: a seed fixes a run "
                           "only on one numerical path (autoserl.machine)")
        elif self.same_path:
            out.append(f"  verdict           the same path, every compared row equal to step "
                       f"{self.agreed_to_step}")
        else:
            out.append("  verdict           nothing to compare yet: no row logged by both runs")
        return out

    @staticmethod
    def _kernels(machines: list[str]) -> set[str]:
        return {m.rsplit(", ", 1)[-1] for m in machines}

    def to_dict(self) -> dict:
        return {**asdict(self), "same_path": self.same_path}


def _machine_entries(run_dir: Path) -> list[dict[str, Any]]:
    path = run_dir / MACHINE_LOG
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _machines(run_dir: Path) -> list[str]:
    """Each distinct machine a run started or resumed on, as ``cpu, kernel level``."""
    names = (f"{e.get('cpu') or '?'}, {e.get('torch_cpu_capability') or '?'}"
             for e in _machine_entries(run_dir))
    return list(dict.fromkeys(names))


def _code(run_dir: Path) -> list[str]:
    """Each distinct code commit a run started or resumed with (entries of older code name none)."""
    return list(dict.fromkeys(e["code"] for e in _machine_entries(run_dir) if e.get("code")))


def _run_dir(path: str | Path) -> Path:
    run_dir = Path(path)
    if not (run_dir / "episodes.csv").is_file():
        raise ValueError(f"{run_dir} has no episodes.csv: pass a run directory of `autoserl "
                         "train` whose first episode has ended")
    return run_dir


def _budget(run_dir: Path, config: dict) -> int:
    """The env-step budget a run was given; for a trainer built in code, without
    ``run_config.json``, the last step it logged (its final rows may be the budget's own)."""
    budget = config.get("train", {}).get("total_steps")
    if budget:
        return int(budget)
    return max(int(r["step"]) for log in LOGS for r in read_rows(run_dir / log))


def _optional_logs_to_compare(ref_dir: Path, run_dir: Path) -> list[str]:
    """The :data:`OPTIONAL_LOGS` both runs wrote from the same first row on. Where one started
    later, the logs compared before it (``evaluations.csv``) say whether the runs agree."""
    logs = []
    for log, start in OPTIONAL_LOGS.items():
        ref_rows, run_rows = read_rows(ref_dir / log), read_rows(run_dir / log)
        if ref_rows and run_rows and ref_rows[0].get(start) == run_rows[0].get(start):
            logs.append(log)
    return logs


def compare_runs(reference: str | Path, run: str | Path) -> RunComparison:
    """Compare ``run``'s logs with ``reference``'s row by row, timings left out."""
    ref_dir, run_dir = _run_dir(reference), _run_dir(run)
    ref_config, run_config = read_run_config(ref_dir), read_run_config(run_dir)
    budgets = _budget(ref_dir, ref_config), _budget(run_dir, run_config)
    # two runs of one budget both played its final rows; otherwise only the longer did
    limit = min(budgets) + (budgets[0] == budgets[1])
    result = RunComparison(reference=str(ref_dir), run=str(run_dir), limit=limit,
                           reference_machines=_machines(ref_dir), run_machines=_machines(run_dir),
                           reference_code=_code(ref_dir), run_code=_code(run_dir))
    ref_flat, run_flat = run_settings(ref_config), run_settings(run_config)
    for key in sorted(set(ref_flat) | set(run_flat)):
        if key not in PATH_NEUTRAL_SETTINGS and ref_flat.get(key) != run_flat.get(key):
            result.settings.append((key, ref_flat.get(key), run_flat.get(key)))

    def before_limit(rows: list[dict[str, str]]) -> list[dict[str, str]]:
        return [r for r in rows if int(r["step"]) < result.limit]

    first: Difference | None = None
    agreed: list[int] = []
    for log in (*LOGS, *_optional_logs_to_compare(ref_dir, run_dir)):
        ref_rows = before_limit(read_rows(ref_dir / log))
        run_rows = before_limit(read_rows(run_dir / log))
        compared = 0
        for i, (a, b) in enumerate(zip(ref_rows, run_rows, strict=False)):
            column = next((c for c in dict.fromkeys([*a, *b])
                           if c not in TIMING_COLUMNS and a.get(c, "") != b.get(c, "")), None)
            if column is not None:
                step = min(int(a["step"]), int(b["step"]))
                here = Difference(log, i + 1, step, column, a.get(column, ""),
                                  b.get(column, ""))
                # the earliest step wins: logs are written side by side, not one after another
                if first is None or here.step < first.step:
                    first = here
                break
            compared += 1
            agreed.append(int(a["step"]))
        result.rows[log] = compared
    result.difference = first
    # a row of another log that agreed at or after the first difference does not count
    result.agreed_to_step = max((s for s in agreed if first is None or s < first.step),
                                default=0)
    return result
