"""``autoserl-bench interventions``: the three interventions against scripted worst-case policies.

Scripted policies stand in for a learner at its worst (standing still, pushing into a jam,
drifting away, acting at random) and the table shows what each intervention setting does about
them, on the kinematic stand-in cell (no physics engine; the default) or on simulated tasks
(``--task plug_insertion usb_insertion``, with the task's OMPL planner). One more stands in for a
learner that knows only the end of the task ("last push only": straight down once within 8 mm
above and 2 mm beside the demo's final pose, else still): what it wins is what the interventions
do for a policy that never learned the approach.

``--episodes N`` plays each row from N resets (seeds ``--seed`` … ``--seed + N − 1``): on a
simulated task each reset is perturbed, so one episode is one sample.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Callable

import numpy as np

from autoserl import tasks
from autoserl.intervention import AutoIntervention, InterventionConfig, InterventionWrapper

Policy = Callable[[int, dict, np.random.Generator], np.ndarray]


@dataclass(frozen=True)
class Scenario:
    name: str
    policy: Policy
    start_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _last_push_only(demo, above: float = 0.008, beside: float = 0.002) -> Policy:
    goal = demo.tcp_poses[-1, :3]
    zero, down = np.zeros(6, dtype=np.float32), np.array([0, 0, -0.5, 0, 0, 0], np.float32)

    def policy(t: int, obs: dict, rng: np.random.Generator) -> np.ndarray:
        p = obs["state"]["tcp_pose"][:3]
        near = np.linalg.norm(p[:2] - goal[:2]) < beside and p[2] < goal[2] + above
        return down if near else zero
    return policy


def scenarios(demo) -> list[Scenario]:
    zero = np.zeros(6, dtype=np.float32)
    return [
        Scenario("demo replay", lambda t, o, r: demo.actions[t] if t < len(demo) else zero),
        Scenario("demo replay, 3 mm off", lambda t, o, r: demo.actions[t] if t < len(demo)
                 else zero, (0.003, 0.0, 0.0)),
        Scenario("standing still", lambda t, o, r: zero),
        Scenario("push down, 3 mm off", lambda t, o, r: np.array([0, 0, -0.5, 0, 0, 0]),
                 (0.003, 0.0, 0.0)),
        Scenario("drifting away (+x)", lambda t, o, r: np.array([0.3, 0, 0, 0, 0, 0])),
        Scenario("random", lambda t, o, r: r.uniform(-1, 1, 6)),
        Scenario("last push only", _last_push_only(demo)),
    ]


SETTINGS = {
    "autoserl": InterventionConfig(termination=False),
    "no window": InterventionConfig(window=False, termination=False),
    "no recovery": InterventionConfig(recovery=False, termination=False),
    "off": None,
}


def rollout(env, demo, scenario: Scenario, config: InterventionConfig | None, seed: int,
            planner=None):
    ctl = AutoIntervention(demo, config or InterventionConfig(), planner=planner)
    env = InterventionWrapper(env, ctl, enabled=config is not None)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed, options={"start_offset": scenario.start_offset})
    trace, kinds = [obs["state"]["tcp_pose"][:3].copy()], []
    for t in range(300):
        obs, _, terminated, truncated, info = env.step(scenario.policy(t, obs, rng))
        trace.append(obs["state"]["tcp_pose"][:3].copy())
        kinds.append(info["intervention"])
        if terminated or truncated:
            break
    return {"success": bool(info["success"]), "steps": t + 1,
            "window": kinds.count("window"), "recovery": kinds.count("recovery"),
            "recoveries": ctl.episode.recoveries, "trace": np.array(trace), "kinds": kinds}


def run(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise SystemExit(f"autoserl-bench interventions: --episodes must be >= 1, "
                         f"got {args.episodes}")
    for i, task in enumerate(args.task):
        demo = tasks.load_demo(task)
        env = tasks.make_env(task, seed=args.seed)
        planner = tasks.make_planner(task, env)
        try:
            print(f"{task}: demo of {len(demo)} steps, recover points {demo.recover_points}, "
                  f"th1={InterventionConfig.th1} th2={InterventionConfig.th2} "
                  f"l_stag={InterventionConfig.l_stag}, planner "
                  f"{type(planner).__name__ if planner else 'straight path'}")
            if args.episodes > 1:
                print(f"each row: {args.episodes} episodes (reset seeds {args.seed}…"
                      f"{args.seed + args.episodes - 1}); steps, window, recovery and "
                      f"recoveries are means")
            header = f"{'policy':<24}{'setting':<13}{'success':>8}{'steps':>7}{'window':>8}" \
                     f"{'recovery':>9}{'recoveries':>11}"
            print(header)
            print("-" * len(header))
            results = {}
            for scenario in scenarios(demo):
                for setting, config in SETTINGS.items():
                    runs = [rollout(env, demo, scenario, config, args.seed + k, planner)
                            for k in range(args.episodes)]
                    results[(scenario.name, setting)] = runs[0]  # the plot's trace
                    wins = sum(r["success"] for r in runs)
                    mean = {key: np.mean([r[key] for r in runs])
                            for key in ("steps", "window", "recovery", "recoveries")}
                    print(f"{scenario.name:<24}{setting:<13}{f'{wins}/{len(runs)}':>8}"
                          f"{mean['steps']:>7.0f}{mean['window']:>8.0f}{mean['recovery']:>9.0f}"
                          f"{mean['recoveries']:>11.1f}")
        finally:
            if planner is not None:
                planner.close()
            env.close()
        if args.plot:
            out = args.plot if len(args.task) == 1 else args.plot.replace(".png", f"_{task}.png")
            plot(demo, results, out)
            print(f"plot written to {out}")
        if i + 1 < len(args.task):
            print()
    return 0


def plot(demo, results, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = ["standing still", "push down, 3 mm off", "drifting away (+x)"]
    fig, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 4.5))
    colours = {"none": "tab:blue", "window": "tab:orange", "recovery": "tab:red"}
    for ax, name in zip(axes, names):
        origin = demo.positions[-1]
        ax.plot((demo.positions[:, 0] - origin[0]) * 1000, (demo.positions[:, 2] - origin[2])
                * 1000, "k--", lw=1, label="demo")
        r = results[(name, "autoserl")]
        tr = (r["trace"] - origin) * 1000
        for kind, colour in colours.items():
            idx = [i for i, k in enumerate(r["kinds"]) if k == kind]
            ax.scatter(tr[1:][idx, 0], tr[1:][idx, 2], s=8, c=colour, label=kind)

        ax.set_title(f"{name}: {'success' if r['success'] else 'failure'} in {r['steps']} steps")
        ax.set_xlabel("x (mm, from the demo's end)")
        ax.set_ylabel("z (mm)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("interventions", help="drive the interventions on the kinematic cell",
                       description=__doc__)
    p.add_argument("--task", nargs="+", default=["kinematic_insertion"],
                   help="tasks to run on (default: the kinematic cell)")
    p.add_argument("--seed", type=int, default=40, help="seed of the resets and the random policy")
    p.add_argument("--episodes", type=int, default=1,
                   help="episodes per row, from consecutive reset seeds (default 1)")
    p.add_argument("--plot", metavar="PNG", help="save x–z traces coloured by intervention kind")
    p.set_defaults(func=run)
