"""``autoserl summary``: read against run directories the trainer wrote (docs/results), whose
numbers the results pages quote, and against hand-written logs for the cases they lack."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
from page_tables import summary_command_runs

from autoserl.run_compare import compare_runs
from autoserl.run_summary import group_totals, summarize_run, totals_lines

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results" / "critics10_updates8"
BIN = Path(sys.executable).parent


def test_a_run_that_reached_50_of_50_and_held_it():
    s = summarize_run(RESULTS / "plug_seed40_8000")
    assert (s.task, s.method, s.seed, s.last_step) == ("plug_insertion", "autoserl", 40, 8000)
    assert s.first_full.step == 4015
    assert [str(e) for e in s.after_full] == ["5010: 50/50", "6011: 50/50", "7018: 48/50",
                                              "8000: 50/50"]
    assert s.held is True
    assert s.stability() == "held: 4 later evaluations, lowest 48/50"
    assert (s.termination_step, s.termination_episode) == (1039, 8)
    assert (s.training_wins, s.training_episodes) == (142, 146)
    assert (s.wins_after_termination, s.episodes_after_termination) == (134, 138)


def test_a_run_that_never_learned_after_an_early_termination():
    s = summarize_run(RESULTS / "usb_seed41_avx512_6288")
    assert s.first_full is None and s.after_full == [] and s.held is None
    assert s.stability() == "never at full success"
    assert [e.successes for e in s.evaluations] == [0, 3, 1, 0, 11, 10]
    assert (s.termination_step, s.termination_episode) == (280, 2)
    assert (s.wins_after_termination, s.episodes_after_termination) == (0, 20)


def test_serl_has_no_termination_line():
    s = summarize_run(RESULTS / "serl20_plug_seed40_5000")
    assert s.method == "serl" and s.termination_step is None
    assert not any("termination" in line for line in s.lines())


LEGACY = RESULTS.parent / "plug_legacy_lterm50"


def test_intervention_steps_and_who_earned_the_reward():
    """Seed 46's episodes.csv and steps.csv: its interventions' steps by kind, where they were
    stored, and that every rewarded step of training was the policy's own."""
    s = summarize_run(LEGACY / "plug_seed46_avx512_5000_legacy_lterm50")
    assert (s.intervention_steps, s.window_steps, s.recovery_steps) == (1221, 482, 739)
    assert s.rewarded_steps == {"policy": 25, "window": 0, "recovery": 0}
    assert sum(s.rewarded_steps.values()) == s.training_wins  # one reward per won episode
    assert "  interventions     1221 steps (window 482, recovery 739), to the demo buffer too" \
        in s.lines()
    assert "  rewarded steps    25 (policy 25, window 0, recovery 0)" in s.lines()
    serl = summarize_run(LEGACY / "serl1_plug_seed40_avx512_5000_legacy")
    assert serl.intervention_steps == 0 and serl.rewarded_steps == {"policy": 20}
    assert not any(line.startswith("  interventions") for line in serl.lines())


