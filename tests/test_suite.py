"""`autoserl-bench run` / `report` on the kinematic cell: experiments as data, shared runs run
once, local processes and Ray give the same records, a killed suite repeats no finished run, and
the report renders in a headless browser with every table and figure."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchmark.suite.experiments import load_suite
from benchmark.suite.report import write_report
from benchmark.suite.runner import RECORD, load_record, run_dir, run_suite

BIN = Path(sys.executable).parent

SUITE = """
[defaults]
seeds = [40]
eval_every = 100
eval_episodes = 2
learner_threads = 1

[methods.autoserl]
kind = "rl"
method = "autoserl"
num_demos = 1
sac = { batch_size = 32 }
train = { learning_starts = 30 }

[methods."th1-0.005"]
kind = "rl"
method = "autoserl"
num_demos = 1
sac = { batch_size = 32 }
train = { learning_starts = 30 }
interventions = { th1 = 0.005 }

[methods.serl]
kind = "rl"
method = "serl"
num_demos = 3
sac = { batch_size = 32 }
train = { learning_starts = 30 }

[methods.hil-serl]
kind = "rl"
method = "serl"
num_demos = 3
human = true
sac = { batch_size = 32 }
train = { learning_starts = 30 }

[methods.bc]
kind = "bc"
num_demos = { insertion = 3 }
sac = { batch_size = 32 }

[methods.miles]
kind = "miles"
num_demos = 1
sac = { batch_size = 32 }

[experiments.table1]
title = "SERL vs AutoSERL"
tasks = ["kinematic_insertion"]
methods = ["serl", "autoserl"]
[experiments.table1.budget_steps]
kinematic_insertion = 400

[experiments.table3]
title = "AutoSERL vs BC and MILES"
tasks = ["kinematic_insertion"]
methods = ["autoserl", "bc", "miles"]
[experiments.table3.budget_steps]
kinematic_insertion = 400

