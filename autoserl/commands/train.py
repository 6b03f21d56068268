"""``autoserl train`` and ``autoserl eval``: the one trainer on any registered task.

Examples::

    autoserl train --task plug_insertion --run-dir runs/plug --steps 5000      # AutoSERL, 1 demo
    autoserl train --task plug_insertion --method serl --num-demos 20 --run-dir runs/plug-serl
    autoserl train --run-dir runs/plug --resume                               # continue a run
    autoserl eval runs/plug --episodes 50
    autoserl eval runs/plug --index 4 --episodes-csv eval4.csv   # replay evaluation 4, per episode
    autoserl eval runs/usb-nohub --index 4 --env-options '{"clutter": true}'  # in another cell

On a lab robot (the config of ``real/configs/``, the demo from ``autoserl record-demo``)::

    autoserl train --robot cell.toml --demo demos/plug.npz --run-dir runs/real-plug
    autoserl train --robot cell.toml --demo demos/plug.npz --run-dir runs/real-plug \
        --ray ray://gpu-box:10001 --learner-gpus 1       # learner on the GPU machine
    autoserl train --robot cell.toml --sim --demo demos/plug.npz --run-dir runs/rehearsal

``--sim`` puts a simulated arm (and hand, gripper, cameras) behind the same env: a rehearsal of
the robot's code path without hardware. A robot run evaluates only when asked
(``--eval-every``, or ``autoserl eval`` afterwards): 50 episodes take the robot a while.
"""

from __future__ import annotations

import argparse
import json
import logging
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any, Callable

from autoserl import tasks
from autoserl.atomic import atomic_write_csv
from autoserl.config_docs import flag_help
from autoserl.demo import Demonstration
from autoserl.evaluation import EPISODE_COLUMNS, EVAL_POLICIES
from autoserl.failures import NEAR_AXIS, STALLED_STEPS, WENT_IN
from autoserl.intervention import InterventionConfig
from autoserl.learner import SACConfig
from autoserl.learner.spec import WRIST_CAMERAS
from autoserl.plots import read_run_config
from autoserl.reset_conditions import MIN_EACH
from autoserl.trainer import TrainConfig, Trainer

RUN_CONFIG = "run_config.json"
METHODS = ("autoserl", "serl")


_NUMBER_TYPES = {"int": int, int: int, "float": float, float: float,
                 "int | None": int, "float | None": float}


def _add_dataclass_args(parser: argparse.ArgumentParser, cls, prefix: str = "",
                        skip: tuple[str, ...] = ()) -> None:
    group = parser.add_argument_group(cls.__name__)
    for f in fields(cls):
        kind = _NUMBER_TYPES.get(f.type)
        if f.name in skip or (kind is None and f.type not in ("bool", bool)):
            continue
        flag = "--" + (prefix + f.name).replace("_", "-")
        if kind is None:
            group.add_argument(flag, dest=prefix + f.name, default=None,
                               action=argparse.BooleanOptionalAction,
                               help=flag_help(cls, f.name, f.default))
        else:  # an optional field (``int | None``) can be set, not unset: its default is None
            group.add_argument(flag, dest=prefix + f.name, type=kind, default=None,
                               help=flag_help(cls, f.name, f.default))


def _overrides(args: argparse.Namespace, cls, prefix: str = "") -> dict:
    out = {}
    for f in fields(cls):
        value = getattr(args, prefix + f.name, None)
        if value is not None:
            out[f.name] = value
    return out


