"""``autoserl compare``: against run directories the trainer wrote (docs/results and two short
kinematic runs), and against edited copies for the differences they lack."""

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from autoserl.cli import main
from autoserl.plots import read_rows
from autoserl.run_compare import compare_runs

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results" / "critics10_updates8"
BIN = Path(sys.executable).parent


def _rewrite(path: Path, row: int, column: str, value: str) -> None:
    rows = read_rows(path)
    rows[row][column] = value
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def test_a_run_and_its_snapshot_at_5000_steps_are_one_path():
    # plug_seed40_5000 is the same run as plug_seed40_8000, copied when it stood at step 5,000;
    # its final evaluation at step 5,000 is one the longer run never played, so is not compared
    c = compare_runs(RESULTS / "plug_seed40_8000", RESULTS / "plug_seed40_5000")
    assert c.same_path and c.difference is None and c.settings == []
    assert c.limit == 5000
    assert c.rows == {"episodes.csv": 64, "interventions.csv": 71, "evaluations.csv": 4,
                      "learner.csv": 48}
    assert c.agreed_to_step == 4961
    assert c.lines()[-1] == ("  verdict           the same path, every compared row equal to "
                             "step 4961")


def test_seed_40_on_an_avx2_epyc_is_the_12_18_run_row_for_row():
    # the results page's claim: the acceptance's plug run, trained again on another machine
    c = compare_runs(RESULTS / "plug_seed40_5000", RESULTS / "plug_seed40_avx2_5000")
    assert c.same_path and c.settings == [] and c.agreed_to_step == 5000
    assert c.rows == {"episodes.csv": 64, "interventions.csv": 71, "evaluations.csv": 5,
                      "learner.csv": 49}
    assert c.reference_machines == [] and c.run_machines == ["AMD EPYC (family 25, model 1), "
                                                             "AVX2"]


def test_two_runs_of_one_budget_are_compared_to_their_final_evaluation(tmp_path):
    ref = RESULTS / "plug_seed40_5000"
    shutil.copytree(ref, tmp_path / "run")
    c = compare_runs(ref, tmp_path / "run")
    assert c.same_path and c.limit == 5001
    assert c.rows["evaluations.csv"] == 5 and c.agreed_to_step == 5000
    _rewrite(tmp_path / "run" / "evaluations.csv", 4, "successes", "50")
    d = compare_runs(ref, tmp_path / "run").difference
    assert (d.log, d.row, d.step, d.column, d.reference, d.run) == (
        "evaluations.csv", 5, 5000, "successes", "49", "50")


def test_one_seed_on_other_kernels_parts_at_the_first_learner_losses():
    c = compare_runs(RESULTS / "plug_seed41_7000", RESULTS / "plug_seed41_avx512_8000")
    assert not c.same_path and c.settings == []
    d = c.difference
    assert (d.log, d.row, d.step, d.column) == ("learner.csv", 1, 200, "critic_loss")
    assert d.reference != d.run and abs(float(d.reference) - float(d.run)) < 1e-6
    # the episode that was running at step 200 was logged at its end, so only the first agrees
    assert c.agreed_to_step == 142 and c.rows["episodes.csv"] == 1
    assert "another path: the runs agree to step 142, then part" in "\n".join(c.lines())


def test_the_first_difference_is_the_earliest_step_of_any_log(tmp_path):
    ref = RESULTS / "usb_seed44_avx512_9000"
    run = tmp_path / "run"
    shutil.copytree(ref, run)
    # timings differ on every machine: a copy with other wall times is the same path
    _rewrite(run / "episodes.csv", 0, "wall_time", "1.0")
    _rewrite(run / "learner.csv", 0, "updates_per_s", "99.0")
    assert compare_runs(ref, run).same_path
    _rewrite(run / "evaluations.csv", 1, "successes", "3")
    _rewrite(run / "episodes.csv", 12, "return", "0.5")
    c = compare_runs(ref, run)
    episodes, evaluations = read_rows(ref / "episodes.csv"), read_rows(ref / "evaluations.csv")
    first = min(int(episodes[12]["step"]), int(evaluations[1]["step"]))
    assert c.difference.step == first
    expected = (("episodes.csv", 13, "return", episodes[12]["return"], "0.5")
                if first == int(episodes[12]["step"])
                else ("evaluations.csv", 2, "successes", evaluations[1]["successes"], "3"))
    d = c.difference
    assert (d.log, d.row, d.column, d.reference, d.run) == expected
    assert 0 < c.agreed_to_step < first
    # machine.jsonl: both ran on the AVX-512 EPYC; no kernel note when the levels agree
    assert c.run_machines == c.reference_machines == ["AMD EPYC (family 25, model 17), AVX512"]
    assert "kernel levels differ" not in "\n".join(c.lines())