[experiments.table2]
title = "AutoSERL vs HIL-SERL"
tasks = ["kinematic_insertion"]
methods = ["th1-0.005", "hil-serl"]
[experiments.table2.budget_steps]
kinematic_insertion = 400
"""

VOLATILE = {"wall_clock_s", "host", "code_version", "wall_time", "resumed"}


@pytest.fixture(scope="module")
def suite_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("suite") / "experiments.toml"
    path.write_text(SUITE)
    return path


@pytest.fixture(scope="module")
def local_results(suite_file, tmp_path_factory):
    """The whole test suite run once in two local processes."""
    suite = load_suite(suite_file)
    results = tmp_path_factory.mktemp("local")
    status = run_suite(suite.runs(suite.select(["all"])), results, jobs=2, progress=False)
    assert status.ok, status.failed
    assert len(status.done) == 5
    return results


def stable(record):
    if isinstance(record, dict):
        return {k: stable(v) for k, v in record.items() if k not in VOLATILE}
    if isinstance(record, list):
        return [stable(v) for v in record]
    return record


def test_the_file_resolves_to_distinct_runs_and_names_its_mistakes(suite_file, tmp_path):
    suite = load_suite(suite_file)
    runs = suite.runs(suite.select(["all"]))
    # autoserl (in two experiments) and th1-0.005 (the default th1) are one run
    assert len(runs) == 5
    assert {r.num_demos for r in runs if r.kind == "bc"} == {3}
    with pytest.raises(ValueError, match="unknown experiment"):
        suite.select(["table9"])
    bad = tmp_path / "bad.toml"
    bad.write_text(SUITE.replace('methods = ["serl", "autoserl"]', 'methods = ["sarl"]'))
    with pytest.raises(ValueError, match=r"methods \['sarl'\] are not defined"):
        load_suite(bad)
    # a suite-wide eval_policy reaches every RL run, and makes them other runs
    sampled = tmp_path / "sampled.toml"
    sampled.write_text(SUITE.replace("[defaults]\n", '[defaults]\neval_policy = "sampled"\n', 1))
    sampled_suite = load_suite(sampled)
    rl = [r for r in sampled_suite.runs(sampled_suite.select(["all"])) if r.kind == "rl"]
    assert rl and all(r.settings["train"]["eval_policy"] == "sampled" for r in rl)
    assert {r.key for r in rl}.isdisjoint(r.key for r in runs)
    # the shipped suite parses, and its quick version keeps every method on every task
    shipped = load_suite(quick=True)
    specs = shipped.runs(shipped.select(["all"]))
    keys = {s.key for s in specs}
    for exp in shipped.experiments.values():
        cells = {(task, method) for task, method, _, _ in exp.runs}
        assert cells == {(t, m) for t in exp.tasks for m in exp.methods}
        assert {spec.key for *_, spec in exp.runs} <= keys
    assert all(s.steps == 250 and s.settings["train"]["eval_episodes"] == 2 for s in specs)


def test_processes_and_ray_give_the_same_records_and_nothing_runs_twice(suite_file, tmp_path,
                                                                        local_results):
    suite = load_suite(suite_file)
    specs = suite.runs(suite.select(["all"]))
    local = local_results
    records = {s.key: load_record(local, s) for s in specs}
    assert all(r is not None for r in records.values())
    hil = next(r for r in records.values() if r["spec"]["method"] == "hil-serl")
    assert sum(e["intervention_steps"] for e in hil["episode_curve"]) > 0  # the human acted
    mtimes = {s.key: (run_dir(local, s) / RECORD).stat().st_mtime_ns for s in specs}
    again = run_suite(specs, local, jobs=2, progress=False)
    assert again.done == [] and len(again.skipped) == 5
    assert mtimes == {s.key: (run_dir(local, s) / RECORD).stat().st_mtime_ns for s in specs}

    on_ray = tmp_path / "ray"
    status = run_suite(specs, on_ray, ray_address="local", progress=False)
    assert status.ok, status.failed
    for s in specs:
        assert stable(load_record(on_ray, s)) == stable(records[s.key]), s.name


def test_a_finished_run_recorded_by_other_code_is_kept_and_named(suite_file, tmp_path,
                                                                 local_results, caplog):
    suite = load_suite(suite_file)
    specs = suite.runs(suite.select(["all"]))
    results = tmp_path / "results"
    shutil.copytree(local_results, results)
    record_file = run_dir(results, specs[0]) / RECORD
    record = json.loads(record_file.read_text())
    record["code_version"] = "0123456789ab"
    record_file.write_text(json.dumps(record))
    with caplog.at_level("WARNING", logger="benchmark.suite.runner"):
        status = run_suite(specs, results, jobs=1, progress=False)
    assert status.done == [] and len(status.skipped) == len(specs)
    warned = [r.getMessage() for r in caplog.records if "0123456789ab" in r.getMessage()]
    assert len(warned) == 1 and "1 finished run(s)" in warned[0] and specs[0].name in warned[0]


def test_killing_the_suite_repeats_no_finished_run(suite_file, tmp_path):
    results = tmp_path / "results"
    cmd = [str(BIN / "autoserl-bench"), "run", "all", "--file", str(suite_file), "--results",
           str(results), "--jobs", "1", "--no-progress", "--no-report"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while not list(results.glob("runs/*/*/record.json")) and time.monotonic() < deadline:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = list(results.glob("runs/*/*/record.json"))
    assert 1 <= len(finished) < 5
    before = {p: p.stat().st_mtime_ns for p in finished}
    suite = load_suite(suite_file)
    status = run_suite(suite.runs(suite.select(["all"])), results, jobs=1, progress=False)
    assert status.ok, status.failed
    assert len(status.skipped) == len(finished) and len(status.done) == 5 - len(finished)
    assert before == {p: p.stat().st_mtime_ns for p in finished}


def test_the_report_renders_every_table_and_figure_in_a_headless_browser(suite_file, tmp_path,
                                                                         local_results):
    suite = load_suite(suite_file)
    results = local_results
    out = write_report(suite, results, tmp_path / "report")
    assert out["tables"] == ["table1", "table2", "table3", "critic"]
    rl_runs = [s for s in suite.runs(suite.select(["all"])) if s.kind == "rl"]
    assert all(load_record(results, s)["critic"]["transitions"] >= 0 for s in rl_runs)
    assert {"table1_success", "table2_success", "table3_success", "interventions",
            "trajectory"} <= set(out["figures"])
    md = out["markdown"].read_text()
    assert "paper SERL" in md and "not run" not in md
    # Load the page in Chromium and let it report what it rendered.
    page = tmp_path / "check.html"
    probe = ("<script>window.addEventListener('load', () => { const imgs = [...document.images];"
             "document.body.setAttribute('data-check', JSON.stringify({tables: [...document."
             "querySelectorAll('table')].map(t => [t.id, t.rows.length]), images: imgs.map(i =>"
             " [i.id, i.complete && i.naturalWidth > 0])}));});</script>")
    page.write_text(out["html"].read_text().replace("</body>", probe + "</body>"))
    chromium = shutil.which("chromium")
    assert chromium, "Chromium is needed for this test: scripts/test.sh installs it"
    dom = subprocess.run(
        [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         f"--user-data-dir={tmp_path / 'chrome'}", "--virtual-time-budget=5000", "--dump-dom",
         page.as_uri()], capture_output=True, text=True, timeout=120).stdout
    start = dom.index("data-check=\"") + len("data-check=\"")
    check = json.loads(dom[start:dom.index("\"", start)].replace("&quot;", "\""))
    assert [t[0] for t in check["tables"]] == ["table1", "table2", "table3", "critic"]
    assert all(rows == 2 for _, rows in check["tables"][:3])  # header + the one task
    assert check["tables"][3][1] == 1 + len(rl_runs)  # header + every RL run
    assert {i[0] for i in check["images"]} == {f"fig-{f}" for f in out["figures"]}
    assert all(ok for _, ok in check["images"])
