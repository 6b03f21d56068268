"""``autoserl record-demo`` and ``autoserl replay-demo``: the one demonstration on a lab robot.

Examples::

    # teleoperate with the SpaceMouse; its buttons (or the config's keys) end the episode
    autoserl record-demo --robot real/configs/franka_plug_insertion.toml -o demos/plug.npz
    # replay it open loop, print the wrench per step, confirm or set the recover points
    autoserl replay-demo --robot real/configs/franka_plug_insertion.toml demos/plug.npz
    # rehearse without hardware: a simulated arm behind the same env, safety box and timing
    autoserl record-demo --robot cell.toml --sim --teleop-actions old.npz -o rehearsal.npz

Every motion goes through the env of ``autoserl train --robot``: the same safety-box clip,
10 Hz period, fault stop and reset path. On a real robot each command asks before the arm
moves (``--yes`` skips the question).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from autoserl.commands.demo import describe as describe_demo
from autoserl.demo import Demonstration


def _confirm(question: str) -> bool:
    if not sys.stdin.isatty():
        raise ValueError(f"{question} — no terminal to answer on; pass --yes to run unattended")
    return input(f"{question} [y/N] ").strip().lower() in ("y", "yes")


def open_robot_env(config, sim: bool, keys=None):
    """The env of a validated lab config, on the hardware or (``sim``) on stand-ins."""
    from real.build import make_env, make_sim_drivers

    return make_env(config, drivers=make_sim_drivers(config) if sim else None, keys=keys)


def _open_env(args: argparse.Namespace, config, keys=None):
    from real.build import describe

    env = open_robot_env(config, args.sim, keys)
    summary = describe(config)
    print(f"{'simulated arm' if args.sim else config.robot} · task {config.task} · "
          f"home {summary['home_pose']} · action scale {summary['action_scale']}")
    if not args.sim and not args.yes and not _confirm("The arm will move to the home pose. "
                                                      "Is the workspace clear?"):
        env.close()
        raise ValueError("cancelled: nothing moved")
    return env


def _teleop(args: argparse.Namespace, config):
    if args.teleop_actions:
        from real.fakes import ScriptedTeleop

        actions = Demonstration.load(args.teleop_actions).actions
        return ScriptedTeleop(list(actions))
    from real.build import make_teleop

    return make_teleop(config)


def record(args: argparse.Namespace) -> int:
    from real.config import load_config
    from real.demo import record_demonstration

    out = Path(args.output)
    if out.exists() and not args.force:
        raise ValueError(f"{out} exists; pass --force to overwrite it or choose another -o")
    config = load_config(args.robot)
    teleop = _teleop(args, config)
    teleop.connect()
    # The teleop device's buttons are the key source, so nothing waits on a terminal.
    keys = teleop if config.reward.mode in ("key", "key_or_region") else None
    env = _open_env(args, config, keys=keys)
    rp = (args.rp0, args.rp1) if args.rp0 is not None else None
    try:
        print("recording: move the robot through the task; success ends the demonstration")
        demo = record_demonstration(
            env, teleop, task=config.task, robot=config.robot, recover_points=rp,
            on_step=lambda i, info: print(f"\rstep {i + 1}", end="", flush=True),
            metadata={"config": str(Path(args.robot).resolve()), "sim_arm": bool(args.sim)})
    finally:
        print()  # end the step counter's line, also before an error's
        env.close()
        teleop.disconnect()
    demo.save(out)
    print(describe_demo(demo))
    print(f"saved {out}; check the recover points with `autoserl replay-demo`")
    return 0


def _choose_recover_points(args, demo: Demonstration, suggested: tuple[int, int]
                           ) -> tuple[int, int]:
    if args.rp0 is not None:
        return args.rp0, args.rp1
    if args.yes:
        return suggested
    if not sys.stdin.isatty():
        raise ValueError("no terminal to confirm the recover points on; pass --yes to accept "
                         "the suggestion or --rp0/--rp1 to set them")
    answer = input(f"recover points: [a]ccept suggested {suggested}, [k]eep "
                   f"{demo.recover_points}, or type two indices: ").strip().lower()
    if answer in ("", "a"):
        return suggested
    if answer == "k":
        return demo.recover_points
    parts = answer.replace(",", " ").split()
    if len(parts) != 2 or not all(p.isdigit() for p in parts):
        raise ValueError(f"expected 'a', 'k' or two indices like '40 75', got {answer!r}")
    return int(parts[0]), int(parts[1])


def replay(args: argparse.Namespace) -> int:
    from real.config import load_config
    from real.demo import replay_demonstration, suggest_recover_points

    demo = Demonstration.load(args.demo)
    env = _open_env(args, load_config(args.robot))
    scale = (env.scale.translation, env.scale.rotation)
    if not np.allclose(scale, demo.action_scale):
        env.close()
        raise ValueError(f"{args.demo} was recorded with action scale {demo.action_scale}, the "
                         f"config uses {scale}: replayed actions would move differently; set "
                         f"action_scale in the config to the demo's")
    try:
        log = replay_demonstration(env, demo)
    finally:
        env.close()
    if not args.quiet:
        print("\n".join(log.per_step_lines()))
    print(f"replay {'succeeded' if log.success else 'did NOT succeed'} after "
          f"{len(log.poses)} of {len(demo)} steps")
    suggestion = suggest_recover_points(log.poses, log.wrenches)
    print(f"suggested recover points {suggestion.recover_points}: {suggestion.reason}")
    chosen = _choose_recover_points(args, demo, suggestion.recover_points)
    if chosen == tuple(demo.recover_points) and not args.output:
        print(f"recover points unchanged {chosen}")
        return 0 if log.success else 1
    out = demo.with_recover_points(*chosen).save(args.output or args.demo)
    print(f"recover points set to {chosen} in {out}")
    return 0 if log.success else 1


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True, metavar="CONFIG",
                   help="the lab config (TOML or JSON, see real/configs/)")
    p.add_argument("--sim", action="store_true",
                   help="a simulated arm (and hand, gripper, cameras) instead of the hardware")
    p.add_argument("--yes", action="store_true", help="do not ask before moving or saving")
    p.add_argument("--rp0", type=int, help="set the recover points instead of suggesting them")
    p.add_argument("--rp1", type=int)


def _check_rp(args: argparse.Namespace) -> None:
    if (args.rp0 is None) != (args.rp1 is None):
        raise ValueError("give both --rp0 and --rp1, or neither")


def register(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("record-demo", help="teleoperate and save the one demonstration",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(r)
    r.add_argument("-o", "--output", required=True, help="the demonstration file to write")
    r.add_argument("--force", action="store_true", help="overwrite an existing file")
    r.add_argument("--teleop-actions", metavar="DEMO",
                   help="replay this demo file's actions as the operator's input (re-record a "
                        "demonstration on another cell, or rehearse with --sim)")
    r.set_defaults(func=lambda a: (_check_rp(a), record(a))[1])

    p = sub.add_parser("replay-demo", help="replay a demonstration on the robot, print the "
                                           "wrench, confirm or set the recover points",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(p)
    p.add_argument("demo", help="the demonstration file")
    p.add_argument("-o", "--output", help="write the result here instead of in place")
    p.add_argument("--quiet", action="store_true", help="no per-step lines")
    p.set_defaults(func=lambda a: (_check_rp(a), replay(a))[1])
