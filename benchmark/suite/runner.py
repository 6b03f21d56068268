"""Run the suite's runs: in local processes (``--jobs N``) or on a Ray cluster (``--ray``), each
one resumable, each leaving one result record.

A run lives in ``RESULTS/runs/<task>/<method>-seed<seed>-<key>/``: the trainer's run directory
(``run_config.json``, checkpoint, CSVs) plus ``record.json`` once it has finished. Starting the
suite again skips every run with a record and resumes every run with a checkpoint from where it
stopped, so killing ``run all`` repeats no finished run.
"""

from __future__ import annotations

import concurrent.futures as cf
import fcntl
import json
import logging
import multiprocessing
import os
import subprocess
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from autoserl.atomic import atomic_write_text
from benchmark.suite.experiments import RunSpec

__all__ = ["RECORD", "SuiteStatus", "execute", "load_record", "run_dir", "run_suite"]

log = logging.getLogger(__name__)

RECORD = "record.json"
RECORD_VERSION = 1


def run_dir(results: str | Path, spec: RunSpec) -> Path:
    """Named by what determines the result only, so experiments that share a run share it."""
    kind = spec.trainer_method if spec.kind == "rl" else spec.kind
    return Path(results) / "runs" / spec.task / f"{kind}-seed{spec.seed}-{spec.key}"


def load_record(results: str | Path, spec: RunSpec) -> dict | None:
    path = run_dir(results, spec) / RECORD
    if not path.is_file():
        return None
    record = json.loads(path.read_text())
    if record.get("version") != RECORD_VERSION or record.get("key") != spec.key:
        raise ValueError(f"{path} is not this suite's record of {spec.name}; delete its run "
                         f"directory to run it again")
    return record


def code_version() -> str:
    """The git commit of the checkout (``+dirty`` with local changes), else the package's."""
    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=root,
                                capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, capture_output=True, text=True).stdout.strip()
        return commit + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        from autoserl import __version__

        return f"autoserl {__version__}"


def _read_csv(path: Path) -> list[dict[str, float]]:
    from autoserl.plots import read_rows

    return [{k: float(v) for k, v in row.items()} for row in read_rows(path)]


def cached_demos(results: str | Path, task: str, n: int, seed: int) -> list[str]:
    """Demo files for ``n`` scripted demonstrations of ``task``, recorded once per suite (the
    20-demo methods share them) and written atomically."""
    from autoserl import tasks

    if n == 1:
        return []  # the task's own shipped demonstration
    folder = Path(results) / "demos" / f"{task}-{n}-seed{seed}"
    paths = [folder / f"demo{i:02d}.npz" for i in range(n)]
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # a second run needing them waits, then reads them
        if not all(p.is_file() for p in paths):
            for path, demo in zip(paths, tasks.record_demos(task, n, seed)):
                demo.save(path)
    return [str(p) for p in paths]


def _rl_run(spec: RunSpec, directory: Path, results: str | Path) -> dict:
    from autoserl.commands.train import RUN_CONFIG, build_trainer, make_run_config
    from autoserl.diagnostics import check_trainer_critic

    s = spec.settings
    saved = directory / RUN_CONFIG
    if saved.is_file():  # a run that was stopped: resume it
        config = json.loads(saved.read_text())
    else:
        train = {**s["train"], "total_steps": spec.steps, "seed": spec.seed, "progress": False}
        config = make_run_config(
            spec.task, spec.trainer_method, num_demos=spec.num_demos, train=train,
            sac=s["sac"],
            interventions=s["interventions"] if spec.trainer_method == "autoserl" else None,
            env_options=s["env_options"], human={} if s.get("human") else None,
            demo_files=cached_demos(results, spec.task, spec.num_demos, spec.seed))
        directory.mkdir(parents=True, exist_ok=True)
        atomic_write_text(saved, json.dumps(config, indent=2))
    wrapper = None
    if config.get("human") is not None:
        from benchmark.baselines.human import SimulatedHuman

        def wrapper(env, demos):
            return SimulatedHuman(env, demos[0])
    trainer = build_trainer(config, directory, progress=False, env_wrapper=wrapper)
    resumed = trainer.resume()
    result = trainer.run()
    if result.interrupted:
        raise KeyboardInterrupt
    trajectory = _policy_trajectory(trainer)
    critic = check_trainer_critic(trainer).to_dict()  # the final critic against the run's returns
    # Relative to the results folder in the record, so a moved results folder still reads.
    recorded = {**config, "demo_files": [os.path.relpath(p, results)
                                         for p in config["demo_files"]]}
    return {"config": recorded, "resumed": resumed, "env_steps": result.steps,
            "episodes": result.episodes, "terminated_at_step": result.terminated_at_step,
            "evaluations": result.evaluations,
            "episode_curve": _read_csv(directory / "episodes.csv"),
            "trajectory": trajectory, "critic": critic,
            "demo_positions": trainer.demos[0].positions.tolist()}