def _run_config(args: argparse.Namespace) -> dict:
    run_dir = Path(args.run_dir)
    saved = run_dir / RUN_CONFIG
    if args.resume and saved.is_file():
        config = read_run_config(run_dir)
        if args.steps is not None:  # extending a run's budget is allowed ...
            config["train"]["total_steps"] = args.steps
        if args.ray:  # ... and so is moving the learner
            config["train"]["ray_address"] = args.ray
        return config
    if args.resume:
        raise ValueError(f"--resume: {saved} not found; start the run without --resume")
    if saved.is_file():
        raise ValueError(f"{run_dir} already holds a run; pass --resume to continue it or "
                         f"choose another --run-dir")
    robot = None
    if args.robot:
        robot = _robot_entry(args, run_dir)
    elif args.sim:
        raise ValueError("--sim rehearses a lab robot: use it with --robot CONFIG")
    elif not args.task:
        raise ValueError("--task is required for a new run (known tasks: "
                         f"{', '.join(tasks.task_names())})")
    train = _overrides(args, TrainConfig, "")
    if args.steps is not None:
        train["total_steps"] = args.steps
    if args.ray:
        train["ray_address"] = args.ray
    if robot is not None and args.eval_every is None:
        train["eval_every"] = 0
    if robot is not None and args.async_learner is None:
        # A robot keeps its 10 Hz: updates never run between a command and the next one.
        train["async_learner"] = True
    if robot is not None and args.free_learner is None and train.get("async_learner", True):
        # ... and its budget is time: the learner does what it can meanwhile (SERL's learner).
        train["free_learner"] = True
    return make_run_config(
        robot["task"] if robot else args.task, args.method, num_demos=args.num_demos,
        train=train, sac=_overrides(args, SACConfig, "sac_"),
        interventions=_overrides(args, InterventionConfig, "iv_"),
        env_options=_env_options(args.env_options),
        obs_mode=args.obs, planner=args.planner, demo_files=args.demo or [], robot=robot)


def _env_options(text: str | None) -> dict:
    if not text:
        return {}
    example = "such as '{\"clutter\": false}'"
    try:
        options = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--env-options is not valid JSON ({exc.msg}, column {exc.colno}): "
                         f"write an object {example}") from None
    if not isinstance(options, dict):
        raise ValueError(f"--env-options must be a JSON object of make_env options {example}, "
                         f"got a {type(options).__name__}")
    if "obs_mode" in options:
        # the run config's obs_mode also decides the demos and the networks
        raise ValueError("--env-options: obs_mode is not an env option here; pass --obs "
                         f"{options['obs_mode']} to `autoserl train` instead")
    return options


def make_run_config(task: str, method: str = "autoserl", *, num_demos: int = 1,
                    train: dict | None = None, sac: dict | None = None,
                    interventions: dict | None = None, env_options: dict | None = None,
                    obs_mode: str = "state", planner: str = "task",
                    demo_files: list[str] | None = None, robot: dict | None = None,
                    human: dict | None = None) -> dict:
    """The ``run_config.json`` of one training run: every setting, defaults resolved (also
    what ``autoserl-bench run`` writes for each run of an experiment)."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {METHODS}")
    sac = dict(sac or {})
    if obs_mode == "image" and not sac.get("image_keys"):
        sac["image_keys"] = list(WRIST_CAMERAS)  # the wrist cameras, through the CNN encoder
    return {
        "task": task,
        "robot": robot,
        "method": method,
        "obs_mode": obs_mode,
        "planner": planner,
        "num_demos": int(num_demos),
        "demo_files": list(demo_files or []),
        "env_options": dict(env_options or {}),
        # resolved, so the run keeps its cell if a task's default changes (tasks.physics)
        "physics": None if robot else tasks.physics(task, env_options),
        "train": asdict(TrainConfig(**(train or {}))),
        "sac": SACConfig(**sac).to_dict(),
        "interventions": (asdict(InterventionConfig(**(interventions or {})))
                          if method == "autoserl" else None),
        "human": human,
    }


def _robot_entry(args: argparse.Namespace, run_dir: Path) -> dict:
    """Validate the lab config now and keep a copy with the run (resume reads the copy)."""
    from real.config import load_config

    source = Path(args.robot)
    config = load_config(source)
    if not args.demo:
        raise ValueError("a robot run starts from the demonstration you recorded: pass "
                         "--demo PATH (see `autoserl record-demo`)")
    if args.method == "serl" and args.num_demos != len(args.demo):
        raise ValueError("on a robot the demo buffer holds the demo files you pass: give "
                         "--demo once per demonstration")
    run_dir.mkdir(parents=True, exist_ok=True)
    copy = run_dir / f"robot_config{source.suffix}"
    copy.write_text(source.read_text())
    return {"config": str(copy.resolve()), "source": str(source.resolve()),
            "sim": bool(args.sim), "task": config.task, "robot": config.robot}


def _robot_env(robot: dict):
    from autoserl.commands.robot import open_robot_env
    from real.config import load_config

    return open_robot_env(load_config(robot["config"]), robot["sim"])


def build_trainer(config: dict, run_dir: Path, progress: bool = True,
                  env_wrapper: Callable[[Any, list[Demonstration]], Any] | None = None
                  ) -> Trainer:
    """The trainer a run config describes. ``env_wrapper(env, demos)`` wraps the training env
    (not the evaluation env), e.g. with the benchmark's simulated human for HIL-SERL."""
    task = config["task"]
    train = TrainConfig(**{**config["train"], "progress": progress})
    iv = config["interventions"]
    interventions = InterventionConfig(**iv) if iv is not None else None
    sac = SACConfig.from_dict(config["sac"])
    robot = config.get("robot")
    if robot:
        # One robot: it collects and evaluates; moves take straight slerp paths (no scene).
        return Trainer(_robot_env(robot), tasks.run_demos(config), run_dir,
                       interventions=interventions, sac=sac, config=train)
    demos = tasks.run_demos(config)
    env_kwargs = tasks.run_env_kwargs(config)
    env = tasks.make_env(task, **env_kwargs)
    eval_env = tasks.make_eval_env(task, **env_kwargs)
    planner = None
    if iv is not None and config.get("planner", "task") == "task":
        planner = tasks.make_planner(task, env)
    if env_wrapper is not None:
        env = env_wrapper(env, demos)
    return Trainer(env, demos, run_dir, interventions=interventions, sac=sac, config=train,
                   eval_env=eval_env, planner=planner)


