"""``autoserl failures``: how failed evaluation episodes ended, from per-episode rows."""

from __future__ import annotations

from pathlib import Path

import pytest
from page_tables import table_cells
from test_evaluation import CoinEnv  # tests/ is on sys.path (pytest prepend import mode)

from autoserl.atomic import atomic_write_csv
from autoserl.cli import main
from autoserl.evaluation import EPISODE_COLUMNS, PHANTOM_PENETRATION, EvalResult, evaluate
from autoserl.failures import FailureCriteria, read_failures, run_failures
from autoserl.plots import read_rows
from autoserl.trainer import EVAL_EPISODE_FIELDS

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results" / "critics10_updates8"


def _result(offsets, success, stalled, clutter, forces, progress=None) -> EvalResult:
    n = len(success)
    return EvalResult(
        successes=sum(success), episodes=n, seeds=list(range(n)), success=success,
        lengths=[40 if s else 300 for s in success], returns=[float(s) for s in success],
        final_progress=progress or [0.0] * n, lateral_offset=offsets, stalled_steps=stalled,
        contact_force=forces, clutter_contacts=clutter, box_clipped=[0.0] * n,
        action_saturation=[0.0] * n, max_penetration=[0.0] * n)


def test_a_replay_table_is_tallied_over_its_failed_episodes_only(tmp_path):
    # the success ends 30 mm off the axis, in the clutter, still: none of it may be counted
    result = _result(offsets=[0.0300, 0.0005, 0.0015, 0.0120, 0.0250],
                     success=[True, False, False, False, False],
                     stalled=[300, 280, 40, 50, 1], clutter=[9, 0, 0, 3, 12],
                     forces=[500.0, 43.0, 19.0, 0.0, 7.0],
                     progress=[0.012, 0.0072, 0.001, 0.0050, -0.0001])
    table = atomic_write_csv(tmp_path / "replay.csv", EPISODE_COLUMNS, result.episode_rows())
    (tally,) = read_failures(table)
    assert tally.step is None and tally.episodes == 5 and tally.failed == 4
    assert tally.near_axis == 2          # 0.5 and 1.5 mm, not 12 or 25
    # gone in: the two near misses 7.2 and exactly 1 mm deep, not the one 5 mm below the
    # entry face's plane 12 mm beside the axis (beside the port), nor the success
    assert tally.went_in == 2
    assert tally.clutter == 2 and tally.stalled == 2   # stalled: 280 and exactly 50 steps
    assert tally.median_lateral_offset == pytest.approx(0.00675)
    assert tally.median_force == pytest.approx(13.0)
    assert tally.offset_text() == "6.8 mm (0.5–25.0)"
    # the thresholds are the caller's: at 1 mm only the 0.5 mm miss is near the axis
    strict_criteria = FailureCriteria(near_axis=0.001, stalled_steps=281, went_in=0.005)
    (strict,) = read_failures(table, strict_criteria)
    assert strict.near_axis == 1 and strict.stalled == 0 and strict.went_in == 1


def test_an_env_without_offsets_or_forces_shows_a_dash_not_a_number(tmp_path):
    result = evaluate(lambda obs: obs * 0, CoinEnv(p=0.3), episodes=20, seed=5)
    table = atomic_write_csv(tmp_path / "coin.csv", EPISODE_COLUMNS, result.episode_rows())
    (tally,) = read_failures(table)
    assert tally.failed == 20 - result.successes > 0
    assert tally.cells() == ["replay", f"{tally.failed} of 20", "–", "0", "0", "0", "0", "–"]


