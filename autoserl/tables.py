"""Plain-text and Markdown tables for the report commands (``failures``, ``contacts``,
``reach``), and the reading of their CSV cells."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar


def run_title(source: str, task: str | None, seed: int | None, what: str) -> str:
    """``"SOURCE (TASK, seed N): WHAT"``, leaving out what the run's config does not say."""
    known = ", ".join(x for x in (task, None if seed is None else f"seed {seed}") if x)
    return f"{source}{f' ({known})' if known else ''}: {what}"


def table_lines(title: str, header: Sequence[str], body: Sequence[Sequence[str]],
                markdown: bool = False) -> list[str]:
    """``title`` then the table: a Markdown table, or columns padded to their widest cell."""
    if markdown:
        rows = [header, ["---"] * len(header), *body]
        return [title, "", *("| " + " | ".join(r) + " |" for r in rows)]
    widths = [max(len(r[i]) for r in (header, *body)) for i in range(len(header))]
    return [title, *("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip()
                     for r in (header, *body))]


def number_cell(cell: str) -> float | None:
    """A numeric CSV cell, or ``None`` where the env reported nothing (empty, ``None``, ``nan``)."""
    return float(cell) if cell not in ("", "None", "nan") else None


@dataclass
class StretchReport:
    """A run's tallies, one per stretch of env steps, and their total: one table row each.

    Subclasses name the columns (``header``) and say what the table counts (:meth:`title`); each
    tally has ``cells()``, its row, the stretch first.
    """

    source: str
    task: str | None
    seed: int | None
    tallies: list[Any]
    total: Any
    header: ClassVar[Sequence[str]] = ()

    def title(self) -> str:
        raise NotImplementedError

    def lines(self, markdown: bool = False) -> list[str]:
        total = ["total", *self.total.cells()[1:]]
        return table_lines(self.title(), self.header,
                           [*(t.cells() for t in self.tallies), total], markdown)

    def to_dict(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in fields(self)
               if f.name not in ("tallies", "total")}
        return {**out, "stretches": [asdict(t) for t in self.tallies], "total": asdict(self.total)}