def _policy_trajectory(trainer: Any) -> list[list[float]]:
    """TCP positions of one deterministic evaluation episode (the paper's Fig. 5d)."""
    from autoserl.evaluation import episode_seed

    env = trainer.eval_env
    obs, _ = env.reset(seed=episode_seed(trainer.config.seed + 99_999, 0))
    positions = [list(map(float, obs["state"]["tcp_pose"][:3]))]
    for _ in range(10_000):
        obs, _, terminated, truncated, _ = env.step(trainer.policy(obs))
        positions.append(list(map(float, obs["state"]["tcp_pose"][:3])))
        if terminated or truncated:
            break
    return positions


def execute(spec_dict: dict, results: str) -> dict:
    """Run one spec to completion (resuming it if it was stopped) and write its record; a run
    that already has a record is not run again. Safe to call in any process."""
    import torch

    spec = RunSpec.from_dict(spec_dict)
    existing = load_record(results, spec)
    if existing is not None:
        return existing
    torch.set_num_threads(1)  # runs go side by side, one core each
    directory = run_dir(results, spec)
    directory.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    if spec.kind == "rl":
        outcome = _rl_run(spec, directory, results)
    else:
        from benchmark.baselines import run_baseline

        outcome = run_baseline(spec, directory, cached_demos(results, spec.task, spec.num_demos,
                                                             spec.seed))
    evaluations = outcome["evaluations"]
    final = evaluations[-1] if evaluations else None
    perfect = [e["step"] for e in evaluations if e["successes"] == e["episodes"]]
    record = {
        "version": RECORD_VERSION, "key": spec.key, "spec": spec.to_dict(),
        "code_version": code_version(), "host": os.uname().nodename,
        "wall_clock_s": round(time.monotonic() - t0, 1),
        "final_successes": final["successes"] if final else None,
        "final_episodes": final["episodes"] if final else None,
        "steps_to_all_successes": perfect[0] if perfect else None,
        **outcome,
    }
    atomic_write_text(directory / RECORD, json.dumps(record))
    return record


@dataclass
class SuiteStatus:
    done: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.failed


def _progress(total: int, initial: int):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="run", dynamic_ncols=True,
                desc="suite")


def run_suite(specs: list[RunSpec], results: str | Path, jobs: int = 1,
              ray_address: str | None = None, progress: bool = True,
              on_record: Callable[[RunSpec, dict], None] | None = None) -> SuiteStatus:
    """Run every spec without a record (``jobs`` local processes, or Ray tasks on
    ``ray_address``); a failed run is reported and the others go on."""
    results = Path(results)
    status = SuiteStatus()
    pending = []
    other_code: dict[str, list[str]] = {}
    current = code_version()
    for spec in specs:
        record = load_record(results, spec)
        if record is None:
            pending.append(spec)
            continue
        status.skipped.append(spec.name)
        if record.get("code_version") != current:
            other_code.setdefault(str(record.get("code_version")), []).append(spec.name)
    for version, names in other_code.items():
        # A run's key holds its settings, not the code: a finished run counts as done even
        # when the physics or the learner changed since. Say so rather than mix silently.
        log.warning("%d finished run(s) in %s were recorded by code %s, not %s (e.g. %s); they "
                    "are kept — use a fresh --results folder to rerun them with this code",
                    len(names), results, version, current, names[0])
    bar = _progress(len(specs), len(status.skipped)) if progress else None

    def finished(spec: RunSpec, record: dict | None, error: str | None) -> None:
        if error is None:
            status.done.append(spec.name)
            if on_record is not None:
                on_record(spec, record)
        else:
            status.failed[spec.name] = error
            log.error("run %s failed:\n%s", spec.name, error)
        if bar is not None:
            bar.update(1)
            left = len(pending) - len(status.done) - len(status.failed)
            # Ray schedules as its cluster allows: every unfinished run counts as in flight.
            bar.set_postfix(done=len(status.done) + len(status.skipped),
                            running=left if ray_address else min(jobs, left),
                            failed=len(status.failed))

    try:
        if ray_address:
            _run_on_ray(pending, results, ray_address, finished)
        else:
            _run_in_processes(pending, results, max(1, int(jobs)), finished)
    finally:
        if bar is not None:
            bar.close()
    return status


def _run_in_processes(specs, results, jobs, finished) -> None:
    ctx = multiprocessing.get_context("spawn")  # no forked torch/SAPIEN state
    with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        futures = {pool.submit(execute, s.to_dict(), str(results)): s for s in specs}
        for future in cf.as_completed(futures):
            spec = futures[future]
            try:
                finished(spec, future.result(), None)
            except Exception:
                finished(spec, None, traceback.format_exc())


def _run_on_ray(specs, results, address, finished) -> None:
    from autoserl.distributed import _import_ray, init_ray

    ray = _import_ray()
    owns = init_ray(address)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(execute)
        refs = {remote.remote(s.to_dict(), str(Path(results).resolve())): s for s in specs}
        waiting = list(refs)
        while waiting:
            ready, waiting = ray.wait(waiting, num_returns=1)
            spec = refs[ready[0]]
            try:
                finished(spec, ray.get(ready[0]), None)
            except Exception:
                finished(spec, None, traceback.format_exc())
    finally:
        if owns:
            ray.shutdown()
