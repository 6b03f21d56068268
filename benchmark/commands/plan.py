"""``autoserl-bench plan TASK``: the recovery move planned from a jammed pose back to ``rp0``.

Jams the held object on the fixture face in the simulator (demo replay from an offset start,
then pressing down), plans the move to the demo's ``rp0`` with OMPL in the task's PyBullet
collision world, and prints the path length, the number of steps and the planning time. With
``--plot`` it saves a 3-D picture of the path, the straight line and the obstacles.
"""

from __future__ import annotations

import argparse

import numpy as np


def run(args: argparse.Namespace) -> int:
    import benchmark
    from autoserl.pose import translation_distance
    from benchmark.recovery_planning import jam, make_planner

    demo = benchmark.load_demo(args.task)
    env = benchmark.make_env(args.task, seed=demo.metadata.get("seed"),
                             deterministic_resets=True)
    try:
        stuck = jam(env, demo, offset=(args.offset[0], args.offset[1], 0.0))
        goal = demo.tcp_poses[demo.rp0]
        with make_planner(args.task, env, seed=args.seed,
                          time_budget=args.time_budget) as planner:
            result = planner.plan(stuck.pose, goal)
        scene = benchmark.scene_description(args.task)
    finally:
        env.close()
    print(f"{args.task}: jammed {np.linalg.norm(stuck.pose[:2] - goal[:2]) * 1000:.1f} mm beside "
          f"rp0's axis, pressing {stuck.contact_force:.1f} N on the face")
    if not result.ok:
        print(f"planning failed after {result.planning_time * 1000:.1f} ms: {result.reason}")
        return 1
    path = np.vstack([stuck.pose[None], result.poses])
    length = float(np.linalg.norm(np.diff(path[:, :3], axis=0), axis=1).sum())
    print(f"path: {length * 100:.1f} cm in {len(result.poses)} steps (straight line "
          f"{float(translation_distance(stuck.pose, goal)) * 100:.1f} cm), planned in "
          f"{result.planning_time * 1000:.1f} ms by {result.extras.get('method', '?')}")
    if args.plot:
        plot(path, goal, scene, args.plot, title=args.task)
        print(f"plot written to {args.plot}")
    return 0


def plot(path: np.ndarray, goal: np.ndarray, scene, out: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    from scipy.spatial import ConvexHull

    from autoserl.pose import compose

    mm, centre, half = 1000.0, goal[:3], 25.0

    def hulls(parts, colour, alpha):
        for part in parts:
            pts = (np.asarray(part) - centre) * mm
            if np.ptp(pts, axis=0).max() > 4 * half:  # the table: a slab, not worth drawing
                continue
            hull = ConvexHull(pts)
            ax.add_collection3d(Poly3DCollection(pts[hull.simplices], facecolor=colour,
                                                 edgecolor="none", alpha=alpha))

    fig = plt.figure(figsize=(7, 6.5))
    ax = fig.add_subplot(projection="3d")
    for body in scene.fixtures:
        hulls(body.parts_in_parent(), "grey", 0.25)
    if scene.held_object is not None:  # the held object where the jam left it
        tool = [np.array([compose(path[0], np.r_[v, 0, 0, 0, 1])[:3] for v in part])
                for part in scene.held_object.parts_in_parent()]
        hulls(tool, "tab:red", 0.5)
    rel = (path[:, :3] - centre) * mm
    ax.plot(*rel.T, "o-", c="tab:blue", ms=3, label="planned TCP path")
    ax.plot(*np.stack([rel[0], np.zeros(3)]).T, "--", c="tab:orange", label="straight line")
    ax.scatter(0, 0, 0, c="k", s=30, label="rp0")
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_zlim(rel[:, 2].min() - 2 * half, max(rel[:, 2].max(), 0) + 5)
    ax.set_xlabel("x (mm, from rp0)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title(f"{title}: recovery from the jam (red) to rp0")
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="plan the recovery move from a jam to rp0",
                       description=__doc__)
    p.add_argument("task", help="an insertion task (plug_insertion, usb_insertion)")
    p.add_argument("--offset", type=float, nargs=2, default=(0.002, 0.0), metavar=("DX", "DY"),
                   help="start offset (m) that makes the replay jam (default 0.002 0)")
    p.add_argument("--seed", type=int, default=0, help="OMPL seed")
    p.add_argument("--time-budget", type=float, default=0.5, help="planning budget (s)")
    p.add_argument("--plot", metavar="PNG", help="save a 3-D picture of the path")
    p.set_defaults(func=run)
