"""Planning time of recovery moves: a plug jammed on a socket face back to its pre-contact pose.

Run: ``python -m benchmark.speed_planner [--plans 100] [--seed 0] [--cpu 0]``.

The scene stands in for the plug-insertion cell until the ManiSkill tasks export theirs: a
40×40×12 mm socket plate with two 2.0×5.0 mm slots (five convex boxes) on a table, and a Franka-
like tool — a plug (body and two 1.0×4.0×10 mm prongs), two fingers and a palm — pointing down.
Each query starts from a jammed pose (prongs resting on the face 0.7–3 mm off the slots, up to
0.5 mm into it, tilted within the ±0.01 rad box) and goes to ``rp0``, 2 cm above the face over the
slots (±1 mm). Three runs of ``--plans`` plans each:

* ``recovery``: the planner as the intervention uses it (straight path first);
* ``recovery, RRT forced``: ``direct=False``, so every plan runs RRTConnect + simplification;
* ``detour``: from beside the plate to its far side at plate height, where the straight line
  goes through the plate and RRTConnect must find the way over it;
* ``CoACD socket`` (and ``, RRT``): the first two on the asset helper's socket (14 CoACD hulls)
  and plug from ``assets/``, when they have been built.

It prints the median, 95th percentile and maximum planning time per run, pinned to one core.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np

from autoserl.planning.ompl_planner import OMPLPlanner
from autoserl.pose import SafetyBox, quat_from_rotvec, quat_multiply
from autoserl.scene import ConvexBody, SceneDescription, box_part

# TCP pointing down: 180° about the base x axis (xyzw); the TCP frame's z is the approach axis.
DOWN = np.array([1.0, 0.0, 0.0, 0.0])
PLATE = (0.040, 0.040, 0.012)  # m
SLOT = (0.002, 0.005)  # m, x × y, 0.5 mm clearance per side around a prong
SLOT_X = 0.003  # m, slot centres at x = ±3 mm
PRONG = (0.001, 0.004, 0.010)  # m
PRONG_TIP = 0.018  # m from the TCP along its z axis
SOCKET_TOP = np.array([0.0, 0.0, 0.0])  # the face's centre, base frame


def socket_plate() -> ConvexBody:
    """The plate with two slots as five boxes, its top face at z = 0 of its frame."""
    w, d, h = PLATE
    sx, sy = SLOT
    z = -h / 2
    x_in = SLOT_X - sx / 2  # inner slot edges at ±x_in, outer at ±x_out
    x_out = SLOT_X + sx / 2
    side = (w / 2 - x_out)
    parts = [
        box_part((w, d / 2 - sy / 2, h), (0.0, -(d / 4 + sy / 4), z)),
        box_part((w, d / 2 - sy / 2, h), (0.0, d / 4 + sy / 4, z)),
        box_part((2 * x_in, sy, h), (0.0, 0.0, z)),
        box_part((side, sy, h), (-(x_out + side / 2), 0.0, z)),
        box_part((side, sy, h), (x_out + side / 2, 0.0, z)),
    ]
    return ConvexBody("socket", np.concatenate([SOCKET_TOP, [0, 0, 0, 1]]), parts)


def plug_tool() -> tuple[ConvexBody, ConvexBody]:
    """(held plug, gripper), both in the TCP frame (z along the approach, toward the prongs)."""
    px, py, pz = PRONG
    plug = ConvexBody("plug", parts=[
        box_part((0.010, 0.016, 0.012), (0.0, 0.0, 0.002)),
        box_part((px, py, pz), (-SLOT_X, 0.0, PRONG_TIP - pz / 2)),
        box_part((px, py, pz), (SLOT_X, 0.0, PRONG_TIP - pz / 2)),
    ])
    gripper = ConvexBody("gripper", parts=[
        box_part((0.008, 0.004, 0.020), (0.0, -0.010, -0.006)),
        box_part((0.008, 0.004, 0.020), (0.0, 0.010, -0.006)),
        box_part((0.040, 0.080, 0.030), (0.0, 0.0, -0.031)),
    ])
    return plug, gripper


def socket_scene(table: bool = True) -> SceneDescription:
    """The socket plate (and a table under it) with the plug in the gripper."""
    fixtures = [socket_plate()]
    if table:
        fixtures.append(ConvexBody("table", np.array([0, 0, -PLATE[2], 0, 0, 0, 1.0]),
                                   [box_part((0.3, 0.3, 0.02), (0.0, 0.0, -0.01))]))
    plug, gripper = plug_tool()
    return SceneDescription(fixtures, held_object=plug, end_effector=gripper,
                            metadata={"source": "benchmark.speed_planner"})


def tcp_above_face(height: float, xy: tuple[float, float] = (0.0, 0.0),
                   tilt: np.ndarray | None = None, tip: float = PRONG_TIP) -> np.ndarray:
    """TCP pose whose prong tips (``tip`` m along the TCP's z) are ``height`` above the socket
    face, offset ``xy``."""
    quat = DOWN if tilt is None else quat_multiply(quat_from_rotvec(tilt), DOWN)
    return np.concatenate([SOCKET_TOP + [xy[0], xy[1], height + tip], quat])


def franka_box(x_range: float = 0.03, tip: float = PRONG_TIP) -> SafetyBox:
    """The plug task's box (Table A.2) around a reset pose 15 cm above the face."""
    return SafetyBox.symmetric_rotation(tcp_above_face(0.15, tip=tip), (-x_range, -x_range, -0.16),
                                        (x_range, x_range, 0.01), 0.01)


def recovery_queries(n: int, seed: int, tip: float = PRONG_TIP):
    """``n`` (jammed start, rp0) pairs."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        radius = rng.uniform(0.0007, 0.003)
        angle = rng.uniform(0, 2 * np.pi)
        start = tcp_above_face(-rng.uniform(0.0, 0.0005),
                               (radius * np.cos(angle), radius * np.sin(angle)),
                               rng.uniform(-0.008, 0.008, 3), tip=tip)
        goal = tcp_above_face(0.02, tuple(rng.uniform(-0.001, 0.001, 2)), tip=tip)
        out.append((start, goal))
    return out


ASSET_TIP = 0.020  # m: the asset plug's tips along the TCP's z when held by the body's centre


def asset_scene() -> SceneDescription | None:
    """The asset helper's CoACD socket and its plug (``assets/``) with the same gripper and
    table, or ``None`` when the assets are not built."""
    root = Path(__file__).resolve().parents[1] / "assets"
    parts = {}
    for name in ("socket", "plug"):
        try:
            manifest = json.loads((root / name / "manifest.json").read_text())
            parts[name] = [root / name / f for f in manifest["parts"]]
        except (OSError, KeyError, TypeError, ValueError):
            return None
        if not all(f.is_file() for f in parts[name]):
            return None
    # Socket frame: origin at the entry face's centre, +z out of it; plug frame: origin at the
    # body's bottom face, prongs along -z. The TCP (z down) holds the body at its centre.
    plug = ConvexBody("plug", np.array([0, 0, 0.01, 1.0, 0, 0, 0]), mesh_files=parts["plug"])
    _, gripper = plug_tool()
    table = socket_scene().fixtures[1]
    socket = ConvexBody("socket", np.concatenate([SOCKET_TOP, [0, 0, 0, 1]]),
                        mesh_files=parts["socket"])
    return SceneDescription([socket, table], held_object=plug, end_effector=gripper,
                            metadata={"source": "assets/socket, assets/plug"})


def detour_queries(n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` (beside the plate, far side) pairs at plate height: the straight line is blocked."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        y0, y1 = rng.uniform(-0.01, 0.01, 2)
        z0, z1 = rng.uniform(-0.008, -0.005, 2)  # prong tips below the face, TCP beside the plate
        start = tcp_above_face(z0, (-0.031, y0))
        goal = tcp_above_face(z1, (0.031, y1))
        out.append((start, goal))
    return out


def time_plans(planner: OMPLPlanner, queries) -> dict:
    times, methods, failures = [], {}, []
    in_contact = sum(not planner.world.is_valid(start) for start, _ in queries)
    for start, goal in queries:
        result = planner.plan(start, goal)
        times.append(result.planning_time)
        methods[result.extras["method"]] = methods.get(result.extras["method"], 0) + 1
        if not result.ok:
            failures.append(result.reason)
    ordered = sorted(times)
    return {
        "median_ms": 1000 * statistics.median(ordered),
        "p95_ms": 1000 * ordered[min(len(ordered) - 1, int(np.ceil(0.95 * len(ordered))) - 1)],
        "max_ms": 1000 * ordered[-1],
        "methods": methods,
        "failures": failures,
        "in_contact": in_contact,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plans", type=int, default=100, help="plans per run")
    parser.add_argument("--seed", type=int, default=0, help="seed of the queries and of OMPL")
    parser.add_argument("--cpu", type=int, default=None,
                        help="pin to this core (default: the first one allowed)")
    parser.add_argument("--no-pin", action="store_true", help="do not pin to one core")
    parser.add_argument("--task", nargs="*", default=[], metavar="TASK",
                        help="also time recovery plans on simulated tasks: one real jam in the "
                             "simulator, then --plans jammed poses 1-4 mm beside rp0's axis")
    args = parser.parse_args(argv)
    if hasattr(os, "sched_setaffinity") and not args.no_pin:
        allowed = sorted(os.sched_getaffinity(0))
        cpu = allowed[0] if args.cpu is None else args.cpu
        os.sched_setaffinity(0, {cpu})
        print(f"pinned to CPU {cpu}")
    scene = socket_scene()
    scale = (0.01, 0.06)
    t = time.perf_counter()
    planner = OMPLPlanner(scene, franka_box(), scale, seed=args.seed + 1)
    forced = OMPLPlanner(planner.world, franka_box(), scale, direct=False)
    wide = OMPLPlanner(planner.world, franka_box(0.04), scale)
    print(f"collision world and planners built in {1000 * (time.perf_counter() - t):.0f} ms; "
          f"check step {1000 * planner.check_step:.2f} mm, margin {1000 * planner.margin:.1f} mm")
    runs = [
        ("recovery", planner, recovery_queries(args.plans, args.seed)),
        ("recovery, RRT forced", forced, recovery_queries(args.plans, args.seed)),
        ("detour", wide, detour_queries(args.plans, args.seed)),
    ]
    coacd = asset_scene()
    if coacd is not None:
        asset = OMPLPlanner(coacd, franka_box(tip=ASSET_TIP), scale)
        asset_forced = OMPLPlanner(asset.world, franka_box(tip=ASSET_TIP), scale, direct=False)
        queries = recovery_queries(args.plans, args.seed, tip=ASSET_TIP)
        runs += [("CoACD socket", asset, queries), ("CoACD socket, RRT", asset_forced, queries)]
    else:
        print("assets/socket and assets/plug not built: skipping the CoACD socket runs")
    closers = []
    for task in args.task:
        import benchmark
        from benchmark.recovery_planning import jam, jam_poses, make_planner

        demo = benchmark.load_demo(task)
        env = benchmark.make_env(task, seed=demo.metadata.get("seed"), deterministic_resets=True)
        goal = demo.tcp_poses[demo.rp0]
        starts = jam_poses(jam(env, demo), goal, args.plans, args.seed)
        task_planner = make_planner(task, env, seed=None)
        task_forced = make_planner(task, env, seed=None, direct=False)
        closers += [env, task_planner, task_forced]
        queries = [(s, goal) for s in starts]
        runs += [(task, task_planner, queries), (f"{task}, RRT", task_forced, queries)]
    print(f"{'run':<22} {'plans':>5} {'median ms':>10} {'p95 ms':>8} {'max ms':>8} "
          f"{'start in contact':>16}  methods")
    ok = True
    for name, p, queries in runs:
        stats = time_plans(p, queries)
        methods = ", ".join(f"{k} {v}" for k, v in sorted(stats["methods"].items()))
        print(f"{name:<22} {len(queries):>5} {stats['median_ms']:>10.2f} {stats['p95_ms']:>8.2f} "
              f"{stats['max_ms']:>8.2f} {stats['in_contact']:>16}  {methods}")
        for reason in sorted(set(stats["failures"])):
            print(f"    failure: {reason} (x{stats['failures'].count(reason)})")
        ok = ok and not stats["failures"]
    planner.close()
    for thing in closers:
        thing.close()
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
