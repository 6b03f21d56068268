"""``autoserl demo``: inspect and edit demonstration files."""

from __future__ import annotations

import argparse

import numpy as np

from autoserl.demo import Demonstration


def describe(demo: Demonstration) -> str:
    rp0, rp1 = demo.recover_points
    path = np.linalg.norm(np.diff(demo.positions, axis=0), axis=1).sum()
    lines = [
        f"steps           {len(demo)}",
        f"recover points  rp0={rp0}  rp1={rp1}  (window length {rp1 - rp0})",
        f"action scale    {demo.action_scale[0]} m, {demo.action_scale[1]} rad",
        f"path length     {path * 100:.1f} cm, start→end "
        f"{np.linalg.norm(demo.positions[-1] - demo.positions[0]) * 100:.1f} cm",
        f"rp0 pose        {np.round(demo.tcp_poses[rp0], 4).tolist()}",
        f"rp1 pose        {np.round(demo.tcp_poses[rp1], 4).tolist()}",
        f"observations    {'yes' if demo.observations is not None else 'no'}",
        f"rewards         "
        f"{'no' if demo.rewards is None else 'sum ' + str(float(demo.rewards.sum()))}",
    ]
    lines += [f"{k:<16}{v}" for k, v in demo.metadata.items()]
    return "\n".join(lines)


def info(args: argparse.Namespace) -> int:
    print(describe(Demonstration.load(args.path)))
    return 0


def set_recover_points(args: argparse.Namespace) -> int:
    demo = Demonstration.load(args.path).with_recover_points(args.rp0, args.rp1)
    out = demo.save(args.output or args.path)
    print(f"recover points set to ({args.rp0}, {args.rp1}) in {out}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="inspect or edit a demonstration file")
    dsub = p.add_subparsers(dest="demo_command", metavar="ACTION", required=True)
    p_info = dsub.add_parser("info", help="validate a demo file and print its summary")
    p_info.add_argument("path")
    p_info.set_defaults(func=info)
    p_rp = dsub.add_parser("set-recover-points", help="set rp0 and rp1 by hand")
    p_rp.add_argument("path")
    p_rp.add_argument("rp0", type=int)
    p_rp.add_argument("rp1", type=int)
    p_rp.add_argument("-o", "--output", help="write to this file instead of in place")
    p_rp.set_defaults(func=set_recover_points)
