"""Policy steps of a training run that neither intervention could act on, from its steps.csv.

    python docs/results/lterm10_critics10_updates8/window_dead_zone.py RUN [RUN ...] [--until 5000]

For every step the policy took (``actor`` ``policy`` in ``steps.csv``, ``autoserl train
--log-steps``), this replays the sliding window's decision from the logged TCP position (the
window's start is the number of policy steps so far in the episode, as in
:class:`autoserl.intervention.window.SlidingWindow`) and counts the steps that

- strayed: the nearest window point is farther than ``th2``;
- of them, behind: the paper's direction check discards the pull (angle > 90° between the demo's
  tangent at ``cpoint`` and the vector to ``pipoint``);
- of them, past rp1: ``cpoint`` lies past the recovery's ``rp1``, so no stagnation there can
  start a recovery either;
- of them, touching: the step ended touching the clutter.

Reads the run's demo and intervention settings from its run directory (builds its envs once).
It replays the window's rule alone: a step the controller spent waiting after a failed plan, or
inside a move, counts as the window would have judged it.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from autoserl.commands.train import build_trainer
from autoserl.intervention.reference import Reference
from autoserl.intervention.window import SlidingWindow
from autoserl.plots import read_run_config


def dead_zone(run: Path, until: int) -> dict[str, int]:
    trainer = build_trainer(read_run_config(run), run, progress=False)
    config = trainer.controller.config
    reference = Reference(trainer.controller.demo)
    length = reference.rp1 - reference.rp0
    counts = {"policy steps": 0, "strayed": 0, "behind": 0, "past rp1": 0, "touching": 0}
    episode, policy_steps = None, 0
    with open(run / "steps.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            if int(row["step"]) > until:
                break
            if row["episode"] != episode:
                episode, policy_steps = row["episode"], 0
            if row["actor"] != "policy":
                continue
            policy_steps += 1  # the window advanced after this step: the next decision sees it
            counts["policy steps"] += 1
            position = np.array([float(row[k]) for k in ("x", "y", "z")])
            window = SlidingWindow(reference, length)
            window.start = min(policy_steps, len(reference) - 1)
            cpoint = reference.nearest(position)
            pull, _, distance = window.should_intervene(position, cpoint, config.th2)
            if distance <= config.th2:
                continue
            counts["strayed"] += 1
            if pull:
                continue
            counts["behind"] += 1
            if cpoint > reference.rp1:
                counts["past rp1"] += 1
                counts["touching"] += row["clutter_contact"] == "1"
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--until", type=int, default=5000)
    args = parser.parse_args()
    for run in args.runs:
        counts = dead_zone(run, args.until)
        print(f"{run.name}: " + ", ".join(f"{k} {v}" for k, v in counts.items()))


if __name__ == "__main__":
    main()
