"""``autoserl-bench run`` and ``autoserl-bench report``: the paper's experiments in simulation.

Examples::

    autoserl-bench run all                       # every experiment of benchmark/experiments.toml
    autoserl-bench run table1 ablation --jobs 2  # some experiments, two runs at a time
    autoserl-bench run all --quick               # CI-sized: tiny budgets, one seed, 2 episodes
    autoserl-bench run all --ray ray://head:10001   # runs as Ray tasks on a cluster
    autoserl-bench report                        # results/report.md and results/report.html

Runs are resumable: a finished run (its ``record.json``) is never repeated, a stopped one resumes
from its checkpoint. ``--quick`` results go to their own folder (``results-quick`` by default).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from benchmark.suite.experiments import EXPERIMENTS_FILE, load_suite


def _results(args) -> Path:
    return Path(args.results or ("results-quick" if args.quick else "results"))


def _check_tasks(specs) -> None:
    from autoserl import tasks

    known = set(tasks.task_names())
    missing = sorted({s.task for s in specs} - known)
    if missing:
        raise ValueError(f"the suite needs tasks that are not available here: {missing} "
                         f"(known: {sorted(known)}); choose experiments with --tasks")


def run(args: argparse.Namespace) -> int:
    from benchmark.suite.runner import run_suite

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    suite = load_suite(args.file, quick=args.quick)
    experiments = suite.select(args.experiments)
    specs = suite.runs(experiments)
    if args.tasks:
        specs = [s for s in specs if s.task in args.tasks]
    if args.methods:
        specs = [s for s in specs if s.method in args.methods]
    if not specs:
        raise ValueError("no run matches the selection")
    _check_tasks(specs)
    results = _results(args)
    print(f"{len(specs)} runs from {', '.join(e.name for e in experiments)} → {results}"
          + (f" on Ray at {args.ray}" if args.ray else f", {args.jobs} at a time"))
    status = run_suite(specs, results, jobs=args.jobs, ray_address=args.ray,
                       progress=not args.no_progress)
    print(f"{len(status.done)} run, {len(status.skipped)} already finished, "
          f"{len(status.failed)} failed")
    for name, error in status.failed.items():
        print(f"FAILED {name}: {error.strip().splitlines()[-1]}")
    if not args.no_report:
        report(argparse.Namespace(file=args.file, quick=args.quick, results=str(results),
                                  out=None))
    return 0 if status.ok else 1


def report(args: argparse.Namespace) -> int:
    from benchmark.suite.report import write_report

    suite = load_suite(args.file, quick=args.quick)
    results = _results(args)
    out = write_report(suite, results, args.out or results)
    print(f"report: {out['html']} and {out['markdown']} "
          f"({len(out['tables'])} tables, {len(out['figures'])} figures)")
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--file", default=str(EXPERIMENTS_FILE), help="the experiments file")
    p.add_argument("--quick", action="store_true",
                   help="the CI-sized suite (the file's [quick] table)")
    p.add_argument("--results", help="results folder (default results, or results-quick)")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run experiments of the suite (resumable)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("experiments", nargs="+", help="experiment names, or 'all'")
    _common(p)
    p.add_argument("--jobs", type=int, default=1, help="runs side by side (local processes)")
    p.add_argument("--ray", metavar="ADDRESS",
                   help="run on Ray: a cluster address, or 'local' for a local instance")
    p.add_argument("--tasks", nargs="+", help="only these tasks")
    p.add_argument("--methods", nargs="+", help="only these methods")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--no-report", action="store_true", help="do not write the report after")
    p.set_defaults(func=run)

    r = sub.add_parser("report", help="write the suite's report (Markdown and HTML)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(r)
    r.add_argument("-o", "--out", help="folder for the report (default: the results folder)")
    r.set_defaults(func=report)
