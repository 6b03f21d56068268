"""``autoserl summary``'s seed-by-seed comparison of two groups of runs, read against the run
directories of docs/results/plug_legacy_lterm50 (AutoSERL and SERL with one demo on shared
seeds, and the default cell's AutoSERL runs, some seeds run twice)."""

import subprocess
import sys
from pathlib import Path

import pytest
from page_tables import summary_command_runs

from autoserl.plots import read_rows
from autoserl.run_pairs import paired_groups, paired_lines, sign_test
from autoserl.run_summary import summarize_run

PAGE = Path(__file__).resolve().parents[1] / "docs" / "results" / "plug_legacy_lterm50"
USB_PAGE = PAGE.parent / "usb_iv_demo_buffer"
BIN = Path(sys.executable).parent


@pytest.mark.parametrize(("ahead", "behind", "p"), [
    (0, 0, 1.0), (1, 0, 1.0), (3, 1, 0.625), (1, 3, 0.625), (4, 0, 0.125), (6, 1, 0.125),
    (7, 0, 0.015625), (5, 5, 1.0), (9, 1, 0.021484375)])
def test_sign_test_is_the_exact_two_sided_binomial(ahead, behind, p):
    assert sign_test(ahead, behind) == pytest.approx(p, abs=1e-12)


def test_sign_test_rejects_negative_counts():
    with pytest.raises(ValueError, match="non-negative"):
        sign_test(-1, 2)


def _runs(*names: str) -> list:
    return [summarize_run(PAGE / name, budget=5000) for name in names]


def test_autoserl_and_serl_on_shared_seeds_are_paired_and_counted():
    runs = _runs(*(f"plug_seed{s}_avx512_5000_legacy_lterm50" for s in (40, 41, 43)),
                 *(f"serl1_plug_seed{s}_avx512_5000_legacy" for s in (40, 43, 45)))
    [paired] = paired_groups(runs)
    assert (paired.a.method, paired.b.method) == ("autoserl", "serl")
    # seed 41 has no SERL run and seed 45 no AutoSERL run here: only 40 and 43 pair
    assert [p.seed for p in paired.pairs] == [40, 43]
    assert [p.ahead for p in paired.pairs] == ["B", "A"]
    # a SERL run records no interventions block: one difference, not one per l_term, th1, ...
    assert paired.differs == ["interventions", "method"]
    lines = paired_lines(runs)
    assert "  seed 40           A 43/50 (step 4120) · B 50/50 (step 5000) · B" in lines
    assert "  ahead             A on 1 (seed 43), B on 1 (seed 40), level on 0" in lines
    assert "  sign test         p = 1 (two-sided, over the 2 seeds not level)" in lines
    assert "  mean best         A 46.5/50 · B 46.5/50" in lines


def test_a_seed_run_twice_in_a_group_is_left_out_and_named():
    default = PAGE.parent / "critics10_updates8"
    runs = _runs("plug_seed41_avx512_5000_legacy_lterm50", "plug_seed43_avx512_5000_legacy_lterm50")
    runs += [summarize_run(default / name, budget=5000)
             for name in ("plug_seed41_7000", "plug_seed41_avx512_8000", "plug_seed43_avx512_8000")]
    [paired] = paired_groups(runs)
    assert paired.differs == ["env_options", "env_options.imperfections"]
    assert [p.seed for p in paired.pairs] == [43] and paired.repeated == [41]
    assert paired.lines()[-1] == "  left out          seed 41 (run more than once in a group)"


def test_runs_of_one_group_only_print_no_pairs():
    runs = _runs("plug_seed40_avx512_5000_legacy_lterm50", "plug_seed43_avx512_5000_legacy_lterm50")
    assert paired_groups(runs) == [] and paired_lines(runs) == []


def _page_pairs(page_dir: Path) -> list:
    """The runs a results page's ``autoserl summary ... --budget 5000`` names (run in its folder)
    once the page is checked to quote the paired blocks they give."""
    runs = [summarize_run(run, budget=5000) for run in summary_command_runs(page_dir)]
    block = "\n".join(paired_lines(runs))
    assert f"```\n{block}\n```" in (page_dir / "README.md").read_text()
    return runs