def test_a_run_is_tallied_per_evaluation_and_agrees_with_its_evaluations_log():
    run = RESULTS / "usb_seed46_avx2_10000"
    report = run_failures(run)
    assert (report.task, report.seed) == ("usb_insertion", 46)
    evaluations = {int(r["step"]): int(r["successes"]) for r in read_rows(run / "evaluations.csv")}
    assert [t.step for t in report.tallies] == [6018, 7004, 8012, 9000, 10000]
    for t in report.tallies:
        assert (t.episodes, t.failed) == (50, 50 - evaluations[t.step])
    # the trainer's own columns lead every row of the table read (this run was written before
    # the trainer added max_penetration, its last column)
    assert EVAL_EPISODE_FIELDS[-1] == "max_penetration"
    assert list(read_rows(run / "eval_episodes.csv")[0]) == EVAL_EPISODE_FIELDS[:-1]


@pytest.mark.parametrize("source, first, last", [
    ("usb_seed46_avx2_10000", 0, None),
    ("usb_seed47_avx2_10000", 0, None),
    ("usb_seed48_avx2_15000", 0, 6000),     # the page's section on the first 6,000 steps
    ("usb_seed48_avx2_15000", 6001, None),  # and the one that follows the run to 15,000
    ("usb_seed49_avx2_15000", 0, 6000),
    ("usb_seed49_avx2_15000", 6001, None),
    ("usb_seed50_avx2_10346", 0, None),
    ("usb_seed51_avx2_10505", 0, None),
])
def test_the_results_page_quotes_the_tables_the_command_prints(source, first, last):
    page = (RESULTS / "README.md").read_text()
    header, *rows = run_failures(RESULTS / source).lines(markdown=True)[2:]
    separator, *rows = rows
    steps = [int(row.split("|")[1]) for row in rows]
    shown = [row for row, step in zip(rows, steps) if first <= step <= (last or step)]
    assert len(shown) >= 5  # each table on the page spans at least five evaluations
    assert "\n".join([header, separator, *shown]) in page


def test_bad_input_names_the_problem_and_the_fix(tmp_path, capsys):
    old_run = RESULTS / "usb_seed40_10000"   # trained before per-episode rows were logged
    with pytest.raises(ValueError, match="no eval_episodes.csv.*--episodes-csv"):
        read_failures(old_run)
    with pytest.raises(ValueError, match="lacks the column"):
        read_failures(old_run / "evaluations.csv")
    with pytest.raises(ValueError, match="no such run directory or episode table"):
        read_failures(tmp_path / "missing.csv")
    assert main(["failures", str(tmp_path / "missing.csv")]) == 2
    assert "no such run directory" in capsys.readouterr().err
    assert main(["failures", "--near-axis-mm", "0", str(old_run)]) == 2
    assert "--near-axis-mm must be positive" in capsys.readouterr().err
    assert main(["failures", "--went-in-mm", "-1", str(old_run)]) == 2
    assert "--went-in-mm must be positive" in capsys.readouterr().err
    # a shell glob over a results page takes in its plots too
    png = next((RESULTS.parent / "usb_nopcm_lterm50").glob("*.png"))
    assert main(["failures", str(png)]) == 2
    assert f"{png} is not a CSV table" in capsys.readouterr().err
    assert main(["failures", "--resets-min-each", "0", str(old_run)]) == 2
    assert "--resets-min-each must be at least 1" in capsys.readouterr().err


