"""How long the real-robot env's driver calls take while the trainer learns, against their deadline.

Run: ``python -m benchmark.speed_watchdog [--steps 300] [--control-hz 20] [--learner both]``.
The trainer runs AutoSERL on :class:`~real.env.RealRobotEnv` over the simulated arm
(:class:`~real.fakes.SimArm` in real time, the kinematic insertion cell and its demo), once with
the learner in the loop (``sync``) and once in a background thread (``async``,
``--async-learner``). Every driver call goes through the env's
:class:`~real.safety.CallWatchdog`, which stops the robot when a call overruns its deadline
(``EnvSettings.call_timeout``, half the control period unless set); this prints the calls'
durations, how many took over 25 %, 50 % and 100 % of that deadline, and how many control
ticks came late (``Deadline.overruns``: a step that started after its tick).

Run it on the lab PC before a real run: the calls to a real arm add the driver's own time to
these figures, so a PC that already comes near the deadline on the simulated arm will stop
real runs on spurious timeouts.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from typing import Callable

import numpy as np

from autoserl.intervention import InterventionConfig
from autoserl.learner import SACConfig
from autoserl.trainer import TrainConfig, Trainer
from benchmark.kinematic import KinematicInsertionEnv, record_demo
from real.env import EnvSettings, RealRobotEnv
from real.fakes import FakeGripper, SimArm, SimArmConfig
from real.inputs import QueueKeySource
from real.interfaces import DriverTimeout
from real.safety import CallWatchdog


class TimedWatchdog(CallWatchdog):
    """A :class:`CallWatchdog` that records how long each call took (s), deadline unchanged."""

    def __init__(self, name: str = "driver"):
        super().__init__(name)
        self.durations: list[float] = []

    def call(self, timeout: float, what: str, fn: Callable, *args):
        start = time.perf_counter()
        try:
            return super().call(timeout, what, fn, *args)
        finally:
            self.durations.append(time.perf_counter() - start)


def measure(async_learner: bool, steps: int, control_hz: float, batch_size: int = 256,
            compile: bool = True) -> dict:
    """Of one ``steps``-step run: ``durations`` (s) of its driver calls, their ``deadline`` (s),
    ``late_ticks`` and ``error``, the driver timeout that stopped the run early, else ``None``."""
    kin = KinematicInsertionEnv()
    arm = SimArm(SimArmConfig(initial_pose=kin.reset_pose), clock=time.monotonic)
    settings = EnvSettings(safety_box=kin.safety_box, control_hz=control_hz, max_steps=30,
                           action_scale=kin.scale, settle_time=0.0)
    env = RealRobotEnv(arm, settings, gripper=FakeGripper(), keys=QueueKeySource())
    env.watchdog.close()
    env.watchdog = watchdog = TimedWatchdog("SimArm")
    config = TrainConfig(total_steps=steps, learning_starts=10, eval_every=0, progress=False,
                         async_learner=async_learner, learner_threads=1)
    error = None
    try:
        with tempfile.TemporaryDirectory() as run_dir:
            Trainer(env, record_demo(kin), run_dir, interventions=InterventionConfig(),
                    sac=SACConfig(batch_size=batch_size, compile=compile), config=config).run()
    except DriverTimeout as exc:  # what the benchmark is looking for: report it, do not crash
        error = str(exc)
    finally:
        env.close()
    return {"durations": np.asarray(watchdog.durations), "deadline": settings.call_timeout,
            "late_ticks": env.deadline.overruns, "error": error}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300, help="env steps per run")
    parser.add_argument("--control-hz", type=float, default=20.0)
    parser.add_argument("--learner", choices=("sync", "async", "both"), default="both")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--no-compile", action="store_true", help="eager learner updates")
    args = parser.parse_args(argv)
    if args.steps < 20:
        parser.error(f"--steps must be at least 20 (learning starts at step 10), got {args.steps}")
    modes = ("sync", "async") if args.learner == "both" else (args.learner,)
    print(f"driver calls on the simulated arm at {args.control_hz:g} Hz, {args.steps} env steps "
          f"per run, batch {args.batch_size}")
    print(f"{'learner':<8}{'calls':>7}{'median':>9}{'p99':>9}{'p99.9':>9}{'max':>9}  "
          f"{'deadline':>8}  over 25 / 50 / 100 % of it  late ticks")
    over_deadline = 0
    for mode in modes:
        r = measure(mode == "async", args.steps, args.control_hz, args.batch_size,
                    not args.no_compile)
        durations, deadline = r["durations"], r["deadline"]
        ms = durations * 1000
        counts = [int((durations > f * deadline).sum()) for f in (0.25, 0.5, 1.0)]
        over_deadline += counts[-1]
        print(f"{mode:<8}{len(ms):>7}{np.median(ms):>7.2f}ms{np.percentile(ms, 99):>7.2f}ms"
              f"{np.percentile(ms, 99.9):>7.2f}ms{ms.max():>7.2f}ms  {deadline * 1000:>6.0f}ms  "
              f"{f'{counts[0]} / {counts[1]} / {counts[2]}':>24}  {r['late_ticks']:>10}")
        if r["error"] is not None:
            print(f"  the run stopped early: {r['error']}")
    return 1 if over_deadline else 0


if __name__ == "__main__":
    raise SystemExit(main())
