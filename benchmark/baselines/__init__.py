"""The baselines of the paper's comparisons that are not the shared RL trainer:

* :mod:`benchmark.baselines.bc` — behaviour cloning on the demonstrations;
* :mod:`benchmark.baselines.miles` — one-shot imitation in the spirit of MILES: self-supervised
  return-to-demo data from one demonstration, then behaviour cloning;
* :mod:`benchmark.baselines.human` — the simulated human of HIL-SERL (a wrapper the trainer runs
  with; a scripted stand-in for a person).
"""

from __future__ import annotations

from pathlib import Path

from benchmark.suite.experiments import RunSpec


def run_baseline(spec: RunSpec, directory: Path, demo_files: list[str]) -> dict:
    """Train and evaluate a non-RL baseline; returns the record's outcome fields.
    ``demo_files``: the demonstrations to use (empty: the task's own one)."""
    if spec.kind == "bc":
        from benchmark.baselines.bc import run_bc

        return run_bc(spec, directory, demo_files)
    if spec.kind == "miles":
        from benchmark.baselines.miles import run_miles

        return run_miles(spec, directory)
    raise ValueError(f"unknown baseline kind {spec.kind!r}")