def test_a_run_without_a_step_log_has_no_rewarded_line_and_the_ablation_is_named(tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(RESULTS / "plug_seed40_8000", run)
    assert not (run / "steps.csv").exists()
    config = json.loads((run / "run_config.json").read_text())
    config["interventions"]["demo_buffer"] = False
    (run / "run_config.json").write_text(json.dumps(config))
    s = summarize_run(run)
    assert s.rewarded_steps is None
    assert not any("rewarded" in line for line in s.lines())
    line = next(line for line in s.lines() if line.startswith("  interventions"))
    assert line.endswith(", to the replay buffer only") and s.intervention_steps > 0


def _write(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


@pytest.fixture
def fallen_run(tmp_path):
    # 50/50, then 46/50 (above 45), then 30/50: a collapse after the first full success
    _write(tmp_path / "evaluations.csv", [
        {"step": s, "successes": k, "episodes": 50} for s, k in
        [(1000, 12), (2000, 50), (3000, 46), (4000, 30)]])
    _write(tmp_path / "episodes.csv", [
        {"step": 300 * i, "episode": i, "success": int(i % 2 == 0),
         "interventions_active": int(i < 3)} for i in range(1, 11)])
    # the settings a trainer writes, those of a published USB run, under another seed
    config = json.loads((RESULTS / "usb_seed40_10000" / "run_config.json").read_text())
    config["train"]["seed"] = 7
    (tmp_path / "run_config.json").write_text(json.dumps(config))
    return tmp_path


def test_a_collapse_after_full_success_is_reported_with_where(fallen_run):
    s = summarize_run(fallen_run)
    assert s.first_full.step == 2000 and s.held is False
    assert s.stability() == "fell below 90%: 30/50 at step 4000 (2 later evaluations)"
    # 46/50 holds at the acceptance's 45/50 but not at a stricter 0.95
    assert summarize_run(fallen_run, hold=0.5).held is True
    assert summarize_run(fallen_run, hold=0.95).stability().startswith("fell below 95%: 30/50")
    # episode 3 fired termination: it is logged with interventions already off
    assert (s.termination_step, s.termination_episode) == (900, 3)
    assert (s.wins_after_termination, s.episodes_after_termination) == (4, 7)


def test_full_success_only_at_the_last_evaluation_is_not_called_stable(fallen_run):
    _write(fallen_run / "evaluations.csv", [{"step": 5000, "successes": 50, "episodes": 50}])
    s = summarize_run(fallen_run)
    assert s.held is None
    assert s.stability() == "full success at step 5000, no later evaluation"


def test_bad_input_names_the_problem(tmp_path):
    with pytest.raises(ValueError, match="not a directory"):
        summarize_run(tmp_path / "missing")
    with pytest.raises(ValueError, match="no episodes.csv rows"):
        summarize_run(tmp_path)
    with pytest.raises(ValueError, match="hold must be a success rate"):
        summarize_run(RESULTS / "plug_seed40_8000", hold=45)


def test_the_command_prints_each_run_and_writes_json(tmp_path):
    out = subprocess.run(
        [str(BIN / "autoserl"), "summary", str(RESULTS / "plug_seed41_avx512_8000"),
         str(RESULTS / "usb_seed41_avx512_6288"), "--json", str(tmp_path / "s.json"),
         "--budget", "5000"],
        capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "first full        step 7061" in out.stdout
    assert "held: 1 later evaluation, lowest 50/50" in out.stdout
    assert "step 280 (episode 2); won 0 of 20 training episodes after it" in out.stdout
    data = json.loads((tmp_path / "s.json").read_text())
    assert [d["held"] for d in data] == [True, None]
    assert data[1]["best_within_budget"] == {"step": 2080, "successes": 3, "episodes": 50}
    assert "within 5000       no full success; best " in out.stdout
    # two runs of different tasks: a totals block, one group per task
    assert "totals\n  plug_insertion, autoserl: 1 run (seed 41)\n" in out.stdout
    assert "    within 5000       0 of 1; best 3/50 (seed 41, step 2080)" in out.stdout
    bad = subprocess.run([str(BIN / "autoserl"), "summary", str(tmp_path)],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "no episodes.csv rows" in bad.stderr


def test_budget_says_whether_full_success_came_within_it():
    within = summarize_run(RESULTS / "plug_seed40_8000", budget=5000)
    assert within.budget_verdict() == "full success at step 4015"
    assert str(within.best_within_budget) == "4015: 50/50"
    assert "  within 5000       full success at step 4015" in within.lines()
    # the same run judged at a budget before its first 50/50
    early = summarize_run(RESULTS / "plug_seed40_8000", budget=4000)
    assert [e.step for e in early.within_budget] == [1039, 2239, 3010]
    assert early.budget_verdict() == "no full success; best 3010: 45/50 (last 3010: 45/50)"
    # 11/50 came at step 5,080: within 5,000 the best is 3/50 at 2,080, not the later 0/50
    usb = summarize_run(RESULTS / "usb_seed41_avx512_6288", budget=5000)
    assert usb.budget_verdict() == "no full success; best 2080: 3/50 (last 4180: 0/50)"
    assert summarize_run(RESULTS / "plug_seed40_8000").budget is None
    with pytest.raises(ValueError, match="budget must be a positive number"):
        summarize_run(RESULTS / "plug_seed40_8000", budget=0)


def test_totals_count_the_seeds_of_each_task_that_reached_and_held_full_success():
    runs = ["plug_seed40_8000", "usb_seed41_avx512_6288", "plug_seed41_avx512_8000",
            "plug_seed42_avx512_9000", "plug_seed43_avx512_8000"]
    groups = group_totals([summarize_run(RESULTS / r, budget=5000) for r in runs])
    assert [(g.task, len(g.runs)) for g in groups] == [("plug_insertion", 4),
                                                        ("usb_insertion", 1)]
    assert groups[0].lines() == [
        "plug_insertion, autoserl: 4 runs (seeds 40, 41, 42, 43)",
        "  full success      3 of 4 (at steps 4015, 7061, 8000)",
        "  within 5000       1 of 4; best 50/50 (seed 40, step 4015)",
        "  held after it     3 of 3 with a later evaluation",
    ]
    # no full success: no "held" line
    assert groups[1].lines() == [
        "usb_insertion, autoserl: 1 run (seed 41)",
        "  full success      0 of 1",
        "  within 5000       0 of 1; best 3/50 (seed 41, step 2080)",
    ]


def test_totals_name_a_run_that_fell_and_one_that_cannot_tell(fallen_run):
    fell = summarize_run(fallen_run)  # 50/50 at 2000, then 30/50
    last_only = summarize_run(RESULTS / "usb_seed40_10000")  # 50/50 at its last evaluation
    assert last_only.first_full.step == 10000 and last_only.held is None
    (totals,) = group_totals([fell, last_only])
    assert totals.lines()[1:] == ["  full success      2 of 2 (at steps 2000, 10000)",
                                  "  held after it     0 of 1 with a later evaluation"]
    (alone,) = group_totals([last_only])
    assert alone.lines()[-1] == ("  held after it     no run has an evaluation after its first "
                                 "full success")


def test_the_results_page_quotes_the_totals_its_runs_give():
    # the "At a glance" block of docs/results/critics10_updates8 is this output, not a hand count
    page = (RESULTS / "README.md").read_text()
    listed = page.split("`autoserl summary` over these run directories (`")[1]
    runs = listed.split(" --budget 5000`")[0].split()
    # one directory per row of the at-a-glance table, so a run added to the page is counted
    table = page.split("| task | seed | machine |")[1].split("\n\n")[0]
    rows = [line for line in table.splitlines() if line.startswith(("| plug |", "| USB |"))]
    assert len(runs) == len(set(runs)) == len(rows) >= 19
    block = "\n".join(totals_lines([summarize_run(RESULTS / r, budget=5000) for r in runs]))
    assert f"```\n{block}\n```" in page


def test_totals_count_runs_trained_with_other_settings_apart(tmp_path):
    import shutil

    # seed 51's logs as if it had run with the paper's l_term 10: one setting apart
    moved = tmp_path / "usb_seed51_lterm10"
    shutil.copytree(RESULTS / "usb_seed51_avx2_10505", moved)
    config = json.loads((moved / "run_config.json").read_text())
    config["interventions"]["l_term"] = 10
    (moved / "run_config.json").write_text(json.dumps(config))
    runs = [summarize_run(RESULTS / "usb_seed50_avx2_10346", budget=5000),
            summarize_run(moved, budget=5000),
            summarize_run(RESULTS / "usb_seed49_avx2_15000", budget=5000)]
    groups = group_totals(runs)
    assert [(g.settings, [r.seed for r in g.runs]) for g in groups] == [
        ({"interventions.l_term": "50"}, [50, 49]), ({"interventions.l_term": "10"}, [51])]
    assert groups[0].lines()[0] == ("usb_insertion, autoserl (interventions.l_term 50): 2 runs "
                                    "(seeds 50, 49)")
    assert groups[1].lines()[:2] == [
        "usb_insertion, autoserl (interventions.l_term 10): 1 run (seed 51)",
        "  full success      1 of 1 (at step 9021)"]
    # seeds and how far a run was followed are what the totals count across, not settings
    (alike,) = group_totals(runs[::2])
    assert alike.settings == {} and [r.seed for r in alike.runs] == [50, 49]
    # a setting only one run records tells them apart too: an env option set in one run only
    config["env_options"] = {"clutter": False}
    (moved / "run_config.json").write_text(json.dumps(config))
    split = group_totals([runs[0], summarize_run(moved, budget=5000)])
    assert [g.settings for g in split] == [
        {"env_options": "{}", "env_options.clutter": "–", "interventions.l_term": "50"},
        {"env_options": "–", "env_options.clutter": "false", "interventions.l_term": "10"}]
    assert split[0].lines()[0].startswith(
        "usb_insertion, autoserl (env_options {}, env_options.clutter –, interventions.l_term "
        "50): 1 run")


@pytest.mark.parametrize("recover_off_path", [False, True])
def test_a_setting_newer_than_a_run_reads_as_its_default(tmp_path, recover_off_path):
    """Seed 50's run_config.json predates ``interventions.recover_off_path``: it ran with the
    default, so its copy that records the default counts with it, and one that sets it apart."""
    import shutil

    old = RESULTS / "usb_seed50_avx2_10346"
    assert "recover_off_path" not in json.loads((old / "run_config.json").read_text())[
        "interventions"]
    new = tmp_path / "usb_seed50_new"
    shutil.copytree(old, new)
    config = json.loads((new / "run_config.json").read_text())
    config["interventions"]["recover_off_path"] = recover_off_path
    (new / "run_config.json").write_text(json.dumps(config))
    groups = group_totals([summarize_run(old, budget=5000), summarize_run(new, budget=5000)])
    if recover_off_path:
        assert [g.settings for g in groups] == [{"interventions.recover_off_path": "false"},
                                                {"interventions.recover_off_path": "true"}]
    else:
        assert [(g.settings, len(g.runs)) for g in groups] == [({}, 2)]
    differs = [key for key, _, _ in compare_runs(old, new).settings]
    assert differs == (["interventions.recover_off_path"] if recover_off_path else [])


def test_usb_runs_with_and_without_contact_manifolds_are_two_cells(tmp_path):
    """Seed 50's run_config.json predates the ``physics`` record: it ran with PhysX's persistent
    contact manifolds, as USB did before 4c602b7, and counts apart from a run that records them
    off (today's USB default) and with one that records them on."""
    import shutil

    old = RESULTS / "usb_seed50_avx2_10346"
    assert "physics" not in json.loads((old / "run_config.json").read_text())
    copies = {}
    for pcm in (False, True):
        copies[pcm] = tmp_path / f"usb_seed50_pcm_{pcm}"
        shutil.copytree(old, copies[pcm])
        config = json.loads((copies[pcm] / "run_config.json").read_text())
        config["physics"] = {"enable_pcm": pcm}
        (copies[pcm] / "run_config.json").write_text(json.dumps(config))
    runs = [summarize_run(r, budget=5000) for r in (old, copies[False], copies[True])]
    groups = group_totals(runs)
    assert [(g.settings, [r.run_dir for r in g.runs]) for g in groups] == [
        ({"physics.enable_pcm": "true"}, [str(old), str(copies[True])]),
        ({"physics.enable_pcm": "false"}, [str(copies[False])])]
    assert groups[1].lines()[0] == ("usb_insertion, autoserl (physics.enable_pcm false): 1 run "
                                    "(seed 50)")
    assert compare_runs(old, copies[False]).settings == [("physics.enable_pcm", True, False)]
    assert compare_runs(old, copies[True]).settings == []


def _page_summary(page_dir: Path) -> tuple[list[Path], str]:
    """The run directories a results page's ``autoserl summary ... --budget 5000`` command names
    (run in the page's folder) and the totals block they give."""
    page = (page_dir / "README.md").read_text()
    runs = summary_command_runs(page_dir)
    assert all((r / "episodes.csv").is_file() for r in runs)
    block = "\n".join(totals_lines([summarize_run(r, budget=5000) for r in runs]))
    assert f"```\n{block}\n```" in page
    return runs, block


#: results pages whose ``autoserl summary`` command sets their runs beside others trained
#: differently: the page, how many runs the command names, lines its totals block must hold
SETTINGS_PAGES = {
    # its four runs beside the l_term 50 runs of seeds 50 and 51, counted apart by the setting
    "lterm10_critics10_updates8": (6, [
        "(interventions.l_term 10): 4 runs (seeds 50, 51, 52, 53)"]),
    # its four runs beside the four l_term 10 runs with the hub, counted apart by the env option
    "noclutter_lterm10_critics10_updates8": (8, [
        "env_options.clutter false): 4 runs (seeds 50, 51, 52, 53)",
        "env_options.clutter –): 4 runs (seeds 50, 51, 52, 53)"]),
    # the hub runs with the paper's recovery and with the option
    "recover_off_path": (8, [
        "interventions.recover_off_path false): 4 runs (seeds 50, 51, 52, 53)",
        "interventions.recover_off_path true): 4 runs (seeds 50, 51, 52, 53)"]),
    # the two plug seeds that reached 50/50 with l_term 50, again with the paper's l_term 10
    "plug_lterm10": (4, [
        "(interventions.l_term 10): 2 runs (seeds 40, 44)",
        "within 5000       0 of 2; best 25/50 (seed 44, step 4036)"]),
    # USB without PCM on seeds 50-53 beside their runs with it, whose configs predate the record
    "usb_nopcm_lterm10": (8, [
        "(physics.enable_pcm false): 4 runs (seeds 50, 51, 52, 53)",
        "(physics.enable_pcm true): 4 runs (seeds 50, 51, 52, 53)",
        "within 5000       0 of 4; best 24/50 (seed 52, step 5000)"]),
    # the l_term 50 learner without PCM on seeds 50-53 beside the runs of seeds 50, 51 with it
    "usb_nopcm_lterm50": (6, [
        "(physics.enable_pcm false): 4 runs (seeds 50, 51, 52, 53)",
        "within 5000       0 of 4; best 37/50 (seed 52, step 5000)",
        "full success      2 of 2 (at steps 7017, 9021)"]),
    # USB trained and evaluated with only DESIGN.md's perturbations beside the default cell;
    # seeds 52 and 53 went on past 5,000 steps
    "usb_legacy_lterm50": (8, [
        '(env_options –, env_options.imperfections "legacy"): 4 runs (seeds 50, 51, 52, 53)',
        "full success      2 of 4 (at steps 6006, 6040)",
        "within 5000       0 of 4; best 43/50 (seed 51, step 5000)",
        "within 5000       0 of 4; best 37/50 (seed 52, step 5000)"]),
    # plug trained and evaluated in the same cell on seeds 40-46, beside the default-cell runs of
    # seeds 40-45 and SERL runs (one demo, no interventions) of seeds 40, 41, 43, 45, 46 there
    "plug_legacy_lterm50": (21, [
        '(env_options –, env_options.imperfections "legacy"): 7 runs '
        "(seeds 40, 41, 42, 43, 44, 45, 46)",
        "within 5000       1 of 7; best 50/50 (seed 43, step 4014)",
        "(env_options {}, env_options.imperfections –): 9 runs "
        "(seeds 40, 41, 41, 42, 42, 43, 44, 44, 45)",
        "within 5000       3 of 9; best 50/50 (seed 44, step 3151)",
        "plug_insertion, serl: 5 runs (seeds 40, 41, 43, 45, 46)",
        "full success      2 of 5 (at steps 4059, 5000)",
        "within 5000       2 of 5; best 50/50 (seed 45, step 4059)"]),
    # plug seeds 40-46 with the intervention steps kept out of the demo buffer, beside their runs
    # with both buffers and SERL's seeds 40, 41, 43, 45, 46
    "iv_demo_buffer": (19, [
        "(interventions.demo_buffer false): 7 runs (seeds 40, 41, 42, 43, 44, 45, 46)",
        "full success      2 of 7 (at steps 3018, 4011)",
        "within 5000       2 of 7; best 50/50 (seed 45, step 3018)",
        "(interventions.demo_buffer true): 7 runs (seeds 40, 41, 42, 43, 44, 45, 46)",
        "within 5000       1 of 7; best 50/50 (seed 43, step 4014)"]),
    # the same ablation on USB seeds 50-53 beside their runs with both buffers; seeds 52 and 53
    # of those went on past 5,000 steps
    "usb_iv_demo_buffer": (8, [
        "(interventions.demo_buffer false): 4 runs (seeds 50, 51, 52, 53)",
        "within 5000       1 of 4; best 50/50 (seed 51, step 5000)",
        "(interventions.demo_buffer true): 4 runs (seeds 50, 51, 52, 53)",
        "full success      2 of 4 (at steps 6006, 6040)",
        "within 5000       0 of 4; best 43/50 (seed 51, step 5000)"]),
    # the state normalizer's floor at 0.001 beside the default 0.01, seeds 50 and 51
    "usb_nopcm_normfloor": (4, [
        "(sac.state_norm_min_std 0.001): 2 runs (seeds 50, 51)",
        "within 5000       0 of 2; best 29/50 (seed 50, step 4057)",
        "(sac.state_norm_min_std 0.01): 2 runs (seeds 50, 51)"]),
}


@pytest.mark.parametrize("page", list(SETTINGS_PAGES))
def test_a_results_page_quotes_the_totals_of_the_settings_it_compares(page):
    # the page's command, run in its folder, prints the block the page quotes
    runs, block = _page_summary(RESULTS.parent / page)
    count, quoted = SETTINGS_PAGES[page]
    assert len(runs) == count
    for line in quoted:
        assert line in block
