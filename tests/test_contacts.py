"""``autoserl contacts``: where a run's training touched the clutter, from its steps.csv."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from autoserl.atomic import atomic_write_csv
from autoserl.cli import main
from autoserl.contacts import run_contacts
from autoserl.intervention import InterventionConfig
from autoserl.learner import SACConfig
from autoserl.plots import read_rows
from autoserl.trainer import STEP_FIELDS, TrainConfig, Trainer
from benchmark.kinematic import KinematicInsertionEnv, record_demo

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"

# (episode, t, actor, touching, reward, lateral offset m, force N)
_STEPS = [
    (1, 1, "policy", 0, 0.0, 0.030, 0.0),
    (1, 2, "policy", 1, 0.0, 0.025, 10.0),
    (1, 3, "policy", 1, 0.0, 0.024, 14.0),
    (1, 4, "window", 0, 0.0, 0.021, 0.0),
    (1, 5, "window", 1, 0.0, 0.019, 20.0),
    (1, 6, "policy", 1, 1.0, 0.018, 30.0),   # won, still touching
    (2, 1, "policy", 1, 0.0, 0.030, 40.0),   # a new episode: a new bout
    (2, 2, "recovery", 0, 0.0, 0.010, 0.0),
    (2, 3, "recovery", 0, 0.0, 0.005, 0.0),
    (2, 4, "policy", 0, 0.0, 0.001, 0.0),
]


def _run(tmp_path):
    run = tmp_path / "usb_run"
    run.mkdir()
    (run / "run_config.json").write_text(json.dumps({"task": "usb_insertion",
                                                     "train": {"seed": 7}}))
    rows = [{"step": i + 1, "episode": e, "t": t, "actor": a, "reward": r, "x": 0.5, "y": 0.0,
             "z": 0.1, "contact_force": f, "progress": 0.0, "lateral_offset": lat,
             "clutter_contact": c, "position_clipped": 0}
            for i, (e, t, a, c, r, lat, f) in enumerate(_STEPS)]
    atomic_write_csv(run / "steps.csv", STEP_FIELDS, rows)
    return run


def test_touching_steps_are_counted_by_actor_bout_and_episode(tmp_path):
    report = run_contacts(_run(tmp_path), bin_steps=5)
    first, second = report.tallies
    total = report.total
    assert (first.first, first.last, second.first, second.last) == (1, 5, 6, 10)
    assert total.acted == {"policy": 6, "window": 2, "recovery": 2}
    assert total.touching == {"policy": 4, "window": 1, "recovery": 0}
    # steps 2–3, then 5–6 (one episode, one actor after another), then step 7 in episode 2
    assert (total.bouts, total.longest_bout) == (3, 2)
    assert (total.episodes_touching, total.episodes_touching_won) == (2, 1)
    assert total.median_force == 20.0 and total.median_lateral_offset == pytest.approx(0.024)
    # a stretch counts its own bouts: 2–3 and 5; then 6 and 7 (two episodes)
    assert (first.touching_steps, first.bouts) == (3, 2)
    assert (second.touching_steps, second.bouts, second.episodes_touching) == (2, 2, 2)
    # episode 1 touched in the first stretch and was won in the second: it counts as won
    assert first.episodes_touching_won == 1
    lines = report.lines(markdown=True)
    assert lines[0] == "usb_run (usb_insertion, seed 7): training steps touching the clutter"
    assert lines[4] == ("| 1–5 | 3 / 2 / 0 | 3 | 2 / 1 / 0 | 2 | 2 | 24.0 mm | 14.0 N "
                        "| 1 (1) |")
    assert lines[-1] == ("| total | 6 / 2 / 2 | 5 | 4 / 1 / 0 | 3 | 2 | 24.0 mm | 20.0 N "
                         "| 2 (1) |")


def test_until_keeps_the_steps_up_to_it(tmp_path):
    (only,) = run_contacts(_run(tmp_path), until=3).tallies
    assert (only.first, only.last, only.touching_steps, only.bouts) == (1, 3, 2, 1)
    assert only.episodes_touching_won == 0  # episode 1 is won only at step 6


def test_a_real_step_log_counts_every_step_and_every_intervention(tmp_path):
    # a kinematic run (no clutter there): the actors' steps are the episodes' steps
    cfg = TrainConfig(total_steps=650, eval_every=0, progress=False, learning_starts=10_000,
                      log_steps=True)
    Trainer(KinematicInsertionEnv(start_offset=(0.003, 0.0, 0.0)), record_demo(), tmp_path,
            interventions=InterventionConfig(), sac=SACConfig(batch_size=32), config=cfg).run()
    report = run_contacts(tmp_path, bin_steps=300)
    assert [(t.first, t.last) for t in report.tallies] == [(1, 300), (301, 600), (601, 650)]
    assert sum(report.total.acted.values()) == 650
    # to the last episode end, the window's and the recovery's steps are the interventions
    # episodes.csv counts (the episode the stop cut has no row there)
    episodes = read_rows(tmp_path / "episodes.csv")
    ended = int(episodes[-1]["step"])
    to_end = run_contacts(tmp_path, until=ended).total
    assert sum(to_end.acted.values()) == ended
    assert (to_end.acted["window"] + to_end.acted["recovery"]
            == sum(int(e["intervention_steps"]) for e in episodes) > 0)
    assert not report.total.reported
    assert report.lines()[-1].split()[-7:] == ["–"] * 7


def test_the_command_names_a_run_without_a_step_log(tmp_path, capsys):
    run = _run(tmp_path)
    assert main(["contacts", str(run), "--bin", "5", "--markdown"]) == 0
    assert capsys.readouterr().out.splitlines()[-1].startswith("| total | 6 / 2 / 2 | 5 |")
    (run / "steps.csv").unlink()
    assert main(["contacts", str(run)]) == 2
    assert (f"{run} has no steps.csv: train with `autoserl train --log-steps`"
            in capsys.readouterr().err)
    assert main(["contacts", str(tmp_path / "missing")]) == 2
    assert "no such run directory" in capsys.readouterr().err
    assert main(["contacts", str(tmp_path), "--bin", "0"]) == 2
    assert "the stretch must be at least 1 env step, got 0" in capsys.readouterr().err


@pytest.mark.parametrize("seed", [50, 51])
def test_the_l_term_10_page_quotes_each_step_logs_rows(seed):
    # docs/results/lterm10_critics10_updates8, "Seeds 50 and 51 again": one table, a seed column
    page_dir = RESULTS / "lterm10_critics10_updates8"
    page = (page_dir / "README.md").read_text()
    rows = run_contacts(page_dir / f"usb_seed{seed}_avx2_5000_steps").lines(markdown=True)[4:]
    assert len(rows) == 6  # five stretches of 1,000 steps and the total
    for row in rows:
        assert f"| {seed} {row}" in page, row


def test_a_step_row_carries_the_envs_penetration_and_leaves_it_empty_without_it():
    from autoserl.trainer import _step_row

    obs = {"state": {"tcp_pose": np.array([0.5, 0.0, 0.147, 1.0, 0.0, 0.0, 0.0])}}
    row = _step_row(7, 1, 7, 0.0, obs, {"penetration": 0.011741, "contact_force": 3.0})
    assert set(row) == set(STEP_FIELDS) and row["penetration"] == 0.01174
    assert _step_row(7, 1, 7, 0.0, obs, {})["penetration"] == ""
