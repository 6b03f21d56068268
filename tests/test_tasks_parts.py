"""Pieces of the insertion tasks that need no simulator: recover-point rules and the human-like
expert's plan."""

from __future__ import annotations

import numpy as np
import pytest

from benchmark.demos.expert import HumanLikeExpert
from benchmark.demos.recover_points import RecoverPointError, RecoverPointRules, find_recover_points

DOWN = np.array([1.0, 0.0, 0.0, 0.0])


def _profile():
    # 0..9 free descent from 8 cm, 10..14 hover (still) at tips 3.5 cm, 15..29 descent, a touch
    # at 30, the inserts go in from 31 on.
    depth = np.concatenate([np.linspace(-0.08, -0.036, 10), np.full(5, -0.035),
                            np.linspace(-0.033, -0.001, 15), [0.0],
                            np.linspace(0.001, 0.009, 9)])
    force = np.zeros_like(depth)
    force[30] = 4.0
    speed = np.full_like(depth, 0.02)
    speed[10:15] = 0.001
    return depth, force, speed


def test_recover_points_pick_the_pause_and_the_engaged_pose():
    depth, force, speed = _profile()
    rp0, rp1 = find_recover_points(depth, force, speed)
    assert rp0 == 14  # the last still pose at least 3 cm above the face
    assert depth[rp1] >= 0.003 and depth[rp1 - 1] < 0.003
    # without speeds: the last safe pose
    rp0, _ = find_recover_points(depth, force)
    assert depth[rp0] <= -0.03 and depth[rp0 + 1] > -0.03


def test_recover_points_explain_what_is_missing():
    depth, force, speed = _profile()
    with pytest.raises(RecoverPointError, match="never touches"):
        find_recover_points(np.full(10, -0.05), np.zeros(10))
    with pytest.raises(RecoverPointError, match="engaged"):
        find_recover_points(np.minimum(depth, 0.002), force, speed)
    with pytest.raises(RecoverPointError, match="above"):
        find_recover_points(depth[11:], force[11:], speed[11:],
                            RecoverPointRules(clearance=0.04))
    with pytest.raises(ValueError, match="one value per pose"):
        find_recover_points(depth, force[:-1])


def test_expert_follows_its_plan_to_the_goal():
    goal = np.concatenate([[0.5, 0.0, 0.126], DOWN])
    expert = HumanLikeExpert(goal, (0.01, 0.06), seed=0, tremor=0.0)
    pose = goal.copy()
    pose[2] += 0.15
    for _ in range(200):  # a perfect kinematic arm
        a = expert.act(pose, success=pose[2] <= goal[2] + 1e-4)
        assert np.all(np.abs(a) <= 1.0)
        pose[:3] += a[:3] * 0.01
        if expert.done:
            break
    assert expert.done
    assert np.linalg.norm(pose[:2] - goal[:2]) < 1e-3 and pose[2] <= goal[2] + 1e-3
