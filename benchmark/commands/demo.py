"""``autoserl-bench demo record|replay|show TASK``: the tasks' demonstrations.

``record`` runs the scripted human-like expert, finds the recover points by replaying the result
and writes the demo (default: the shipped file ``benchmark/demos/data/TASK.npz``). ``replay``
re-executes a demo's actions from its seed and reports whether it still succeeds and how far it
strays from the recording. ``show`` prints the demo's length, its recover points and the contact
force and the task's progress (insertion depth, threading depth, drawer opening) along it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def _tasks() -> tuple[str, ...]:
    from benchmark.tasks import TASK_CLASSES

    return tuple(TASK_CLASSES)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo", help="record, replay or show a task's demonstration and its recover points")
    sub = parser.add_subparsers(dest="demo_command", metavar="ACTION")
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])
    tasks = ", ".join(_tasks())

    rec = sub.add_parser("record", help="record the demo with the scripted human-like expert")
    rec.add_argument("task", help=f"task ({tasks})")
    rec.add_argument("--seed", type=int, default=None,
                     help="reset jitter, sensor noise and tremor seed (default: the shipped one)")
    rec.add_argument("--out", type=Path, default=None,
                     help="where to write the .npz (default: the shipped demo file)")
    rec.add_argument("--images", action="store_true",
                     help="record image observations too (needs a render device; ~10 MB)")
    rec.set_defaults(func=run_record)

    rep = sub.add_parser("replay", help="replay a demo's actions and check that it succeeds")
    rep.add_argument("task", help=f"task ({tasks})")
    rep.add_argument("--demo", type=Path, default=None, help="demo file (default: shipped)")
    rep.add_argument("--seed", type=int, default=None,
                     help="replay from another seed (default: the demo's own, which reproduces "
                          "it exactly)")
    rep.set_defaults(func=run_replay)

    show = sub.add_parser("show", help="print the recover points and the force along the demo")
    show.add_argument("task", help=f"task ({tasks})")
    show.add_argument("--demo", type=Path, default=None, help="demo file (default: shipped)")
    show.add_argument("--every", type=int, default=1, help="print every k-th step")
    show.set_defaults(func=run_show)


def _check_task(task: str) -> None:
    if task not in _tasks():
        raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(_tasks())}")


def _load(task: str, path: Path | None):
    from autoserl.demo import Demonstration
    from benchmark.envs import load_demo

    return Demonstration.load(path) if path is not None else load_demo(task)


def run_record(args: argparse.Namespace) -> int:
    from benchmark.demos import demo_path
    from benchmark.demos.record import record_demo

    _check_task(args.task)
    demo = record_demo(args.task, seed=args.seed, obs_mode="image" if args.images else "state")
    out = demo.save(args.out if args.out is not None else demo_path(args.task))
    print(f"{args.task}: recorded {len(demo)} steps, recover points rp0={demo.rp0} "
          f"rp1={demo.rp1} (seed {demo.metadata['seed']}) -> {out}")
    return 0


def run_replay(args: argparse.Namespace) -> int:
    from benchmark.demos.record import replay_demo

    _check_task(args.task)
    demo = _load(args.task, args.demo)
    rec = replay_demo(args.task, demo, seed=args.seed)
    n = min(len(demo), rec.steps)
    drift = float(np.max(np.linalg.norm(rec.tcp_poses[:n, :3] - demo.tcp_poses[:n, :3], axis=1)))
    status = "succeeded" if rec.success else "FAILED"
    print(f"{args.task}: replay {status} after {rec.steps} of {len(demo)} steps; largest distance "
          f"from the recorded poses {drift * 1e3:.2f} mm; final progress "
          f"{rec.depth[-1] * 1e3:.1f} mm; deepest penetration {rec.penetration.max() * 1e3:.2f} mm")
    return 0 if rec.success else 1


def run_show(args: argparse.Namespace) -> int:
    _check_task(args.task)
    demo = _load(args.task, args.demo)
    meta = demo.metadata
    depth = meta.get("progress", meta.get("insertion_depth"))
    force = meta.get("contact_force")
    if depth is None or force is None:
        from benchmark.demos.record import replay_demo

        rec = replay_demo(args.task, demo)
        depth, force = rec.depth.tolist(), rec.force.tolist()
    print(f"{args.task}: {len(demo)} steps, recover points rp0={demo.rp0} rp1={demo.rp1} "
          f"(window length {demo.rp1 - demo.rp0}), action scale {demo.action_scale}, "
          f"seed {meta.get('seed')}, recorder: {meta.get('recorder')}")
    print(f"{'step':>4}  {'x mm':>7} {'y mm':>7} {'z mm':>7}  {'prog. mm':>8}  "
          f"{'force N':>7}  mark")
    final = demo.tcp_poses[-1, :3]
    for i in range(len(demo)):
        mark = {demo.rp0: "rp0 (safe, pre-contact)", demo.rp1: "rp1 (engaged)"}.get(i, "")
        if i % max(args.every, 1) and not mark and i != len(demo) - 1:
            continue
        rel = (demo.tcp_poses[i, :3] - final) * 1e3
        bar = "#" * min(int(round(force[i])), 40)
        print(f"{i:>4}  {rel[0]:7.2f} {rel[1]:7.2f} {rel[2]:7.2f}  {depth[i] * 1e3:8.2f}  "
              f"{force[i]:7.2f}  {mark}{' ' if mark and bar else ''}{bar}")
    print(f"after the last action: progress {depth[len(demo)] * 1e3:.2f} mm, force "
          f"{force[len(demo)]:.2f} N (poses relative to the demo's last pose)")
    return 0