def test_settings_that_differ_are_named_and_other_kernels_noted(tmp_path):
    ref = RESULTS / "usb_seed44_avx512_9000"
    run = tmp_path / "run"
    shutil.copytree(ref, run)
    config = json.loads((run / "run_config.json").read_text())
    config["train"]["total_steps"] = 3000  # the budget alone changes no path
    config["sac"]["critic_ensemble_size"] = 2
    (run / "run_config.json").write_text(json.dumps(config))
    entry = json.loads((run / "machine.jsonl").read_text().splitlines()[0])
    entry["torch_cpu_capability"] = "AVX2"
    (run / "machine.jsonl").write_text(json.dumps(entry) + "\n")
    _rewrite(run / "learner.csv", 3, "critic_loss", "0.5")
    c = compare_runs(ref, run)
    assert c.limit == 3000 and c.settings == [("sac.critic_ensemble_size", 10, 2)]
    text = "\n".join(c.lines())
    assert "setting differs   sac.critic_ensemble_size: 10 in the reference, 2 here" in text
    assert "the kernel levels differ" in text
    assert "code" not in text  # the reference's machine.jsonl predates the commit it records
    # one start, then a resume with other code: each commit once, in order
    (run / "machine.jsonl").write_text("".join(
        json.dumps({**entry, "step": step, "code": code}) + "\n"
        for step, code in [(0, "27fd88314a39"), (1000, "27fd88314a39"),
                           (2000, "9c4e3fd1c2b0+dirty")]))
    c = compare_runs(ref, run)
    assert (c.reference_code, c.run_code) == ([], ["27fd88314a39", "9c4e3fd1c2b0+dirty"])
    assert c.lines()[4:6] == ["  reference code    not recorded",
                              "  this code         27fd88314a39, 9c4e3fd1c2b0+dirty"]


def test_per_episode_evaluation_logs_are_compared_when_both_runs_wrote_them(tmp_path):
    ref, run = tmp_path / "ref", tmp_path / "run"
    for copy in (ref, run):
        shutil.copytree(RESULTS / "plug_seed40_5000", copy)
    assert "eval_episodes.csv" not in compare_runs(ref, run).rows  # older runs have none
    step = int(read_rows(ref / "evaluations.csv")[1]["step"])
    header = "step,evaluation,episode,seed,success,length\n"
    for copy in (ref, run):
        (copy / "eval_episodes.csv").write_text(
            header + "".join(f"{step},1,{ep},{100 + ep},1,40\n" for ep in range(3)))
    assert compare_runs(ref, run).rows["eval_episodes.csv"] == 3
    _rewrite(run / "eval_episodes.csv", 2, "length", "300")
    c = compare_runs(ref, run)
    assert str(c.difference) == (f"eval_episodes.csv row 3 (step {step}): length 40 in the "
                                 "reference, 300 here")
    # one run resumed with newer code: its rows start at a later evaluation, not compared
    (run / "eval_episodes.csv").write_text(
        header + "".join(f"{step + 1000},2,{ep},{200 + ep},1,40\n" for ep in range(3)))
    resumed = compare_runs(ref, run)
    assert resumed.same_path and "eval_episodes.csv" not in resumed.rows
    (ref / "eval_episodes.csv").unlink()  # only one run wrote it: nothing to compare
    assert compare_runs(ref, run).same_path


def _short_run(run_dir: Path, seed: int, steps: int) -> Path:
    assert main(["train", "--task", "kinematic_insertion", "--run-dir", str(run_dir), "--steps",
                 str(steps), "--seed", str(seed), "--eval-every", "0", "--learning-starts", "40",
                 "--log-every", "50", "--sac-batch-size", "32", "--no-sac-compile",
                 "--no-progress"]) == 0
    return run_dir


def test_the_trainer_repeats_a_seed_and_not_another(tmp_path):
    reference = _short_run(tmp_path / "ref", seed=3, steps=300)
    again = compare_runs(reference, _short_run(tmp_path / "again", seed=3, steps=200))
    assert again.same_path and again.limit == 200 and again.settings == []
    assert again.rows["learner.csv"] >= 3 and again.rows["episodes.csv"] >= 1
    other = compare_runs(reference, _short_run(tmp_path / "other", seed=4, steps=200))
    assert not other.same_path
    assert ("train.seed", 3, 4) in other.settings


def test_the_command_exits_by_the_verdict_and_names_bad_input(tmp_path):
    def compare(*args):
        return subprocess.run([str(BIN / "autoserl"), "compare", *map(str, args)],
                              capture_output=True, text=True, timeout=120)

    same = compare(RESULTS / "plug_seed40_8000", RESULTS / "plug_seed40_5000", "--json",
                   tmp_path / "c.json")
    assert same.returncode == 0, same.stderr
    assert "the same path, every compared row equal to step 4961" in same.stdout
    assert json.loads((tmp_path / "c.json").read_text())["same_path"] is True
    parted = compare(RESULTS / "plug_seed41_7000", RESULTS / "plug_seed41_avx512_8000")
    assert parted.returncode == 1
    assert "first difference  learner.csv row 1 (step 200): critic_loss" in parted.stdout
    bad = compare(RESULTS / "plug_seed40_8000", tmp_path)
    assert bad.returncode == 2 and "has no episodes.csv" in bad.stderr


@pytest.mark.parametrize("missing", ["reference", "run"])
def test_a_directory_without_logs_is_refused(tmp_path, missing):
    args = {"reference": RESULTS / "plug_seed40_8000", "run": RESULTS / "plug_seed40_5000"}
    args[missing] = tmp_path
    with pytest.raises(ValueError, match=r"has no episodes.csv: pass a run directory"):
        compare_runs(args["reference"], args["run"])
