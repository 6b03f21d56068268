"""The Franka driver against franky-sim (a MuJoCo server that speaks the robot's protocol).

Integration test, left out of the default suite: run it with
``pip install -e '.[robots-sim]' && pytest -m integration``.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def sim_host():
    try:
        import franky  # noqa: F401
        from franky_sim import SimulationServer
    except ImportError as exc:
        raise RuntimeError("the integration tests need the robots-sim extra: "
                           "pip install -e '.[robots-sim]'") from exc
    from franky_sim.mujoco_simulator import MujocoSimulator

    sim = MujocoSimulator(enable_visualization=False)
    sim.add_robot()
    sim.init()
    server = SimulationServer(sim)
    server.init()
    server.run_async()
    try:
        yield server.robot_servers[0].hostname
    finally:
        server.cleanup()


def test_franka_arm_tracks_a_compliant_target_in_franky_sim(sim_host):
    from real.franka import FrankaArm, FrankaConfig

    arm = FrankaArm(FrankaConfig(hostname=sim_host, realtime=False))
    with arm:
        start = arm.tcp_pose()
        state = arm.read_state()
        assert state.tcp_pose.shape == (7,) and state.tcp_wrench.shape == (6,)
        target = start.copy()
        for _ in range(15):
            target[2] -= 0.002
            arm.move_to(target)
            time.sleep(0.1)
        reached = arm.tcp_pose()
        assert start[2] - reached[2] > 0.02  # followed the 3 cm descent (impedance lag)
        arm.stop()
        arm.recover_errors()
        arm.move_to(reached)  # a new tracker after the stop
        time.sleep(0.2)
        assert np.linalg.norm(arm.tcp_pose()[:3] - reached[:3]) < 0.01