def test_the_page_quotes_the_comparison_its_runs_give():
    runs = _page_pairs(PAGE)
    serl = next(p for p in paired_groups(runs) if p.b.method == "serl"
                and "env_options.imperfections" not in p.differs)
    assert [p.seed for p in serl.pairs] == sorted(r.seed for r in runs if r.method == "serl")


def test_the_demo_buffer_page_pairs_each_ablation_run_with_its_seeds_autoserl_run():
    runs = _page_pairs(PAGE.parent / "iv_demo_buffer")
    ablation = next(p for p in paired_groups(runs) if p.differs == ["interventions.demo_buffer"])
    ablated = sorted(r.seed for r in runs if r.settings.get("interventions.demo_buffer") == "false")
    assert [p.seed for p in ablation.pairs] == ablated == list(range(40, 47))


def test_the_usb_demo_buffer_page_pairs_each_ablation_run_with_its_seeds_autoserl_run():
    # the runs with both buffers went on past 5,000 steps on seeds 52 and 53; --budget 5000 pairs
    # their best within it
    runs = _page_pairs(USB_PAGE)
    [ablation] = paired_groups(runs)
    assert ablation.differs == ["interventions.demo_buffer"]
    ablated = sorted(r.seed for r in runs if r.settings.get("interventions.demo_buffer") == "false")
    assert [p.seed for p in ablation.pairs] == ablated == list(range(50, 54))


@pytest.mark.parametrize("seed", [51, 53])
def test_the_usb_demo_buffer_page_runs_on_are_the_budget_runs_row_for_row(seed):
    # seeds 51 and 53 were run again to 7,000 steps from step 0: the same steps, and the same
    # evaluations except the one near 5,000 (the shorter run evaluates at its last step)
    short, long = (USB_PAGE / f"usb_seed{seed}_avx512_{n}_legacy_nodemoiv" for n in (5000, 7000))
    steps = [(run / "steps.csv").read_text().splitlines() for run in (short, long)]
    assert len(steps[0]) == 5001 and steps[1][:5001] == steps[0] and len(steps[1]) == 7001
    # every column but the wall time
    evaluations = [[{k: v for k, v in row.items() if k != "wall_time"}
                    for row in read_rows(run / "evaluations.csv")] for run in (short, long)]
    assert evaluations[1][:-3] == evaluations[0][:-1]
    assert evaluations[0][-1]["step"] == "5000" and int(evaluations[1][-3]["step"]) > 5000


def test_the_usb_demo_buffer_page_quotes_the_runs_past_the_budget():
    page = (USB_PAGE / "README.md").read_text()
    for seed in (51, 53):
        name = f"usb_seed{seed}_avx512_7000_legacy_nodemoiv"
        _, *lines = summarize_run(USB_PAGE / name).lines()
        assert f"\n{name}: usb_insertion, autoserl, seed {seed}, logged to step 7000\n" in page
        for line in lines:
            assert f"\n{line}\n" in page, line
    runs = [summarize_run(USB_PAGE / name) for name in (
        "../usb_legacy_lterm50/usb_seed53_avx512_7000_legacy_lterm50",
        "usb_seed53_avx512_7000_legacy_nodemoiv")]
    pair = next(line for line in paired_lines(runs) if line.startswith("  seed 53"))
    assert f"`{pair.strip()}`" in page


def test_the_command_prints_the_paired_block():
    out = subprocess.run(
        [BIN / "autoserl", "summary", PAGE / "plug_seed45_avx512_5000_legacy_lterm50",
         PAGE / "serl1_plug_seed45_avx512_5000_legacy", "--budget", "5000"],
        capture_output=True, text=True, check=True).stdout
    assert "paired by seed (best within 5000)" in out
    assert "  seed 45           A 44/50 (step 5000) · B 50/50 (step 4059) · B" in out
