"""Reading the Markdown tables of the results pages the tests check against their CSVs."""

from __future__ import annotations

from pathlib import Path


def table_cells(line: str) -> list[str]:
    """The stripped cells of one Markdown table row, ``| a | b |`` -> ``["a", "b"]``."""
    return [c.strip() for c in line.strip().strip("|").split("|")]


def summary_command_runs(page_dir: Path) -> list[Path]:
    """The run directories a results page's ``autoserl summary ... --budget 5000`` command
    names, resolved in the page's folder (where the command is run)."""
    page = (page_dir / "README.md").read_text()
    words = page.split("`autoserl summary ")[1].split("`")[0].split()
    assert words[-2:] == ["--budget", "5000"], words
    return [page_dir / name for name in words[:-2]]