def train(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    run_dir = Path(args.run_dir)
    config = _run_config(args)
    run_dir.mkdir(parents=True, exist_ok=True)
    trainer = build_trainer(config, run_dir, progress=not args.no_progress)
    if args.resume:
        if trainer.resume():
            print(f"resumed {run_dir} at step {trainer.step} (episode {trainer.episode})")
        else:
            print(f"no checkpoint in {run_dir} yet: starting from step 0")
    (run_dir / RUN_CONFIG).write_text(json.dumps(config, indent=2))
    result = trainer.run()
    last = result.evaluations[-1] if result.evaluations else None
    print(f"{'interrupted' if result.interrupted else 'done'}: {result.steps} env steps, "
          f"{result.episodes} episodes, {result.wall_time:.0f} s"
          + (f", last evaluation {last['successes']}/{last['episodes']}" if last else "")
          + (f", interventions terminated at step {result.terminated_at_step}"
             if result.terminated_at_step else ""))
    return 130 if result.interrupted else 0


def _trainer_at_checkpoint(run_dir: Path, env_options: dict | None = None,
                           **train: Any) -> tuple[Trainer, dict]:
    """The trainer of a run, loaded from its checkpoint, and its config; the run may be
    finished, stopped or still training, and its files are only read. ``env_options`` override
    the run's own for this load only."""
    saved = run_dir / RUN_CONFIG
    if not saved.is_file():
        raise ValueError(f"{saved} not found: pass the run directory `autoserl train` wrote")
    config = read_run_config(run_dir)
    config["train"].update(train)
    if env_options:
        if config.get("robot"):
            raise ValueError("--env-options: a robot run's cell is the real one; it takes no "
                             "make_env options")
        config["env_options"] = {**config["env_options"], **env_options}
    trainer = build_trainer(config, run_dir, progress=False)
    if not trainer.load():
        raise ValueError(f"{run_dir} holds no checkpoint yet")
    return trainer, config


def evaluate_checkpoint(args: argparse.Namespace) -> int:
    train = {"eval_episodes": args.episodes}
    if args.policy is not None:
        train["eval_policy"] = args.policy
    overrides = _env_options(args.env_options)
    trainer, config = _trainer_at_checkpoint(Path(args.run_dir), overrides, **train)
    done = len(trainer.evaluations)
    if args.index is not None and not 0 <= args.index < done:
        if not done:
            raise ValueError(f"--index: {args.run_dir} has no evaluations yet; leave --index "
                             f"out")
        raise ValueError(f"--index {args.index}: the run has {done} evaluations, so pass 0 "
                         f"to {done - 1}")
    result = trainer.run_evaluation(index=args.index)
    cell = (", env options " + json.dumps(overrides, sort_keys=True)) if overrides else ""
    print(f"{config['task']} ({config['method']}, step {trainer.step}, "
          f"{trainer.config.eval_policy} policy{cell}): {result}")
    failures = result.describe_failures()
    if failures:
        print("failed episodes:")
        for line in failures:
            print(f"  {line}")
    if args.episodes_csv is not None:
        path = atomic_write_csv(args.episodes_csv, EPISODE_COLUMNS, result.episode_rows())
        print(f"{len(result.lengths)} episodes written to {path}")
    return 0


def check_critic_command(args: argparse.Namespace) -> int:
    from autoserl.diagnostics import check_demo_actions, check_trainer_critic, first_demo_arrays

    trainer, _ = _trainer_at_checkpoint(Path(args.run_dir))
    result = check_trainer_critic(trainer)
    demo_check = check_demo_actions(trainer.agent, first_demo_arrays(trainer))
    print(f"critic of {args.run_dir} at step {trainer.step}:\n{result}\n{demo_check}")
    if args.json:
        numbers = {**result.to_dict(), "demo_actions": demo_check.to_dict()}
        Path(args.json).write_text(json.dumps(numbers, indent=2))
    return 0


def centring_command(args: argparse.Namespace) -> int:
    from autoserl.centring import DEFAULT_OFFSETS_MM, check_centring, default_indices
    from autoserl.diagnostics import first_demo_arrays

    trainer, config = _trainer_at_checkpoint(Path(args.run_dir))
    demo = trainer.demos[0]
    indices = args.indices or default_indices(demo.recover_points)
    check = check_centring(trainer.agent, first_demo_arrays(trainer), indices, args.axes,
                           args.offsets_mm or DEFAULT_OFFSETS_MM)
    print(f"centring of {args.run_dir} ({config['task']}, {config['method']}, step "
          f"{trainer.step}; demo of {len(demo.actions)} actions, recover points "
          f"{demo.recover_points[0]} and {demo.recover_points[1]}):\n{check}")
    if args.json:
        Path(args.json).write_text(json.dumps(check.to_dict(), indent=2))
    return 0


def takeover_command(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from autoserl.takeover import takeover_profile

    trainer, config = _trainer_at_checkpoint(Path(args.run_dir))
    demo = trainer.demos[0]
    # the last evaluation's episodes: index 0 replays its first ones
    seed = trainer.evaluation_seed(max(len(trainer.evaluations) - 1, 0))
    with tqdm(unit="episode", desc="takeover", dynamic_ncols=True,
              disable=args.no_progress) as bar:
        def advance(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        points = takeover_profile(trainer.policy, trainer.eval_env, demo, args.indices,
                                  args.episodes, seed=seed, progress=advance)
    print(f"takeover profile of {args.run_dir} ({config['task']}, {config['method']}, step "
          f"{trainer.step}; demo of {len(demo.actions)} actions, recover points "
          f"{demo.recover_points[0]} and {demo.recover_points[1]}):")
    for point in points:
        print(f"  {point}")
    if args.json:
        Path(args.json).write_text(json.dumps([p.to_dict() for p in points], indent=2))
    return 0


def plot_curves(args: argparse.Namespace) -> int:
    from autoserl.plots import plot_run, plot_runs

    if len(args.run_dir) == 1 and not args.label and args.budget is None:
        out = plot_run(args.run_dir[0], args.out or Path(args.run_dir[0]) / "curves.png")
    else:
        if not args.out:
            raise ValueError("several runs (or --label, --budget) draw one overlay: name the "
                             "PNG to write with -o")
        out = plot_runs(args.run_dir, args.out, labels=args.label, budget=args.budget)
    print(f"curves written to {out}")
    return 0


def summary_command(args: argparse.Namespace) -> int:
    from autoserl.run_pairs import paired_lines
    from autoserl.run_summary import summarize_run, totals_lines

    summaries = [summarize_run(run_dir, hold=args.hold, budget=args.budget)
                 for run_dir in args.run_dirs]
    for summary in summaries:
        print("\n".join(summary.lines()))
    if len(summaries) > 1:
        print("\n".join(totals_lines(summaries)))
        paired = paired_lines(summaries)
        if paired:
            print("\n".join(paired))
    if args.json:
        Path(args.json).write_text(json.dumps([s.to_dict() for s in summaries], indent=2))
    return 0


def failures_command(args: argparse.Namespace) -> int:
    from autoserl.failures import FailureCriteria, run_failures

    if args.near_axis_mm <= 0:
        raise ValueError(f"--near-axis-mm must be positive, got {args.near_axis_mm}")
    if args.stalled_steps < 1:
        raise ValueError(f"--stalled-steps must be at least 1, got {args.stalled_steps}")
    if args.went_in_mm <= 0:
        raise ValueError(f"--went-in-mm must be positive, got {args.went_in_mm}")
    criteria = FailureCriteria(near_axis=args.near_axis_mm / 1000,
                               stalled_steps=args.stalled_steps, went_in=args.went_in_mm / 1000)
    if args.resets_min_each < 1:
        raise ValueError(f"--resets-min-each must be at least 1, got {args.resets_min_each}")
    reports = [run_failures(source, criteria) for source in args.sources]
    print("\n\n".join("\n".join(r.lines(markdown=args.markdown)) for r in reports))
    if args.json:
        Path(args.json).write_text(json.dumps([r.to_dict() for r in reports], indent=2))
    if args.resets or args.resets_json:
        from autoserl.reset_conditions import matrix_lines, reset_contrasts

        each, pooled = reset_contrasts(args.sources, args.resets_min_each)
        if len(each) > 1:
            print("\n" + "\n".join(matrix_lines(each, markdown=args.markdown)))
        print("\n" + "\n".join(pooled.lines(markdown=args.markdown)))
        if args.resets_json:
            Path(args.resets_json).write_text(json.dumps(
                {"pooled": pooled.to_dict(), "runs": [r.to_dict() for r in each]}, indent=2))
    return 0


def _print_step_log_reports(args: argparse.Namespace, report) -> int:
    """``autoserl contacts`` / ``reach``: ``report(run, until=, bin_steps=)`` for each run."""
    reports = [report(run, until=args.until, bin_steps=args.bin) for run in args.run_dirs]
    print("\n\n".join("\n".join(r.lines(markdown=args.markdown)) for r in reports))
    if args.json:
        Path(args.json).write_text(json.dumps([r.to_dict() for r in reports], indent=2))
    return 0


def contacts_command(args: argparse.Namespace) -> int:
    from autoserl.contacts import run_contacts

    return _print_step_log_reports(args, run_contacts)


def reach_command(args: argparse.Namespace) -> int:
    from autoserl.reach import run_reach

    return _print_step_log_reports(args, run_reach)


def _add_step_log_report_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dirs", nargs="+", metavar="RUN_DIR",
                        help="run directories trained with --log-steps")
    parser.add_argument("--until", type=int, metavar="STEP", default=None,
                        help="only the steps up to this one (default: all)")
    parser.add_argument("--bin", type=int, metavar="STEPS", default=1000,
                        help="env steps per row (default 1000)")
    parser.add_argument("--markdown", action="store_true", help="print Markdown tables")
    parser.add_argument("--json", metavar="PATH", help="also write the tallies as JSON")


def compare_command(args: argparse.Namespace) -> int:
    from autoserl.run_compare import compare_runs

    comparison = compare_runs(args.reference, args.run_dir)
    print("\n".join(comparison.lines()))
    if args.json:
        Path(args.json).write_text(json.dumps(comparison.to_dict(), indent=2))
    return 0 if comparison.same_path else 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train SERL or AutoSERL on a task",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", help="task name (see `autoserl tasks`)")
    p.add_argument("--robot", metavar="CONFIG",
                   help="train on the lab robot of this config instead of a simulated task")
    p.add_argument("--sim", action="store_true",
                   help="with --robot: a simulated arm behind the robot's env (no hardware)")
    p.add_argument("--ray", metavar="ADDRESS",
                   help="run the learner in its own process on Ray: a cluster address, or "
                        "'local' to start a local Ray instance")
    p.add_argument("--run-dir", required=True, help="checkpoints, metrics and logs go here")
    p.add_argument("--method", choices=METHODS, default="autoserl",
                   help="autoserl: interventions on; serl: none (default autoserl)")
    p.add_argument("--obs", choices=("state", "image"), default="state")
    p.add_argument("--planner", choices=("task", "straight"), default="task",
                   help="intervention moves: the task's planner (OMPL for the simulated tasks) "
                        "or straight slerp paths (default task)")
    p.add_argument("--num-demos", type=int, default=1,
                   help="demonstrations in the demo buffer (the first drives the interventions)")
    p.add_argument("--demo", action="append", metavar="PATH",
                   help="demo file(s) to use instead of the task's own")
    p.add_argument("--steps", type=int, help="env-step budget (TrainConfig.total_steps)")
    p.add_argument("--env-options", metavar="JSON", help="extra make_env options as JSON")
    p.add_argument("--resume", action="store_true", help="continue the run in --run-dir")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--eval-policy", choices=EVAL_POLICIES, default=None,
                   help="how evaluations act: the policy's mean action, or drawn from it as "
                        "the authors' code does (default deterministic)")
    _add_dataclass_args(p, TrainConfig, skip=("total_steps", "progress"))
    _add_dataclass_args(p, InterventionConfig, prefix="iv_")
    _add_dataclass_args(p, SACConfig, prefix="sac_")
    p.set_defaults(func=train)

    e = sub.add_parser("eval", help="evaluate a run's checkpoint with interventions off")
    e.add_argument("run_dir", help="a run directory written by `autoserl train`")
    e.add_argument("--episodes", type=int, default=50)
    e.add_argument("--policy", choices=EVAL_POLICIES, default=None,
                   help="how the policy acts (default: the run's eval_policy)")
    e.add_argument("--index", type=int, default=None,
                   help="replay the resets of the run's INDEX-th evaluation (0 the first; "
                        "default: fresh ones, those of the evaluation after the last)")
    e.add_argument("--episodes-csv", metavar="PATH", default=None,
                   help="also write one row per episode to PATH: reset seed, success, length, "
                        "final progress and lateral offset, the steps it sat still at the end "
                        "(stalled_steps), contact force, clutter, box clipping, the deepest "
                        "penetration into the fixture (max_penetration)")
    e.add_argument("--env-options", metavar="JSON", default=None,
                   help="make_env options that override the run's own for this evaluation, "
                        "e.g. '{\"clutter\": true}' to play a policy trained without the hub "
                        "in the cell with it (the run's files are left as they are)")
    e.set_defaults(func=evaluate_checkpoint)

    c = sub.add_parser(
        "critic", help="check a run's critic against the returns it got (overestimation)",
        description=("Compares the critic of a run's checkpoint with the discounted returns of "
                     "its replay buffer, and with the most any policy can be worth at each "
                     "episode's start (the demo's goal is at least distance / action scale "
                     "steps away); and, at the demo's own states, Q of the demo's action with Q "
                     "of its reverse and of random actions, and the policy's move with the "
                     "demo's. See autoserl.diagnostics."))
    c.add_argument("run_dir", help="a run directory written by `autoserl train`")
    c.add_argument("--json", metavar="PATH", help="also write the numbers as JSON")
    c.set_defaults(func=check_critic_command)

    ce = sub.add_parser(
        "centring", help="does the policy steer back to the demo's path, and where would it "
                         "settle?",
        description=("At demo states, moves the observed TCP position by a few millimetres "
                     "along each axis and reads the policy's deterministic action along it: the "
                     "action at the demo's pose (bias), its slope per millimetre (gain; "
                     "negative steers back) and the offset where it would come to rest. A "
                     "policy that ends beside the hole, pressing on its face, shows a bias its "
                     "gain cannot undo. See autoserl.centring."))
    ce.add_argument("run_dir", help="a run directory written by `autoserl train`")
    ce.add_argument("--indices", type=int, nargs="+", metavar="I",
                    help="demo states to probe (default: rp0, midway to rp1, rp1)")
    ce.add_argument("--axes", default="xy",
                    help="base-frame axes to move along, letters of xyz (default: xy, across "
                         "the insertion tasks' downward axis)")
    ce.add_argument("--offsets-mm", type=float, nargs="+", metavar="MM",
                    help="offsets in millimetres, 0 among them (default: -4 -2 -1 0 1 2 4)")
    ce.add_argument("--json", metavar="PATH", help="also write the numbers as JSON")
    ce.set_defaults(func=centring_command)

    to = sub.add_parser(
        "takeover", help="the policy's success when it takes over along the demo",
        description=("Replays the demo's first k actions open loop from the evaluation's resets, "
                     "then lets the run's policy act (interventions off) until success or the "
                     "episode's end, for each k; the same episodes with zero actions after the "
                     "replay are the control. Shows which stretch of the task the policy has "
                     "learned. See autoserl.takeover."))
    to.add_argument("run_dir", help="a run directory written by `autoserl train`")
    to.add_argument("--indices", type=int, nargs="+", metavar="K",
                    help="demo indices to hand over at (default: 0, rp0/2, rp0, "
                         "(rp0+rp1)/2, rp1)")
    to.add_argument("--episodes", type=int, default=20, help="episodes per index (default 20)")
    to.add_argument("--json", metavar="PATH", help="also write the numbers as JSON")
    to.add_argument("--no-progress", action="store_true", help="no progress bar")
    to.set_defaults(func=takeover_command)

    pl = sub.add_parser("plot", help="plot a run's success and intervention curves (PNG); "
                        "several runs on shared axes")
    pl.add_argument("run_dir", nargs="+",
                    help="run directories written by `autoserl train`; with one, its three "
                         "panels; with several, their curves overlaid, one colour each")
    pl.add_argument("-o", "--out", help="PNG to write (default RUN_DIR/curves.png for one run; "
                                        "required for several)")
    pl.add_argument("--label", action="append",
                    help="legend name of a run in the overlay, once per run directory in order "
                         "(default: the directory names)")
    pl.add_argument("--budget", type=int, metavar="STEPS",
                    help="draw a line at this env step in the overlay (e.g. 5000)")
    pl.set_defaults(func=plot_curves)

    su = sub.add_parser(
        "summary", help="what runs came to: evaluations, first 50/50, held after it, termination",
        description=("Reads each run directory's CSV logs and prints its evaluations, the first "
                     "full success, whether every later evaluation kept --hold, when "
                     "intervention termination fired and the training episodes won after it, "
                     "the interventions' steps and, with a step log, who acted on the rewarded "
                     "steps; for several runs, how many of each task and method did each, and for "
                     "two groups of one task that share seeds, which was ahead seed by seed "
                     "(with a sign test). "
                     "See autoserl.run_summary."))
    su.add_argument("run_dirs", nargs="+", metavar="RUN_DIR",
                    help="run directories written by `autoserl train` (or `autoserl-bench run`)")
    su.add_argument("--hold", type=float, default=0.9,
                    help="success rate every evaluation after the first full success must keep "
                         "(default 0.9, the acceptance's 45/50)")
    su.add_argument("--budget", type=int, metavar="STEPS",
                    help="also say whether full success came within this many env steps, and "
                         "the best evaluation within them (the acceptance's is 5000)")
    su.add_argument("--json", metavar="PATH", help="also write the summaries as JSON")
    su.set_defaults(func=summary_command)

    fa = sub.add_parser(
        "failures", help="how a run's failed evaluation episodes ended (near misses or lost)",
        description=("Reads per-episode evaluation rows (a run directory's eval_episodes.csv, "
                     "or a table written by `autoserl eval --episodes-csv`) and prints, per "
                     "evaluation, the failed episodes: their lateral offset from the target's "
                     "axis at the end, how many ended near the axis (and of those how many "
                     "went into the opening), touched the clutter or sat still, and their median "
                     "contact force. See autoserl.failures."))
    fa.add_argument("sources", nargs="+", metavar="RUN_DIR_OR_TABLE",
                    help="run directories or episode tables (CSV)")
    fa.add_argument("--near-axis-mm", type=float, default=NEAR_AXIS * 1000,
                    help=f"a failure within this lateral offset ended at the opening "
                         f"(default {NEAR_AXIS * 1000:g} mm)")
    fa.add_argument("--went-in-mm", type=float, default=WENT_IN * 1000,
                    help=f"a failure near the axis that ended at least this deep went into the "
                         f"opening: jammed or short (default {WENT_IN * 1000:g} mm)")
    fa.add_argument("--stalled-steps", type=int, default=STALLED_STEPS,
                    help=f"a failure whose last this-many steps kept one progress sat still "
                         f"(default {STALLED_STEPS})")
    fa.add_argument("--markdown", action="store_true", help="print Markdown tables")
    fa.add_argument("--json", metavar="PATH", help="also write the tallies as JSON")
    fa.add_argument("--resets", action="store_true",
                    help="also contrast how the won and the failed episodes started: each "
                         "episode's reset seed drawn again in the run's simulated cell (start "
                         "offset, grasp offset) per run and pooled, over the evaluations with "
                         "both outcomes; see autoserl.reset_conditions")
    fa.add_argument("--resets-min-each", type=int, default=MIN_EACH, metavar="N",
                    help=f"--resets uses the evaluations with at least N wins and N failures "
                         f"(default {MIN_EACH})")
    fa.add_argument("--resets-json", metavar="PATH",
                    help="write the --resets contrast as JSON (implies --resets)")
    fa.set_defaults(func=failures_command)

    ct = sub.add_parser(
        "contacts", help="where a run's training touched the clutter, from its steps.csv",
        description=("Reads a run directory's steps.csv (written by `autoserl train "
                     "--log-steps`) and prints, per stretch of --bin env steps and in total, "
                     "the steps the policy, the window and the recovery took, how many of "
                     "them ended touching the clutter and whose they were, in how many unbroken "
                     "bouts, the median lateral offset and contact force while touching, and "
                     "how many of the episodes that touched it were won. See autoserl.contacts."))
    _add_step_log_report_args(ct)
    ct.set_defaults(func=contacts_command)

    re_ = sub.add_parser(
        "reach", help="policy steps out of the interventions' reach, from a run's steps.csv",
        description=("Reads an AutoSERL run directory's steps.csv (written by `autoserl train "
                     "--log-steps`), replays the sliding window's rule at every step the policy "
                     "took while the interventions were on, and prints, per stretch of --bin env "
                     "steps and in total, how many strayed past th2, how many of those the "
                     "window's direction check left alone, how many of those lay past rp1 "
                     "(where the paper's recovery never starts) and touched the clutter, and the "
                     "recoveries, with those started past rp1 (only recover_off_path starts "
                     "them). See autoserl.reach."))
    _add_step_log_report_args(re_)
    re_.set_defaults(func=reach_command)

    co = sub.add_parser(
        "compare", help="whether a run took the same path as a reference run (reproduction)",
        description=("Compares two run directories' CSV logs row by row (episodes, "
                     "interventions, evaluations, learner losses; timings left out), up to the "
                     "shorter budget of the two, and prints how far they agree, the first row "
                     "and column that differ, the settings that differ and the CPU kernel level "
                     "each ran on. Exits 0 when every compared row is equal, 1 otherwise. "
                     "See autoserl.run_compare."))
    co.add_argument("reference", help="the run to reproduce (a published run directory)")
    co.add_argument("run_dir", help="the run that should follow it")
    co.add_argument("--json", metavar="PATH", help="also write the comparison as JSON")
    co.set_defaults(func=compare_command)

    t = sub.add_parser("tasks", help="list the tasks `autoserl train --task` accepts")
    t.set_defaults(func=lambda args: print("\n".join(tasks.task_names())) or 0)
