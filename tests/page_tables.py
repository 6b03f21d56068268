"""Reading the Markdown tables of the results pages the tests check against their CSVs."""

from __future__ import annotations


def table_cells(line: str) -> list[str]:
    """The stripped cells of one Markdown table row, ``| a | b |`` -> ``["a", "b"]``."""
    return [c.strip() for c in line.strip().strip("|").split("|")]
