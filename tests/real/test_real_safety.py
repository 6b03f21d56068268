"""Property tests: whatever the actions, no pose outside the safety box ever reaches the arm."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from autoserl.pose import SafetyBox, quat_from_rotvec, quat_multiply
from real.fakes import SimArm
from real.safety import SafeArm, SafetyError, UnsafeActionError, check_action

DOWN = np.array([1.0, 0.0, 0.0, 0.0])
HOME = np.concatenate([[0.5, 0.0, 0.25], DOWN])

unit = st.floats(-1.0, 1.0, allow_nan=False)
actions = st.lists(st.lists(unit, min_size=6, max_size=6), min_size=1, max_size=40)
corner = st.sampled_from([-1.0, 1.0])
saturated = st.lists(corner, min_size=6, max_size=6)
# Adversarial: saturated actions held for many steps push into edges and corners; the last one
# is held for at least 20 steps, long enough to reach the faces it pushes at.
adversarial = st.builds(lambda pushes, last: [*pushes, last],
                        st.lists(st.tuples(saturated, st.integers(1, 25)), max_size=5),
                        st.tuples(saturated, st.integers(20, 25)))


def _start(offset, rot):
    start = HOME.copy()
    start[:3] += offset
    start[3:] = quat_multiply(quat_from_rotvec(np.asarray(rot)), HOME[3:])
    return start


starts = st.builds(
    _start,
    st.tuples(st.floats(-0.03, 0.03), st.floats(-0.03, 0.03), st.floats(-0.16, 0.01)),
    st.tuples(*[st.floats(-0.01, 0.01)] * 3))


def _assert_all_inside(env, arm):
    assert arm.commands, "nothing was sent"
    for _, pose in arm.commands:
        assert env.box.contains(pose, tol=1e-9), env.box.relative(pose)


FIXTURE_OK = [HealthCheck.function_scoped_fixture]


@settings(max_examples=40, deadline=None, suppress_health_check=FIXTURE_OK)
@given(start=starts, seq=actions)
def test_random_actions_never_leave_the_box(make_env, start, seq):
    env, arm, _ = make_env(start=start, reset_speed=0.25, reset_rot_speed=1.0)
    env.reset()
    for a in seq:
        env.step(np.asarray(a, dtype=np.float32))
    _assert_all_inside(env, arm)


@settings(max_examples=30, deadline=None, suppress_health_check=FIXTURE_OK)
@given(start=starts, plan=adversarial)
def test_saturated_actions_into_edges_never_leave_the_box(make_env, start, plan):
    env, arm, _ = make_env(start=start, reset_speed=0.25, reset_rot_speed=1.0, max_steps=1000)
    env.reset()
    for a, repeat in plan:
        for _ in range(repeat):
            env.step(np.asarray(a, dtype=np.float32))
    _assert_all_inside(env, arm)
    # pushing a face keeps the arm on it (the clip holds, it does not bounce back)
    rel_t, _ = env.box.relative(arm.commands[-1][1])
    a, _ = plan[-1]
    for axis in range(3):
        edge = env.box.translation_high[axis] if a[axis] > 0 else env.box.translation_low[axis]
        assert abs(rel_t[axis] - edge) < 1e-6


@settings(max_examples=60, deadline=None)
# (components within 1e-12 of zero are zeroed: denormal quaternion parts make numpy warn in
# autoserl.pose.quat_to_rotvec's unused branch; the clip itself is right either way)
@given(pose=st.lists(st.floats(-2, 2).map(lambda x: 0.0 if abs(x) < 1e-12 else x),
                    min_size=7, max_size=7))
def test_safe_arm_clips_any_pose_into_the_box(pose):
    pose = np.asarray(pose)
    if np.linalg.norm(pose[3:]) < 1e-3:
        pose[3:] = [0, 0, 0, 1]
    pose[3:] /= np.linalg.norm(pose[3:])
    box = SafetyBox.symmetric_rotation(HOME, (-0.03, -0.03, -0.16), (0.03, 0.03, 0.01), 0.01)
    arm = SimArm()
    arm.connect()
    safe = SafeArm(arm, box)
    sent = safe.move_to(pose)
    assert box.contains(sent, tol=1e-9) and box.contains(arm.target, tol=1e-9)


def test_safe_arm_refuses_non_finite_poses():
    box = SafetyBox.symmetric_rotation(HOME, (-0.03,) * 3, (0.03,) * 3, 0.01)
    arm = SimArm()
    arm.connect()
    with pytest.raises(SafetyError):
        SafeArm(arm, box).move_to(np.array([np.nan, 0, 0, 0, 0, 0, 1]))
    assert arm.commands == []


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=6, max_size=6))
def test_check_action_accepts_exactly_finite_unit_actions(a):
    arr = np.asarray(a)
    ok = bool(np.all(np.isfinite(arr)) and np.all(np.abs(arr) <= 1 + 1e-6))
    if ok:
        assert np.all(np.abs(check_action(a)) <= 1.0)
    else:
        with pytest.raises(UnsafeActionError):
            check_action(a)


def test_the_env_reports_a_clip_only_when_the_box_changed_the_command(make_env):
    env, arm, _ = make_env(reset_speed=0.25, reset_rot_speed=1.0)
    env.reset()
    still = [env.step(np.zeros(6, np.float32))[4] for _ in range(3)]
    pushed = [env.step(np.array([0, 0, 1.0, 0, 0, 0], np.float32))[4] for _ in range(6)]
    assert not any(i["target_clipped"] or i["position_clipped"] for i in still)
    # the box's top is 1 cm above home: 1 cm steps reach it at once and stay clipped
    assert pushed[-1]["position_clipped"] and pushed[-1]["target_clipped"]
    assert sum(i["position_clipped"] for i in pushed) >= 5
