"""Two groups of runs set side by side seed by seed: which of the two did better on each seed
they share, and whether the count of seeds each came out ahead on says more than chance.

A results page that runs AutoSERL and SERL on the same seeds asks "which came out ahead, and on
how many seeds?". One run per method and seed is one draw of each method (a seed fixes a run only
on one machine's kernels, and the two methods part at the first reset), so the answer is a count
of seeds with an exact two-sided sign test over the seeds that were not level: with four seeds,
even 4 to 0 gives p = 0.125. ``autoserl summary`` prints a block for every two groups of
:func:`autoserl.run_summary.group_totals` of one task that share a seed, naming what sets them
apart, so a comparison across two cells (or two methods and two cells) says so.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import combinations

from autoserl.run_summary import Evaluation, RunSummary, Totals, group_totals


def sign_test(ahead: int, behind: int) -> float:
    """Exact two-sided sign test: the chance, if each non-level seed were a fair coin, of a split
    at least as uneven as ``ahead`` to ``behind``."""
    if ahead < 0 or behind < 0:
        raise ValueError(f"seed counts must be non-negative, got {ahead} and {behind}")
    n = ahead + behind
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(ahead, behind) + 1))
    return min(1.0, 2 * tail / 2 ** n)


def _differences(a: dict[str, str], b: dict[str, str]) -> list[str]:
    """The settings whose values differ between two groups, a block that one side records as
    ``null`` (a SERL run's ``interventions``) named once rather than key by key."""
    keys = sorted(k for k in set(a) | set(b) if a.get(k, "–") != b.get(k, "–"))
    absent = {k for k in keys if a.get(k) == "null" or b.get(k) == "null"}
    return [k for k in keys if k.split(".")[0] not in absent or k in absent]


@dataclass
class SeedPair:
    seed: int
    a: RunSummary
    b: RunSummary

    @property
    def bests(self) -> tuple[Evaluation, Evaluation]:
        best_a, best_b = self.a.best_within_budget, self.b.best_within_budget
        assert best_a is not None and best_b is not None  # pairs are made of evaluated runs
        return best_a, best_b

    @property
    def ahead(self) -> str:
        """``"A"``, ``"B"`` or ``"level"`` by the best success rate within the budget."""
        best_a, best_b = self.bests
        if best_a.rate == best_b.rate:
            return "level"
        return "A" if best_a.rate > best_b.rate else "B"


@dataclass
class PairedGroups:
    """Two groups of runs of one task compared on the seeds each ran exactly once."""

    a: Totals
    b: Totals
    pairs: list[SeedPair]
    #: shared seeds left out because one group ran them more than once (which run to pair?)
    repeated: list[int] = field(default_factory=list)

    @property
    def differs(self) -> list[str]:
        return _differences(self.a.runs[0].settings | {"method": self.a.method},
                            self.b.runs[0].settings | {"method": self.b.method})

    def seeds(self, side: str) -> list[int]:
        return [p.seed for p in self.pairs if p.ahead == side]

    @property
    def p_value(self) -> float:
        return sign_test(len(self.seeds("A")), len(self.seeds("B")))

    def lines(self) -> list[str]:
        budget = self.pairs[0].a.budget
        scope = f"best within {budget}" if budget is not None else "best evaluation"
        out = [f"paired by seed ({scope})",
               f"  A                 {self.a.label}", f"  B                 {self.b.label}",
               f"  differs in        {', '.join(self.differs) or 'nothing recorded'}"]
        for p in self.pairs:
            best_a, best_b = p.bests
            out.append(f"  seed {p.seed:<12} A {best_a.successes}/{best_a.episodes} "
                       f"(step {best_a.step}) · B {best_b.successes}/{best_b.episodes} "
                       f"(step {best_b.step}) · {p.ahead}")
        counts = [f"{name} on {len(self.seeds(side))}{_seed_list(self.seeds(side))}"
                  for name, side in (("A", "A"), ("B", "B"), ("level", "level"))]
        out.append(f"  ahead             {', '.join(counts)}")
        decided = len(self.seeds("A")) + len(self.seeds("B"))
        out.append(f"  sign test         p = {self.p_value:.3g} (two-sided, over the {decided} "
                   f"seed{'s' * (decided != 1)} not level)")
        out.append(f"  mean best         A {_mean_best([p.bests[0] for p in self.pairs])} · "
                   f"B {_mean_best([p.bests[1] for p in self.pairs])}")
        if self.repeated:
            out.append(f"  left out          seed{'s' * (len(self.repeated) != 1)} "
                       f"{', '.join(map(str, self.repeated))} (run more than once in a group)")
        return out


def _seed_list(seeds: list[int]) -> str:
    if not seeds:
        return ""
    return f" (seed{'s' * (len(seeds) != 1)} {', '.join(map(str, seeds))})"


def _mean_best(bests: list[Evaluation]) -> str:
    episodes = {e.episodes for e in bests}
    if len(episodes) == 1:
        n = episodes.pop()
        return f"{sum(e.successes for e in bests) / len(bests):.1f}/{n}"
    return f"{100 * sum(e.rate for e in bests) / len(bests):.1f}%"


def pair_groups(a: Totals, b: Totals) -> PairedGroups | None:
    """``a`` and ``b`` on the seeds both ran, each exactly once and evaluated at least once within
    the budget; ``None`` when they share no such seed."""
    def by_seed(group: Totals) -> dict[int, list[RunSummary]]:
        runs: dict[int, list[RunSummary]] = {}
        for r in group.runs:
            if r.seed is not None and r.best_within_budget is not None:
                runs.setdefault(r.seed, []).append(r)
        return runs

    runs_a, runs_b = by_seed(a), by_seed(b)
    shared = sorted(set(runs_a) & set(runs_b))
    repeated = [s for s in shared if len(runs_a[s]) > 1 or len(runs_b[s]) > 1]
    pairs = [SeedPair(s, runs_a[s][0], runs_b[s][0]) for s in shared if s not in repeated]
    return PairedGroups(a, b, pairs, repeated) if pairs else None


def paired_groups(summaries: Sequence[RunSummary]) -> list[PairedGroups]:
    """Every two groups of one task (in :func:`group_totals`'s order) that share a seed."""
    groups = group_totals(summaries)
    found = [pair_groups(a, b) for a, b in combinations(groups, 2) if a.task == b.task]
    return [p for p in found if p is not None]


def paired_lines(summaries: Sequence[RunSummary]) -> list[str]:
    """The ``paired by seed`` blocks ``autoserl summary`` prints after its totals."""
    return [line for p in paired_groups(summaries) for line in p.lines()]
