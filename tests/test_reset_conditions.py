"""The reset contrast (``autoserl.reset_conditions``, ``autoserl failures --resets``): the draws a
reset seed made are read back from the real simulated cell, a draw that decides the outcome is
found and none is where none does, the run's own cell is the one redrawn, and bad input is
named."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from page_tables import table_cells  # tests/ is on sys.path

from autoserl.atomic import atomic_write_csv
from autoserl.plots import read_rows
from autoserl.reset_conditions import (
    ResetCondition,
    ResetContrast,
    contrast,
    matrix_lines,
    reset_conditions,
    reset_contrasts,
)
from autoserl.trainer import EVAL_EPISODE_FIELDS
from benchmark.envs import make_env, make_eval_env

BIN = Path(sys.executable).parent
RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"
USB_RUN = RESULTS / "usb_nopcm_lterm50" / "usb_seed51_avx2_5000_nopcm_lterm50"
SEEDS = list(range(100, 140))


@pytest.fixture(scope="module")
def usb_env():
    return make_env("usb_insertion")


@pytest.fixture(scope="module")
def usb_conditions(usb_env) -> list[ResetCondition]:
    return reset_conditions(usb_env, SEEDS)


def test_the_draws_of_a_seed_are_read_back_within_the_cells_bounds(usb_conditions):
    for c in usb_conditions:
        assert max(abs(v) for v in c.start_offset_mm) <= 2.0 + 1e-6  # reset error ±2 mm
        assert 0.0 < c.start_rotation_deg <= 0.5 + 1e-6
        # the Franka Hand's pads centre the plug across them (TCP y) and keep it square: it
        # shifts along the pads (±1 mm) and the approach axis (±0.5 mm), pivots about y (±1°)
        gx, gy, gz = c.grasp_offset_mm
        assert abs(gx) <= 1.0 + 1e-6 and gy == 0.0 and abs(gz) <= 0.5 + 1e-6
        rx, ry, rz = c.grasp_rotation_deg
        assert rx == 0.0 and rz == 0.0 and 0.0 < abs(ry) <= 1.0 + 1e-6
    # they vary: the uniform draws span most of their range over 40 seeds
    xs = [c.start_offset_mm[0] for c in usb_conditions]
    assert max(xs) > 1.5 and min(xs) < -1.5
    assert len({c.grasp_offset_mm for c in usb_conditions}) == len(SEEDS)


def test_a_seeds_draws_depend_on_the_seed_only_and_match_the_evaluation_env(usb_env,
                                                                              usb_conditions):
    # the evaluation env rebuilds its scene at every reset; a fresh one, reset once, with a
    # seed the training-mode env drew after 39 others, starts where that one did
    seed = SEEDS[-1]
    eval_env = make_eval_env("usb_insertion")
    try:
        _, info = eval_env.reset(seed=seed)
        offset = (info["start_pose"][:3] - eval_env.unwrapped.reset_pose[:3]) * 1e3
        grasp = eval_env.unwrapped.grasp_offset
    finally:
        eval_env.close()
    assert np.allclose(offset, usb_conditions[-1].start_offset_mm, atol=1e-9)
    assert np.allclose(grasp[:3] * 1e3, usb_conditions[-1].grasp_offset_mm, atol=1e-9)
    (again,) = reset_conditions(usb_env, [SEEDS[0]])
    assert again == usb_conditions[0]


def test_the_ideal_cell_draws_nothing_and_a_contrast_leaves_constant_draws_out():
    env = make_env("usb_insertion", imperfections="off")
    try:
        conditions = reset_conditions(env, [1, 2, 3, 4])
    finally:
        env.close()
    # the arm settles where the same IK puts it every time (0.07 mm from the nominal pose)
    assert len({c.start_offset_mm for c in conditions}) == 1
    assert max(abs(v) for v in conditions[0].start_offset_mm) < 0.1
    assert all(c.grasp_offset_mm is None for c in conditions)
    assert contrast(conditions, [True, False, True, False]) == []


def _synthetic(n: int, seed: int) -> list[ResetCondition]:
    rng = np.random.default_rng(seed)
    return [ResetCondition(seed=i, start_offset_mm=tuple(rng.uniform(-2, 2, 3)),
                           start_rotation_deg=float(rng.uniform(0, 0.5)),
                           grasp_offset_mm=(float(rng.uniform(-1, 1)), 0.0,
                                            float(rng.uniform(-0.5, 0.5))),
                           grasp_rotation_deg=(0.0, float(rng.uniform(-1, 1)), 0.0))
            for i in range(n)]


def test_a_draw_that_decides_the_outcome_is_found_and_the_others_are_not():
    conditions = _synthetic(300, seed=0)
    # a policy that fails exactly when the arm starts on the +y side of home
    success = [c.start_offset_mm[1] < 0 for c in conditions]
    rows = {r.name: r for r in contrast(conditions, success)}
    assert set(rows) == {"start x", "abs(start x)", "start y", "abs(start y)", "start z",
                         "abs(start z)", "start rotation", "grasp x", "abs(grasp x)", "grasp z",
                         "abs(grasp z)", "grasp rotation y", "abs(grasp rotation y)"}
    decisive = rows.pop("start y")
    assert decisive.p_fail_greater == 1.0 and decisive.p_value < 1e-30
    assert decisive.wins_mean < -0.8 and decisive.failures_mean > 0.8
    # none of the other twelve draws passes a 5 % test corrected for the thirteen made
    assert all(r.p_value > 0.05 / 13 and 0.4 < r.p_fail_greater < 0.6 for r in rows.values())
    # a policy whose failures have nothing to do with its start
    rng = np.random.default_rng(1)
    unrelated = contrast(conditions, list(rng.random(300) < 0.5))
    assert len(unrelated) == 13 and all(r.p_value > 0.05 / 13 for r in unrelated)


def test_runs_that_fail_on_opposite_signs_of_a_draw_show_it_per_run_and_not_pooled():
    # one policy fails mostly when the plug is tilted one way in the hand, another the other way
    rng = np.random.default_rng(2)
    runs = []
    for name, sign in (("a", 1.0), ("b", -1.0)):
        conditions = _synthetic(200, seed=3 if sign > 0 else 4)
        tilted = [sign * c.grasp_rotation_deg[1] > 0 for c in conditions]
        success = [bool(rng.random() < (0.2 if t else 0.8)) for t in tilted]
        runs.append((name, conditions, success))
    each = [ResetContrast(name, "usb_insertion", [(name, 1000, sum(s), len(s))], sum(s),
                          len(s) - sum(s), contrast(c, s)) for name, c, s in runs]
    pooled = {r.name: r for r in contrast([c for _, cs, _ in runs for c in cs],
                                          [s for _, _, ss in runs for s in ss])}
    assert pooled["grasp rotation y"].p_value > 0.05
    table = matrix_lines(each)
    row_a, row_b, counts = table[-3], table[-2], table[-1]
    column = table[1].index("grasp rotation y ")
    assert row_a[column:].startswith("0.") and row_a[column:column + 5].endswith("*")
    assert float(row_a[column:column + 4]) > 0.7 and float(row_b[column:column + 4]) < 0.3
    assert row_b[column:column + 5].endswith("*")
    assert counts.strip().startswith("p < 0.05 in (of 2)") and counts[column] == "2"


def test_a_contrast_names_input_it_cannot_use():
    conditions = _synthetic(4, seed=0)
    with pytest.raises(ValueError, match="4 reset conditions for 3 outcomes"):
        contrast(conditions, [True, False, True])
    with pytest.raises(ValueError, match="all won"):
        contrast(conditions, [True] * 4)
    with pytest.raises(ValueError, match="min_each must be at least 1"):
        reset_contrasts([USB_RUN], min_each=0)


def _episode_row(step: int, evaluation: int, episode: int, seed: int, success: bool) -> dict:
    """An ``eval_episodes.csv`` row; the ending columns say a failure ended 10 mm off the axis."""
    ending = {"length": 40 if success else 300, "return": float(success),
              "final_progress": 0.012 if success else 0.0,
              "lateral_offset": 0.0005 if success else 0.010, "stalled_steps": 1,
              "contact_force": 0.0, "clutter_contacts": 0, "box_clipped": 0.0,
              "action_saturation": 0.0, "max_penetration": 0.0}
    row = {"step": step, "evaluation": evaluation, "episode": episode, "seed": seed,
           "success": int(success), **ending}
    assert set(row) == set(EVAL_EPISODE_FIELDS)
    return row


def _run_dir(tmp_path: Path, env_options: dict, outcomes: list[list[bool]]) -> Path:
    """A run directory of the published USB run's config with ``env_options`` and one
    evaluation per entry of ``outcomes`` (reset seeds from 1000 on)."""
    run = tmp_path / "run"
    run.mkdir()
    config = json.loads((USB_RUN / "run_config.json").read_text())
    config["env_options"] = env_options
    (run / "run_config.json").write_text(json.dumps(config))
    rows, seed = [], 1000
    for k, won in enumerate(outcomes):
        for ep, s in enumerate(won):
            rows.append(_episode_row(1000 * (k + 1), k, ep, seed, s))
            seed += 1
    atomic_write_csv(run / "eval_episodes.csv", EVAL_EPISODE_FIELDS, rows)
    return run


def test_failures_resets_redraws_the_runs_own_cell_and_pools_the_evaluations_with_both(
        tmp_path, usb_env):
    # outcomes set by the real draws: an episode wins when its arm started on the -x side
    start_x = [c.start_offset_mm[0] for c in reset_conditions(usb_env, range(1000, 1060))]
    outcomes = [[x < 0 for x in start_x[:30]],
                [False] * 27 + [True] * 3]  # 3 wins: too few to contrast, left out
    run = _run_dir(tmp_path, {"imperfections": {"grasp_variation": False}}, outcomes)
    out = subprocess.run([str(BIN / "autoserl"), "failures", str(run), "--resets",
                          "--resets-json", str(tmp_path / "resets.json")],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "from 1 evaluation with at least 5 of each" in out.stdout
    saved = json.loads((tmp_path / "resets.json").read_text())["pooled"]
    assert [e["step"] for e in saved["evaluations"]] == [1000]
    assert saved["wins"] + saved["failures"] == 30
    rows = {r["name"]: r for r in saved["contrasts"]}
    assert rows["start x"]["p_fail_greater"] == 1.0  # every failure started further +x
    # the run's cell has no grasp variation, so no grasp draw is contrasted
    assert not any("grasp" in name for name in rows)


def test_failures_resets_names_a_run_it_cannot_redraw(tmp_path):
    run = tmp_path / "norun"
    run.mkdir()
    atomic_write_csv(run / "eval_episodes.csv", EVAL_EPISODE_FIELDS,
                     [_episode_row(1000, 0, s, s, bool(s % 2)) for s in range(12)])
    out = subprocess.run([str(BIN / "autoserl"), "failures", str(run), "--resets"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2
    assert "run_config.json naming its task" in out.stderr


PAGE = RESULTS / "failure_causes"
NOHUB = "noclutter_lterm10_critics10_updates8"
PAGE_RECOMPUTED = {
    "usb_nohub": [f"{NOHUB}/usb_seed{s}_avx2_noclutter_7000" for s in (50, 51, 52, 53)],
    "plug": ["plug_lterm10/plug_seed40_avx2_5207", "plug_lterm10/plug_seed44_avx2_5315"],
}


def _smallest_other(contrasts: list[dict]) -> dict:
    return min((c for c in contrasts if c["name"] != "grasp rotation y"),
               key=lambda c: c["p_value"])


def test_the_failure_causes_page_quotes_each_runs_contrast_and_the_runs_logs():
    text = (PAGE / "README.md").read_text()
    saved = {f: json.loads((PAGE / f"{f}.json").read_text())
             for f in ("usb", "plug", "usb_pcm", "usb_nohub", "usb_nopcm")}
    runs = {r["source"]: r for f in ("usb", "plug") for r in saved[f]["runs"]}
    rows = [table_cells(line) for line in text.splitlines() if line.startswith("| [`")]
    assert len(rows) == 30 and {c[0].split("`")[1] for c in rows} == set(runs)
    for cells in rows:
        name, page = cells[0].split("`")[1], cells[0].split("](../")[1].split("/")[0]
        run = runs[name]
        # the evaluations it used are the run's own, with the scores its log has
        logged = {int(r["step"]): int(r["successes"]) for r in
                  read_rows(RESULTS / page / name / "evaluations.csv")}
        steps = [int(s.replace(",", "")) for s in cells[1].split(", ")]
        assert steps == [e["step"] for e in run["evaluations"]]
        assert [logged[s] for s in steps] == [e["wins"] for e in run["evaluations"]]
        assert all(5 <= e["wins"] <= e["episodes"] - 5 for e in run["evaluations"])
        assert cells[2] == f"{run['wins']}/{run['wins'] + run['failures']}"
        tilt = next(c for c in run["contrasts"] if c["name"] == "grasp rotation y")
        assert cells[3] == f"{tilt['p_fail_greater']:.2f}" and cells[4] == f"{tilt['p_value']:.2g}"
        other = _smallest_other(run["contrasts"])
        assert cells[5] == f"{other['p_value']:.2g} ({other['name']})"
    # the count of USB runs per draw at p < 0.05 and at the corrected level
    usb_runs = saved["usb"]["runs"]
    names = [c["name"] for c in usb_runs[0]["contrasts"]]
    counted = {c[0]: c[1:] for c in map(table_cells, text.splitlines()) if c[0] in names}
    assert set(counted) == set(names)
    for draw in names:
        each = [next(c for c in r["contrasts"] if c["name"] == draw) for r in usb_runs]
        low = [c for c in each if c["p_value"] < 0.05]
        assert counted[draw] == [str(len(low)), str(sum(c["p_value"] < 0.05 / 13 for c in each)),
                                 str(sum(c["p_fail_greater"] > 0.5 for c in low))]
    # the pooled rows
    pooled = {c[0].split("`")[1].removesuffix(".json"): c
              for c in map(table_cells, text.splitlines()) if c[0].endswith(".json`)")}
    assert set(pooled) == set(saved)
    for f, cells in pooled.items():
        d = saved[f]["pooled"]
        tilt = next(c for c in d["contrasts"] if c["name"] == "grasp rotation y")
        other = _smallest_other(d["contrasts"])
        assert cells[1:] == [
            str(len(saved[f]["runs"])),
            f"{d['wins']}/{d['wins'] + d['failures']} ({len(d['evaluations'])})",
            f"{tilt['wins_mean']:+.3f}° · {tilt['failures_mean']:+.3f}°",
            f"{tilt['p_fail_greater']:.2f}", f"{tilt['p_value']:.2g}",
            f"{other['p_value']:.2g} ({other['name']})"]
        # a cell's file pools exactly the runs it lists
        assert d["wins"] == sum(r["wins"] for r in saved[f]["runs"])


def _rounded(value):
    if isinstance(value, float):
        return float(f"{value:.10g}")
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_rounded(v) for v in value]
    return value


@pytest.mark.parametrize("name", sorted(PAGE_RECOMPUTED))
def test_the_failure_causes_contrasts_are_drawn_again_from_the_runs(name):
    each, pooled = reset_contrasts([RESULTS / s for s in PAGE_RECOMPUTED[name]])
    saved = json.loads((PAGE / f"{name}.json").read_text())
    assert _rounded(pooled.to_dict()) == _rounded(saved["pooled"])
    assert _rounded([r.to_dict() for r in each]) == _rounded(saved["runs"])


REPLAYS = {  # the replay table's rows: label -> the file of each replay
    "default cell": "default", "no sensor noise": "no_sensor_noise",
    "no wrench drift": "no_wrench_drift", "no reset error": "no_reset_error",
    "no grasp variation": "no_grasp_variation", "grasp: tilt only (±1°)": "grasp_rotation_only",
    "grasp: along the pads only (±1 mm)": "grasp_lateral_only",
    "grasp: along the approach only (±0.5 mm)": "grasp_axial_only",
    "grasp within 1 µm, 1 µrad": "grasp_tiny", "the ideal cell": "ideal"}
REPLAYED = {52: "usb_seed52_avx512_5000_nopcm_lterm50", 53: "usb_seed53_avx512_5000_nopcm_lterm50"}


def _outcomes(path: Path) -> dict[int, bool]:
    return {int(r["seed"]): bool(int(r["success"])) for r in read_rows(path)}


def test_the_failure_causes_replays_are_the_runs_resets_and_the_page_counts_them():
    text = (PAGE / "README.md").read_text()
    for run in REPLAYED.values():
        folder = PAGE / "replays" / run
        # a replay without an override is the run's own logged step-5,000 evaluation, row for row
        logged = {int(r["seed"]): bool(int(r["success"])) for r in
                  read_rows(RESULTS / "usb_nopcm_lterm50" / run / "eval_episodes.csv")
                  if r["step"] == "5000"}
        assert _outcomes(folder / "index4_default.csv") == logged
    rows = {c[0]: c for c in map(table_cells, text.splitlines()) if c[0] in REPLAYS}
    assert set(rows) == set(REPLAYS)
    for label, key in REPLAYS.items():
        for k, seed in enumerate(REPLAYED):
            folder = PAGE / "replays" / REPLAYED[seed]
            won, to_won, to_failed = rows[label][2 + 3 * k: 5 + 3 * k]
            if not (folder / f"index4_{key}.csv").is_file():
                assert (won, to_won, to_failed) == ("–", "", "")
                continue
            base, replay = (_outcomes(folder / f"index4_{name}.csv") for name in ("default", key))
            assert set(replay) == set(base)  # the same 50 resets
            assert won == f"{sum(replay.values())}/50"
            if key != "default":
                assert to_won == str(sum(replay[s] and not base[s] for s in base))
                assert to_failed == str(sum(base[s] and not replay[s] for s in base))
    # seed 52 on all five evaluations' resets
    folder = PAGE / "replays" / REPLAYED[52]
    evaluations: dict[int, set[int]] = {}
    for r in read_rows(RESULTS / "usb_nopcm_lterm50" / REPLAYED[52] / "eval_episodes.csv"):
        evaluations.setdefault(int(r["evaluation"]), set()).add(int(r["seed"]))
    totals = {"default": 0, "no_grasp_variation": 0, "legacy": 0}
    more = [c for c in map(table_cells, text.splitlines())
            if c[0][:1].isdigit() and "(step" in c[0]]
    assert len(more) == 5
    for cells in more:
        index = int(cells[0].split()[0])
        for name, cell in zip(totals, cells[1:]):
            replay = _outcomes(folder / f"index{index}_{name}.csv")
            assert set(replay) == evaluations[index]  # that evaluation's 50 resets
            assert cell == f"{sum(replay.values())}/50"
            totals[name] += sum(replay.values())
    all_row = next(c for c in map(table_cells, text.splitlines()) if c[0] == "all 250")
    assert all_row[1].startswith(f"**{totals['default']}/250")
    assert all_row[2].startswith(f"**{totals['no_grasp_variation']}/250")
    assert all_row[3].startswith(f"**{totals['legacy']}/250")
