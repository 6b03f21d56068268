"""Shared fixtures for the real-robot tests: a virtual clock and an env on the simulated arm."""

from __future__ import annotations

import numpy as np
import pytest

from autoserl.pose import ActionScale, SafetyBox
from real.env import EnvSettings, RealRobotEnv
from real.fakes import SimArm, SimArmConfig
from real.inputs import QueueKeySource

DOWN = np.array([1.0, 0.0, 0.0, 0.0])
HOME = np.concatenate([[0.5, 0.0, 0.25], DOWN])


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "integration: runs a driver against a real protocol peer (e.g. franky-sim); "
                   "skipped where the peer is not installed")


class VirtualClock:
    """Time that only moves when someone sleeps: 300 steps at 10 Hz run in milliseconds."""

    def __init__(self, t0: float = 1000.0):
        self.t = t0

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += max(0.0, float(dt))


def franka_box(home=HOME) -> SafetyBox:
    return SafetyBox.symmetric_rotation(home, (-0.03, -0.03, -0.16), (0.03, 0.03, 0.01), 0.01)


@pytest.fixture
def vclock():
    return VirtualClock()


@pytest.fixture
def make_env(vclock):
    """``make_env(**settings) -> (env, arm, keys)`` on a SimArm; virtual time unless
    ``real_time=True``."""
    made = []

    def factory(real_time: bool = False, arm_config: SimArmConfig | None = None,
                start=None, success_fn=None, keys=True, env_kwargs=None, **settings):
        import time

        clock = time.monotonic if real_time else vclock
        sleep = time.sleep if real_time else vclock.sleep
        cfg = arm_config or SimArmConfig(initial_pose=HOME if start is None else start)
        arm = SimArm(cfg, clock=clock)
        settings.setdefault("safety_box", franka_box())
        settings.setdefault("action_scale", ActionScale(0.01, 0.06))
        settings.setdefault("settle_time", 0.0)
        key_source = (QueueKeySource() if keys is True else keys) if keys else None
        env = RealRobotEnv(arm, EnvSettings(**settings), keys=key_source, success_fn=success_fn,
                           clock=clock, sleep=sleep, **(env_kwargs or {}))
        made.append(env)
        return env, arm, key_source

    yield factory
    for env in made:
        env.close()