def test_the_command_prints_one_table_per_source(capsys):
    assert main(["failures", "--markdown", str(RESULTS / "usb_seed47_avx2_10000")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "usb_seed47_avx2_10000 (usb_insertion, seed 47): failed evaluation episodes"
    assert out[4].startswith("| 6197 | 30 of 50 | 12.5 mm (2.3–29.2) | 0 | 0 | 27 | 0 |")
    assert out[-2].startswith("| 9110 | 10 of 50 | 5.2 mm (0.6–18.1) | 3 | 1 | 6 | 3 |")
    assert out[-1].startswith("| 10000 | 3 of 50 | 5.7 mm (3.5–11.2) | 0 | 0 | 2 | 1 |")


@pytest.mark.parametrize("seed", [50, 51, 52, 53])
def test_the_no_clutter_page_quotes_each_runs_rows_and_its_drawn_replay(seed):
    # docs/results/noclutter_lterm10_critics10_updates8: one table for all seeds, a seed column
    # in front, the drawn replay of the step-5,000 resets as the row "5000, drawn"
    page_dir = RESULTS.parent / "noclutter_lterm10_critics10_updates8"
    page = (page_dir / "README.md").read_text()
    run = page_dir / f"usb_seed{seed}_avx2_noclutter_7000"
    rows = run_failures(run).lines(markdown=True)[4:]
    (drawn,) = run_failures(run / "replay4_sampled.csv").lines(markdown=True)[4:]
    assert len(rows) == 7  # one per evaluation, to step 7,000
    for row in [*rows, drawn.replace("| replay |", "| 5000, drawn |")]:
        assert f"| {seed} {row}" in page, row


def _replayed_outcomes(run: Path, index: int, step: int,
                       replay: Path) -> tuple[list[int], list[int]]:
    """The successes of a run's ``index``-th evaluation (at ``step``) and of its replay, after
    checking the replay played the same 50 resets in the same order."""
    own = [r for r in read_rows(run / "eval_episodes.csv") if int(r["evaluation"]) == index]
    other = read_rows(replay)
    assert int(own[0]["step"]) == step and len(own) == len(other) == 50
    assert [r["seed"] for r in own] == [r["seed"] for r in other]  # the same resets
    return [int(r["success"]) for r in own], [int(r["success"]) for r in other]


# docs/results/noclutter_lterm10_critics10_updates8, "The same checkpoints in the other cell":
# (seed, trained, step, run directory, evaluation index, replay in the other cell)
_OTHER_CELL = [
    (50, "without the hub", 5000, "usb_seed50_avx2_noclutter_7000", 4, "replay4_with_hub.csv"),
    (51, "without the hub", 5000, "usb_seed51_avx2_noclutter_7000", 4, "replay4_with_hub.csv"),
    (52, "without the hub", 5000, "usb_seed52_avx2_noclutter_7000", 4, "replay4_with_hub.csv"),
    (53, "without the hub", 5000, "usb_seed53_avx2_noclutter_7000", 4, "replay4_with_hub.csv"),
    (50, "with the hub", 5000, "../lterm10_critics10_updates8/usb_seed50_avx2_5000_steps", 4,
     "replay4_without_hub.csv"),
    (51, "with the hub", 5000, "../lterm10_critics10_updates8/usb_seed51_avx2_5000_steps", 4,
     "replay4_without_hub.csv"),
    (52, "with the hub", 5000, "../lterm10_critics10_updates8/usb_seed52_avx2_5000", 4,
     "replay4_without_hub.csv"),
    (53, "with the hub", 5000, "../lterm10_critics10_updates8/usb_seed53_avx2_5000", 4,
     "replay4_without_hub.csv"),
    (50, "with the hub", 12000, "../lterm10_critics10_updates8/usb_seed50_avx2_12000", 11,
     "replay11_without_hub.csv"),
    (51, "with the hub", 12000, "../lterm10_critics10_updates8/usb_seed51_avx2_12000", 11,
     "replay11_without_hub.csv"),
]


@pytest.mark.parametrize("seed, trained, step, run_name, index, replay", _OTHER_CELL)
def test_the_other_cell_rows_are_counted_from_the_replays(seed, trained, step, run_name, index,
                                                          replay):
    page_dir = RESULTS.parent / "noclutter_lterm10_critics10_updates8"
    page = (page_dir / "README.md").read_text()
    run = page_dir / run_name
    mine, theirs = _replayed_outcomes(run, index, step, run / replay)
    both = sum(a and b for a, b in zip(mine, theirs))
    cell = "with it" if trained == "without the hub" else "without it"
    assert (f"| {seed} | {trained} | {step:,} | {sum(mine)}/50 | {sum(theirs)}/50 {cell} | {both} "
            f"| {sum(mine) - both} | {sum(theirs) - both} |") in page
    (row,) = run_failures(run / replay).lines(markdown=True)[4:]
    assert row.replace("| replay |", f"| {seed} | {trained} | {step} |") in page, row


PLUG_LEGACY = RESULTS.parent / "plug_legacy_lterm50"
PLUG_LEGACY_SEEDS = range(40, 47)  # the page's AutoSERL runs in DESIGN.md's cell
SERL_SEEDS = (40, 41, 43, 45, 46)  # the page's SERL runs with the one demo
IV_DEMO_BUFFER_SEEDS = range(40, 47)  # the ablation runs of docs/results/iv_demo_buffer
USB_IV_DEMO_BUFFER_SEEDS = range(50, 54)  # and of docs/results/usb_iv_demo_buffer


@pytest.mark.parametrize("task, seed", [*[("plug", seed) for seed in PLUG_LEGACY_SEEDS],
                                        *[("usb", seed) for seed in range(50, 54)]])
def test_the_legacy_pages_count_their_default_cell_replays(task, seed):
    # docs/results/{plug,usb}_legacy_lterm50: a checkpoint trained in DESIGN.md's cell, replayed
    # on its step-5,000 resets with every imperfection on; the table counts both ways of flipping
    page_dir = RESULTS.parent / f"{task}_legacy_lterm50"
    # the run's directory names the step it was trained to (5,000, or more where it went on)
    (run,) = page_dir.glob(f"{task}_seed{seed}_avx512_*_legacy_lterm50")
    mine, theirs = _replayed_outcomes(
        run, 4, 5000, page_dir / "replays" / f"{task}_seed{seed}_index4_default_cell.csv")
    lost = sum(a and not b for a, b in zip(mine, theirs))
    gained = sum(b and not a for a, b in zip(mine, theirs))
    assert (f"| {seed} | {sum(mine)}/50 | {sum(theirs)}/50 | {lost} | {gained} |"
            in (page_dir / "README.md").read_text())


@pytest.mark.parametrize("label, run_name", [
    *[(str(seed), f"plug_seed{seed}_avx512_5000_legacy_lterm50") for seed in PLUG_LEGACY_SEEDS],
    *[(f"{seed} (SERL)", f"serl1_plug_seed{seed}_avx512_5000_legacy") for seed in SERL_SEEDS]])
def test_the_plug_legacy_page_quotes_its_failures(label, run_name):
    # docs/results/plug_legacy_lterm50: the AutoSERL runs and the SERL runs
    _assert_quotes_last_failures(PLUG_LEGACY, label, PLUG_LEGACY / run_name)


@pytest.mark.parametrize("seed", IV_DEMO_BUFFER_SEEDS)
def test_the_demo_buffer_page_quotes_its_failures(seed):
    page_dir = RESULTS.parent / "iv_demo_buffer"
    _assert_quotes_last_failures(page_dir, str(seed),
                                 page_dir / f"plug_seed{seed}_avx512_5000_legacy_nodemoiv")


@pytest.mark.parametrize("seed", USB_IV_DEMO_BUFFER_SEEDS)
def test_the_usb_demo_buffer_page_quotes_its_failures(seed):
    page_dir = RESULTS.parent / "usb_iv_demo_buffer"
    _assert_quotes_last_failures(page_dir, str(seed),
                                 page_dir / f"usb_seed{seed}_avx512_5000_legacy_nodemoiv")


@pytest.mark.parametrize("seed", [51, 53])
def test_the_usb_demo_buffer_page_quotes_the_failures_past_the_budget(seed):
    page_dir = RESULTS.parent / "usb_iv_demo_buffer"
    _assert_quotes_last_failures(page_dir, str(seed),
                                 page_dir / f"usb_seed{seed}_avx512_7000_legacy_nodemoiv")


def _assert_quotes_last_failures(page_dir: Path, label: str, run: Path) -> None:
    """The page's failures table (a subset of `autoserl failures`'s columns) has the run's last
    two evaluations, under ``label``."""
    page = (page_dir / "README.md").read_text()
    for line in run_failures(run).lines(markdown=True)[-2:]:
        step, failed, offset, near, _, clutter, still, _ = table_cells(line)
        assert (f"| {label} | {int(step):,} | {failed.split(' of ')[0]} | {offset} | {near} "
                f"| {clutter} | {still} |") in page, line


@pytest.mark.parametrize("seed", PLUG_LEGACY_SEEDS)
def test_the_plug_legacy_page_quotes_its_deep_contacts(seed):
    # the >2 mm contacts of the step-5,000 evaluation and of its replay in the default cell
    def deep(rows: list[dict]) -> str:
        over = [r for r in rows if float(r["max_penetration"]) > PHANTOM_PENETRATION]
        failed = sum(not int(r["success"]) for r in over)
        return f"{len(over)} ({failed} / {sum(not int(r['success']) for r in rows)})"

    run = PLUG_LEGACY / f"plug_seed{seed}_avx512_5000_legacy_lterm50"
    own = [r for r in read_rows(run / "eval_episodes.csv") if int(r["evaluation"]) == 4]
    replay = read_rows(PLUG_LEGACY / "replays" / f"plug_seed{seed}_index4_default_cell.csv")
    assert f"| {seed} | {deep(own)} | {deep(replay)} |" in (PLUG_LEGACY / "README.md").read_text()


@pytest.mark.parametrize("seed, pcm, quoted", [
    (52, "on", "| seed 52, step 5,000 | on (as trained) | 22/50 (the run's own evaluation: 22/50) "
               "| 12 (7.9–15.9 mm) | 7 | 15.90 mm |"),
    (52, "off", "| seed 52, step 5,000 | off | 24/50 | 0 | – | 0.30 mm |"),
    (53, "on", "| seed 53, step 5,000 | on (as trained) | 9/50 (the run's own: 9/50) "
               "| 7 (2.2–10.6 mm) | 6 | 10.61 mm |"),
    (53, "off", "| seed 53, step 5,000 | off | 7/50 | 0 | – | 0.36 mm |"),
])
def test_the_phantom_contacts_page_quotes_its_replay_tables(seed, pcm, quoted):
    page = Path(__file__).resolve().parents[1] / "docs" / "results" / "phantom_contacts"
    assert quoted in (page / "README.md").read_text()
    rows = read_rows(page / f"usb_seed{seed}_offpath_eval4_pcm_{pcm}.csv")
    depth = [1000 * float(r["max_penetration"]) for r in rows]
    phantom = [r for r, d in zip(rows, depth) if d > 1000 * PHANTOM_PENETRATION]
    cells = table_cells(quoted)
    assert cells[2].startswith(f"{sum(r['success'] == '1' for r in rows)}/{len(rows)}")
    assert cells[3].startswith(str(len(phantom)))
    if phantom:
        low, high = min(1000 * float(r["max_penetration"]) for r in phantom), max(depth)
        assert f"({low:.1f}–{high:.1f} mm)" in cells[3]
        assert cells[4] == str(sum(r["success"] == "0" for r in phantom))
    assert cells[5] == f"{max(depth):.2f} mm"


def test_the_phantom_contacts_page_quotes_the_plugs_replay_table():
    page = Path(__file__).resolve().parents[1] / "docs" / "results" / "phantom_contacts"
    rows = read_rows(page / "plug_seed44_lterm10_eval2_pcm_on.csv")
    phantom = [r for r in rows if float(r["max_penetration"]) > PHANTOM_PENETRATION]
    deep = sorted(1000 * float(r["max_penetration"]) for r in phantom)
    failed = sum(r["success"] == "0" for r in phantom)
    text = " ".join((page / "README.md").read_text().split())
    assert (f"{sum(r['success'] == '1' for r in rows)}/50 (the run's own: 8/50), {len(deep)} "
            f"episodes with a penetration over 2 mm ({deep[0]:.2f}, {deep[1]:.2f} and "
            f"{deep[2]:.2f} mm), all {failed} failed") in text
