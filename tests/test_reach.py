"""``autoserl reach``: the policy steps out of the interventions' reach, from a run's steps.csv."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from autoserl.atomic import atomic_write_csv
from autoserl.cli import main
from autoserl.contacts import run_contacts
from autoserl.plots import read_rows
from autoserl.reach import run_reach
from autoserl.trainer import EPISODE_FIELDS, INTERVENTION_FIELDS, STEP_FIELDS
from benchmark.kinematic import record_demo

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"

# Positions against the kinematic demo (50 poses, a descent from z 0.15 with a small detour;
# rp0 32 at z 0.02, rp1 48 at z -0.0042, the end at -0.0066; window length 16):
ON_THE_DEMO = (0.0, 0.0, 0.15)      # its first pose
ABOVE_THE_START = (0.0, 0.0, 0.19)  # 4 cm above it: every window point is ahead
BESIDE_HALFWAY = (0.03, 0.0, 0.05)  # beside it, below the window: cpoint 24 <= rp1
BESIDE_THE_END = (0.025, 0.0, -0.0116)  # pushed down beside the hole: cpoint 49 > rp1

# (episode, t, actor, position, touching): episode 1's end fires the termination
_STEPS = [
    (1, 1, "policy", ON_THE_DEMO, 0),       # near
    (1, 2, "policy", ABOVE_THE_START, 0),   # strayed, pulled
    (1, 3, "policy", BESIDE_HALFWAY, 0),    # strayed, behind
    (1, 4, "policy", BESIDE_THE_END, 0),    # strayed, behind, past rp1
    (1, 5, "recovery", BESIDE_THE_END, 0),  # not the policy's
    (1, 6, "policy", BESIDE_THE_END, 1),    # ... and touching
    (2, 1, "policy", BESIDE_THE_END, 1),    # the interventions are off: out of the count
]


def _run(tmp_path: Path) -> Path:
    run = tmp_path / "kinematic_run"
    run.mkdir()
    demo = record_demo().save(tmp_path / "demo.npz")
    (run / "run_config.json").write_text(json.dumps({
        "task": "kinematic_insertion", "method": "autoserl", "num_demos": 1,
        "demo_files": [str(demo)], "train": {"seed": 7}, "interventions": {}}))
    atomic_write_csv(run / "steps.csv", STEP_FIELDS, [
        {"step": i + 1, "episode": e, "t": t, "actor": a, "reward": 0.0, "x": p[0], "y": p[1],
         "z": p[2], "contact_force": 0.0, "progress": 0.0, "lateral_offset": 0.0,
         "clutter_contact": c, "position_clipped": 0}
        for i, (e, t, a, p, c) in enumerate(_STEPS)])
    atomic_write_csv(run / "episodes.csv", EPISODE_FIELDS, [
        {"step": 6, "episode": 1, "return": 1.0, "length": 6, "success": 1, "window_steps": 0,
         "recovery_steps": 1, "intervention_steps": 1, "recoveries": 1, "interventions_active": 0,
         "wall_time": 1.0, "clutter_contacts": 1}])
    atomic_write_csv(run / "interventions.csv", INTERVENTION_FIELDS, [
        {"step": 6, "episode": 1, "kind": "recovery", "start": 4, "steps": 1,
         "started_by": "stagnation", "ended_by": "handed-back", "demo_start": 49, "demo_end": 49}])
    return run


def test_each_policy_step_is_judged_by_the_window_and_the_recovery_rules(tmp_path):
    report = run_reach(_run(tmp_path), bin_steps=3)
    assert report.terminated_at == 6
    cells = [t.cells() for t in report.tallies] + [report.total.cells()]
    assert cells == [
        # steps, policy, strayed, pull discarded, past rp1, touching, recoveries, past rp1
        ["1–3", "3", "2", "1", "0", "0", "0", "0"],
        ["4–6", "2", "2", "2", "2", "1", "1", "1"],
        ["7–7", "0", "0", "0", "0", "0", "0", "0"],
        ["1–7", "5", "4", "3", "2", "1", "1", "1"]]
    lines = report.lines(markdown=True)
    assert lines[0] == ("kinematic_run (kinematic_insertion, seed 7): policy steps out of the "
                        "interventions' reach, interventions off after step 6")
    assert lines[-1] == "| total | 5 | 4 | 3 | 2 | 1 | 1 | 1 |"
    # the paper's recovery rule: a recovery that started inside [rp0, rp1] is not past rp1
    rows = read_rows(report_dir := tmp_path / "kinematic_run" / "interventions.csv")
    rows[0]["demo_start"] = "40"
    atomic_write_csv(report_dir, INTERVENTION_FIELDS, rows)
    assert run_reach(tmp_path / "kinematic_run").total.cells()[-2:] == ["1", "0"]


def test_a_real_run_counts_the_policy_steps_and_recoveries_it_logged(tmp_path):
    # a kinematic run that jams on the face: recoveries inside [rp0, rp1], the paper's rule
    assert main(["train", "--task", "kinematic_insertion", "--run-dir", str(tmp_path),
                 "--steps", "650", "--eval-every", "0", "--no-progress", "--log-steps",
                 "--sac-batch-size", "32", "--env-options",
                 json.dumps({"start_offset": [0.003, 0.0, 0.0]})]) == 0
    report = run_reach(tmp_path)
    assert report.terminated_at is None  # a random policy never wins with < l_term interventions
    assert report.total.policy_steps == run_contacts(tmp_path).total.acted["policy"]
    recoveries = [r for r in read_rows(tmp_path / "interventions.csv") if r["kind"] == "recovery"]
    assert report.total.recoveries == len(recoveries) > 0
    assert report.total.recoveries_past_rp1 == 0
    assert report.total.strayed >= report.total.behind >= report.total.past_rp1


def test_the_command_refuses_what_it_cannot_read(tmp_path, capsys):
    run = _run(tmp_path)
    assert main(["reach", str(run), "--markdown"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "| total | 5 | 4 | 3 | 2 | 1 | 1 | 1 |"
    config = json.loads((run / "run_config.json").read_text())
    (run / "run_config.json").write_text(json.dumps({**config, "method": "serl",
                                                     "interventions": None}))
    assert main(["reach", str(run)]) == 2
    assert "ran without interventions (method 'serl')" in capsys.readouterr().err
    (run / "steps.csv").unlink()
    assert main(["reach", str(run)]) == 2
    assert "has no steps.csv: train with `autoserl train --log-steps`" in capsys.readouterr().err


@pytest.mark.parametrize("page, run", [
    # "Why nothing pulled it away": the paper's rules
    ("lterm10_critics10_updates8", "usb_seed50_avx2_5000_steps"),
    ("lterm10_critics10_updates8", "usb_seed51_avx2_5000_steps"),
    # "What the option did": with recover_off_path
    ("recover_off_path", "usb_seed50_avx2_5000_offpath"),
    ("recover_off_path", "usb_seed51_avx2_5000_offpath"),
    ("recover_off_path", "usb_seed52_avx2_5000_offpath"),
    ("recover_off_path", "usb_seed53_avx2_5000_offpath"),
])
def test_the_results_pages_quote_each_step_logs_reach(page, run):
    page_dir = RESULTS / page
    text = (page_dir / "README.md").read_text()
    report = run_reach(page_dir / run, until=5000)
    rows = report.lines(markdown=True)[4:]
    assert len(rows) == 6  # five stretches of 1,000 steps and the total
    for row in rows:
        assert f"| {report.seed} {row}" in text, row
