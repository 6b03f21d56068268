"""Pose maths against scipy's independent implementation."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from autoserl.pose import (
    ActionScale,
    SafetyBox,
    action_between,
    apply_action,
    compose,
    identity_pose,
    inverse,
    quat_from_rotvec,
    quat_multiply,
    quat_to_rotvec,
    rotation_distance,
    slerp,
    slerp_path,
    translation_distance,
)

RNG = np.random.default_rng(0)


def random_pose(rng=RNG):
    return np.concatenate([rng.uniform(-1, 1, 3), Rotation.random(random_state=rng).as_quat()])


def same_rotation(q1, q2, atol=1e-9):
    return abs(abs(float(np.dot(q1, q2))) - 1.0) < atol


@pytest.mark.parametrize("seed", range(5))
def test_quaternion_product_and_maps_match_scipy(seed):
    rng = np.random.default_rng(seed)
    a, b = Rotation.random(random_state=rng), Rotation.random(random_state=rng)
    assert same_rotation(quat_multiply(a.as_quat(), b.as_quat()), (a * b).as_quat())
    rv = rng.normal(size=3)
    assert same_rotation(quat_from_rotvec(rv), Rotation.from_rotvec(rv).as_quat())
    q = a.as_quat()
    np.testing.assert_allclose(quat_to_rotvec(q), Rotation.from_quat(q).as_rotvec(), atol=1e-9)


def test_small_rotations_stay_exact():
    rv = np.array([1e-9, -2e-9, 3e-9])
    np.testing.assert_allclose(quat_to_rotvec(quat_from_rotvec(rv)), rv, atol=1e-15)
    np.testing.assert_allclose(quat_to_rotvec(np.array([0, 0, 0, 1.0])), 0.0)


def test_compose_and_inverse():
    a, b = random_pose(), random_pose()
    ab = compose(a, b)
    expected_pos = a[:3] + Rotation.from_quat(a[3:]).apply(b[:3])
    np.testing.assert_allclose(ab[:3], expected_pos, atol=1e-12)
    assert same_rotation(ab[3:], (Rotation.from_quat(a[3:]) * Rotation.from_quat(b[3:])).as_quat())
    ident = compose(a, inverse(a))
    np.testing.assert_allclose(ident[:3], 0.0, atol=1e-12)
    assert same_rotation(ident[3:], identity_pose()[3:])


@pytest.mark.parametrize("scale", [(0.01, 0.06), (0.005, 0.05)])
def test_action_round_trip_both_directions(scale):
    for _ in range(20):
        pose = random_pose()
        action = RNG.uniform(-1, 1, 6)
        target = apply_action(pose, action, scale)
        np.testing.assert_allclose(action_between(pose, target, scale), action, atol=1e-9)
        # the contract: position + a[:3]*s_t, rotation Exp(a[3:]*s_r) · R (base frame, left)
        np.testing.assert_allclose(target[:3], pose[:3] + action[:3] * scale[0], atol=1e-12)
        expected = Rotation.from_rotvec(action[3:] * scale[1]) * Rotation.from_quat(pose[3:])
        assert same_rotation(target[3:], expected.as_quat())


def test_action_scale_validation():
    with pytest.raises(ValueError, match="translation must be > 0"):
        ActionScale(0.0, 0.06)
    with pytest.raises(ValueError, match="rotation must be > 0"):
        ActionScale.of((0.01, -1.0))


def test_distances():
    a = np.array([0, 0, 0, 0, 0, 0, 1.0])
    b = np.concatenate([[0.3, 0.4, 0.0], Rotation.from_rotvec([0, 0, 0.5]).as_quat()])
    assert translation_distance(a, b) == pytest.approx(0.5)
    assert rotation_distance(a, b) == pytest.approx(0.5)
    # q and -q are the same rotation
    c = b.copy()
    c[3:] *= -1
    assert rotation_distance(b, c) == pytest.approx(0.0, abs=1e-7)


@pytest.mark.parametrize("degrees", [0.001, 0.01, 0.03, 0.1, 1.0, 90.0, 179.0])
def test_rotation_distance_keeps_small_angles_on_float32_poses(degrees):
    # SAPIEN's poses are float32; 2·arccos(|q_a·q_b|) read 0.001–0.03° turns as anything from 0
    # to about twice the angle (up to 0.037° off), and the reset-condition readback reported a 0°
    # start rotation for reset seed 110 with it.
    rng = np.random.default_rng(int(degrees * 1000))
    a = Rotation.random(200, random_state=rng)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    turn = Rotation.from_rotvec(axes * np.deg2rad(degrees))
    qa = a.as_quat().astype(np.float32)
    qb = (turn * a).as_quat().astype(np.float32)
    expected = (Rotation.from_quat(qb) * Rotation.from_quat(qa).inv()).magnitude()
    poses_a = np.concatenate([np.zeros((200, 3)), qa], axis=1)
    poses_b = np.concatenate([np.zeros((200, 3)), qb], axis=1)
    got = rotation_distance(poses_a, poses_b)
    np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-6)
    np.testing.assert_allclose(np.degrees(got), degrees, rtol=0.02, atol=1e-4)


def test_slerp_matches_scipy_and_path_ends_at_goal():
    r = Rotation.random(2, random_state=1)
    ts = np.linspace(0, 1, 7)
    ours = slerp(r[0].as_quat(), r[1].as_quat(), ts)
    ref = Slerp([0, 1], r)(ts).as_quat()
    for q1, q2 in zip(ours, ref):
        assert same_rotation(q1, q2, atol=1e-9)
    start, goal = random_pose(), random_pose()
    path = slerp_path(start, goal, 5)
    assert path.shape == (5, 7)
    np.testing.assert_allclose(path[-1, :3], goal[:3])
    assert same_rotation(path[-1, 3:], goal[3:])
    steps = np.linalg.norm(np.diff(np.vstack([start[None], path])[:, :3], axis=0), axis=1)
    np.testing.assert_allclose(steps, steps[0])  # evenly spaced


def make_box():
    reset = np.concatenate([[0.5, 0.0, 0.3], Rotation.from_euler("x", np.pi).as_quat()])
    return SafetyBox.symmetric_rotation(reset, (-0.03, -0.03, -0.16), (0.03, 0.03, 0.01), 0.01)


def test_safety_box_clips_translation_and_rotation():
    box = make_box()
    inside = box.reset_pose.copy()
    inside[:3] += [0.01, -0.02, -0.1]
    np.testing.assert_allclose(box.clip(inside), inside, atol=1e-12)
    assert box.contains(inside)

    far = box.reset_pose.copy()
    far[:3] += [0.5, -0.5, -0.5]
    clipped = box.clip(far)
    np.testing.assert_allclose(clipped[:3] - box.reset_pose[:3], [0.03, -0.03, -0.16], atol=1e-12)

    tilted = box.reset_pose.copy()
    tilt = Rotation.from_rotvec([0.2, 0.0, -0.005])
    tilted[3:] = (tilt * Rotation.from_quat(tilted[3:])).as_quat()
    clipped = box.clip(tilted)
    _, rel_r = box.relative(clipped)
    np.testing.assert_allclose(rel_r, [0.01, 0.0, -0.005], atol=1e-9)
    assert box.contains(clipped)
    assert not box.contains(tilted)


def test_same_pose_treats_q_and_minus_q_as_one_orientation():
    from autoserl.pose import same_pose, same_position

    box = make_box()
    pose = box.reset_pose.copy()
    flipped = np.concatenate([pose[:3], -pose[3:]])
    assert same_pose(pose, flipped) and same_pose(flipped, box.clip(pose))
    moved = pose.copy()
    moved[0] += 1e-6
    assert not same_pose(pose, moved) and not same_position(pose, moved)
    assert same_position(flipped, pose) and same_position(moved, pose, atol=2e-6)
    turned = pose.copy()
    turned[3:] = (Rotation.from_rotvec([1e-6, 0, 0]) * Rotation.from_quat(pose[3:])).as_quat()
    assert not same_pose(pose, turned) and not same_pose(flipped, turned)


def test_safety_box_rejects_bad_input():
    box = make_box()
    bad = box.reset_pose.copy()
    bad[0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        box.clip(bad)
    with pytest.raises(ValueError, match="translation_low must be <="):
        SafetyBox.symmetric_rotation(box.reset_pose, (0.1, 0, 0), (0, 0, 0), 0.01)
    with pytest.raises(ValueError, match="reset_pose must be 7"):
        SafetyBox.symmetric_rotation(np.zeros(6), (0, 0, 0), (0, 0, 0), 0.01)
