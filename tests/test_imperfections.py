"""The real cell's imperfections (issue #7, :mod:`benchmark.tasks.imperfections`): each one
switches off, all off is the cell exactly as it was, and with the defaults on each behaves as
documented — reset error, sensor noise and the drifting wrench bias, hand and gripper reading
noise, command latency (one control period delays a command by exactly one step), the held
object's per-episode seat in the hand — and AutoSERL's interventions still solve every task from
its one shipped demo.

``data/imperfections_off_golden.npz``: readings of the contract env before issue #7 (commit
ffa2fdf), seed 0, the actions stored with them, ``noise=False, jitter=False`` ("ideal") and the
defaults of then ("noisy"), for the plug and the tape task.

About a minute and a half on 2 CPUs; the six-task acceptance run is behind ``-m slow`` (5 min
18 s on 2 CPUs, beside other work).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import benchmark
from autoserl.evaluation import evaluate
from autoserl.intervention import AutoIntervention, InterventionConfig, InterventionWrapper
from autoserl.pose import compose, inverse, quat_to_rotvec, rotation_distance
from benchmark.tasks.imperfections import (
    CellImperfections,
    GraspVariation,
    SensorNoise,
    WrenchBias,
    WrenchDrift,
)

GOLDEN = Path(__file__).parent / "data" / "imperfections_off_golden.npz"
OFF = CellImperfections.off()
ZERO = np.zeros(6, np.float32)


def _readings(env, actions) -> dict[str, np.ndarray]:
    obs, _ = env.reset()
    rows = {k: [v.copy()] for k, v in obs["state"].items()}
    rows["true_tcp_pose"] = [env.unwrapped.tcp_pose.copy()]
    for a in actions:
        obs, *_ = env.step(a)
        for k, v in obs["state"].items():
            rows[k].append(v.copy())
        rows["true_tcp_pose"].append(env.unwrapped.tcp_pose.copy())
    env.close()
    return {k: np.asarray(v) for k, v in rows.items()}


# --- the switches -------------------------------------------------------------------------------


def test_every_imperfection_is_on_by_default_and_switches_off_alone():
    on = CellImperfections()
    assert on.reset_translation == 0.002 and on.reset_rotation == pytest.approx(np.deg2rad(0.5))
    assert on.sensor_noise == SensorNoise() and on.sensor_noise.hand > 0
    assert on.wrench_drift.enabled and on.grasp_variation.enabled
    assert on.hand_grasp_variation.enabled
    assert on.command_latency == 0.0  # on request only: it must match the demo's
    off = CellImperfections.of("off")
    assert off == CellImperfections.off() == CellImperfections.of(False)
    assert not (off.reset_error or off.wrench_drift.enabled or off.grasp_variation.enabled
                or off.hand_grasp_variation.enabled)
    assert off.command_latency == 0 and off.sensor_noise == SensorNoise.none()
    assert CellImperfections.of(None) == CellImperfections.of("on") == on
    # one at a time, by dict (JSON env options) or by dataclasses.replace
    for field, value, check in (
        ("command_latency", 0.1, lambda c: c.command_latency == 0.1),
        ("grasp_variation", False, lambda c: not c.grasp_variation.enabled),
        ("hand_grasp_variation", False, lambda c: not c.hand_grasp_variation.enabled),
        ("wrench_drift", False, lambda c: not c.wrench_drift.enabled),
        ("sensor_noise", {"hand": 0.0}, lambda c: c.sensor_noise.hand == 0.0),
        ("reset_translation", 0.0, lambda c: c.reset_translation == 0.0),
    ):
        config = CellImperfections.of({field: value})
        assert check(config)
        others = [f for f in ("reset_translation", "reset_rotation", "sensor_noise",
                              "wrench_drift", "command_latency", "grasp_variation",
                              "hand_grasp_variation") if f != field]
        assert all(getattr(config, f) == getattr(on, f) for f in others), field
    # the older switches map onto it
    assert on.with_legacy_switches(False, None).sensor_noise == SensorNoise.none()
    assert not on.with_legacy_switches(False, None).wrench_drift.enabled
    assert not on.with_legacy_switches(None, False).reset_error
    legacy = CellImperfections.legacy()
    assert legacy.reset_error and legacy.sensor_noise.force == 0.5
    assert legacy.sensor_noise.hand == 0 and legacy.command_latency == 0
    with pytest.raises(ValueError, match="unknown imperfections"):
        CellImperfections.of({"latency": 1})
    with pytest.raises(ValueError, match="command_latency"):
        CellImperfections(command_latency=-0.1)
    with pytest.raises(ValueError, match="lateral"):
        GraspVariation(lateral=-1.0)
    with pytest.raises(ValueError):
        benchmark.make_env("plug_insertion", imperfections="sometimes")


@pytest.mark.parametrize("task", ["plug_insertion", "tape_hanging"])
def test_all_off_is_the_cell_before_the_imperfections(task):
    golden = np.load(GOLDEN)
    actions = golden["actions"]
    for label, options in (("ideal", {"imperfections": "off"}),
                           ("ideal", {"imperfections": "legacy", "noise": False, "jitter": False}),
                           ("noisy", {"imperfections": "legacy"})):
        got = _readings(benchmark.make_env(task, seed=0, **options), actions)
        for key, value in got.items():
            np.testing.assert_array_equal(value, golden[f"{task}/{label}/{key}"],
                                          err_msg=f"{task} {options} {key}")


# --- reset error ---------------------------------------------------------------------------------


class _StartRecorder(gym.Wrapper):
    def __init__(self, env):
        super().__init__(env)
        self.starts, self.grasps = [], []

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.starts.append(info["start_pose"].copy())
        self.grasps.append(self.env.unwrapped.grasp_offset)
        return obs, info


def test_reset_error_and_grasp_variation_apply_in_evaluation_too():
    env = _StartRecorder(benchmark.make_env("plug_insertion", max_episode_steps=1))
    try:
        evaluate(lambda obs: ZERO, env, episodes=6, seed=5)
        reset = env.unwrapped.reset_pose
        starts = np.asarray(env.starts)
        assert np.all(np.abs(starts[:, :3] - reset[:3]) <= 0.002 + 1e-6)
        assert all(float(rotation_distance(s, reset)) <= np.deg2rad(0.5) + 1e-6 for s in starts)
        assert np.ptp(starts[:, :3], axis=0).min() > 0.001  # they do vary, by millimetres
        assert len({tuple(g.round(9)) for g in env.grasps}) == 6
    finally:
        env.close()


# --- sensor noise, wrench drift, hand and gripper readings ---------------------------------------


def test_wrench_bias_drifts_within_bounds_and_is_redrawn_at_reset():
    drift_only = replace(OFF, wrench_drift=WrenchDrift())
    env = benchmark.make_env("plug_insertion", seed=2, imperfections=drift_only)
    try:
        biases = []
        for _ in range(2):
            obs, _ = env.reset()
            episode = [obs["state"]["tcp_wrench"]]
            for _ in range(120):  # 12 s in free space: the true wrench is zero
                obs, *_ = env.step(ZERO)
                episode.append(obs["state"]["tcp_wrench"])
                np.testing.assert_array_equal(obs["state"]["tcp_wrench"],
                                              env.unwrapped.wrench_bias)
            biases.append(np.asarray(episode))
        d = WrenchDrift()
        for b in biases:
            assert np.abs(b[:, :3]).max() <= d.bound_force
            assert np.abs(b[:, 3:]).max() <= d.bound_torque
            assert np.abs(b[0, :3]).max() > 0.01  # a residual after taring, not zero
            assert np.ptp(b[:, :3], axis=0).max() > 0.02  # it drifts over the episode ...
            assert np.abs(np.diff(b[:, :3], axis=0)).max() < 0.05  # ... slowly
        assert np.abs(biases[0][0] - biases[1][0]).max() > 0.01  # re-drawn at reset
    finally:
        env.close()


def test_wrench_drift_rate_is_a_few_tenths_of_a_newton_per_minute():
    d = WrenchDrift()
    rng = np.random.default_rng(0)
    walks = [WrenchBias(d, 0.1) for _ in range(400)]
    for w in walks:
        w.value = np.zeros(6)
        for _ in range(600):  # one minute at 10 Hz
            w.step(rng)
    end = np.asarray([w.value for w in walks])
    rms = np.sqrt((end[:, :3] ** 2).mean())
    assert 0.25 < rms < 0.32, rms  # 0.3 N per minute, a little less for the mean reversion
    assert 0.008 < np.sqrt((end[:, 3:] ** 2).mean()) < 0.011


def test_hand_finger_angles_and_gripper_width_are_noisy():
    for task, key in (("tape_hanging", "hand"), ("plug_insertion", "gripper")):
        env = benchmark.make_env(task, seed=1)
        try:
            obs, _ = env.reset()
            errors = []
            for _ in range(30):
                true = env.unwrapped.task.end_effector_reading()
                errors.append(obs["state"][key] - true)
                obs, *_ = env.step(ZERO)
            errors = np.asarray(errors)
            std = (SensorNoise().hand if key == "hand" else SensorNoise().gripper_width / 0.08)
            assert 0.5 * std < errors.std() < 1.5 * std, (task, errors.std())
        finally:
            env.close()
    env = benchmark.make_env("tape_hanging", seed=1, imperfections="off")
    try:
        obs, _ = env.reset()
        np.testing.assert_array_equal(obs["state"]["hand"],
                                      env.unwrapped.task.end_effector_reading())
    finally:
        env.close()


# --- command latency -----------------------------------------------------------------------------


@pytest.mark.parametrize("task", ["plug_insertion", "tape_hanging"])
def test_latency_delays_a_command_by_exactly_one_step(task):
    late = benchmark.make_env(task, seed=3, imperfections=replace(OFF, command_latency=0.1))
    now = benchmark.make_env(task, seed=3, imperfections=OFF)
    action = np.array([0.5, -0.3, -1.0, 0.2, 0.0, -0.4], np.float32)
    try:
        late.reset()
        now.reset()
        start = late.unwrapped.tcp_pose
        np.testing.assert_array_equal(start, now.unwrapped.tcp_pose)
        *_, info_late = late.step(action)
        *_, info_now = now.step(action)
        # the first step holds the start (the command is still on its way) ...
        np.testing.assert_array_equal(late.unwrapped.tcp_pose, start)
        assert np.linalg.norm(now.unwrapped.tcp_pose[:3] - start[:3]) > 0.003
        np.testing.assert_array_equal(info_late["target"], info_now["target"])
        # ... and the next step does exactly what the prompt cell did in the first one
        late.step(ZERO)
        np.testing.assert_array_equal(late.unwrapped.tcp_pose, now.unwrapped.tcp_pose)
    finally:
        late.close()
        now.close()


# --- the grasp -----------------------------------------------------------------------------------


@pytest.mark.parametrize("task", ["plug_insertion", "tape_hanging"])
def test_the_held_object_sits_differently_each_episode_within_the_bounds(task):
    on = CellImperfections()
    env = benchmark.make_env(task, seed=4, imperfections=replace(
        OFF, grasp_variation=on.grasp_variation, hand_grasp_variation=on.hand_grasp_variation))
    g = on.grasp_variation_of(env.unwrapped.task_cls.end_effector_key[0])
    try:
        task_env = env.unwrapped.task
        lateral_axes, rotation_axes = env.unwrapped.task_cls.grasp_free_axes
        nominal = env.unwrapped.task_cls.grasp()
        offsets = []
        for _ in range(4):
            env.reset()
            for _ in range(2):
                env.step(np.array([0, 0, -0.5, 0, 0, 0], np.float32))
            offset = env.unwrapped.grasp_offset
            offsets.append(offset)
            # the object really sits there: its true pose is the TCP's composed with the offset
            actual = compose(inverse(task_env.tcp_pose()), task_env.held_pose())
            expected = compose(offset, nominal)
            np.testing.assert_allclose(actual[:3], expected[:3], atol=2e-5)
            assert float(rotation_distance(actual, expected)) < 1e-4
            # within the bounds, and only along the axes the hand leaves free
            for i, axis in enumerate("xyz"):
                limit = (g.lateral if axis in lateral_axes else 0.0) + (g.axial if i == 2 else 0)
                assert abs(offset[i]) <= limit + 1e-12, (axis, offset)
            rotvec = quat_to_rotvec(offset[3:])
            for i, axis in enumerate("xyz"):
                assert abs(rotvec[i]) <= (g.rotation if axis in rotation_axes else 0) + 1e-9
        assert len({tuple(o.round(9)) for o in offsets}) == 4  # a new seat every episode
    finally:
        env.close()


def test_success_is_evaluated_on_the_objects_true_pose():
    """With the object shifted along the finger pads, the insertion measures (and so success)
    follow the object's true pose, not where the nominal grasp would put it."""
    from benchmark.assets import insertion_state

    shifted = replace(OFF, grasp_variation=GraspVariation(lateral=0.0005, axial=0, rotation=0))
    env = benchmark.make_env("plug_insertion", seed=0, imperfections=shifted)
    try:
        _, info = env.reset(options={"start_pose": env.unwrapped.reset_pose})
        task, cls = env.unwrapped.task, env.unwrapped.task_cls
        offset = env.unwrapped.grasp_offset
        assert abs(offset[0]) > 0.0001
        held, fixture = cls.assets()
        true = insertion_state(fixture, cls.fixture_pose(), held, task.held_pose())
        nominal = insertion_state(fixture, cls.fixture_pose(), held,
                                  compose(task.tcp_pose(), cls.grasp()))
        assert info["lateral_offset"] == pytest.approx(true[1], abs=1e-7)
        assert abs(true[1] - nominal[1]) > 0.5 * abs(offset[0])
    finally:
        env.close()


def test_the_scripted_demonstrator_aims_the_object_as_it_sits_in_the_hand():
    """The 20-demo baselines record in the imperfect cell: a grasp offset beyond the plug's
    0.5 mm clearance jams an expert aiming the nominal TCP pose (every seed tried), so the
    expert, like a person who sees the plug, aims at the episode's inserted pose."""
    from benchmark.demos.record import record_demo

    env = benchmark.make_env("plug_insertion", seed=0)
    try:
        env.reset()
        offset, aimed = env.unwrapped.grasp_offset, env.unwrapped.episode_inserted_pose()
        task = env.unwrapped.task
        # the object, held with this episode's offset at the aimed pose, is where the nominal
        # grasp puts it at the nominal inserted pose
        nominal_grasp = np.asarray(task.agent.held.grasp)
        seated = compose(aimed, compose(offset, nominal_grasp))
        assert np.allclose(seated, compose(env.unwrapped.inserted_pose, nominal_grasp),
                           atol=1e-9)
        assert np.linalg.norm(aimed[:3] - env.unwrapped.inserted_pose[:3]) > 1e-5
    finally:
        env.close()
    demo = record_demo("plug_insertion", seed=40)  # jammed at the face before the correction
    assert demo.metadata["imperfections"]["grasp_variation"]["lateral"] > 0


# --- AutoSERL on the imperfect cells (the acceptance run) ----------------------------------------

PUSH_DOWN = np.array([0, 0, -0.3, 0, 0, 0], np.float32)
PUSH_ON = np.array([0.3, 0.0, -0.1, 0, 0, 0], np.float32)
PULL = np.array([0.0, 0.0, 0.8, 0, 0, 0], np.float32)


def demo_policy(task, demo):
    """The demo's actions open loop, then what an operator would go on doing (pressing in,
    pressing the object toward the wall, pulling while the hook feels the drawer): the policies
    of tests/test_tasks_insertion.py and tests/test_tasks_ur5.py."""
    if task == "drawer_opening":
        force = np.asarray(demo.metadata["contact_force"][: len(demo)])
        pull_from = int(np.argmax(force > 3.0)) + 3

        def policy(t, obs):
            if t < pull_from:
                return demo.actions[t]
            return PULL if obs["state"]["tcp_wrench"][2] < -2.5 else ZERO

        return policy
    push = PUSH_DOWN if task in ("plug_insertion", "usb_insertion") else PUSH_ON
    return lambda t, obs: demo.actions[t] if t < len(demo) else push


def run_episodes(task: str, episodes: int = 20, seed: int = 100) -> tuple[int, int]:
    """``(with interventions, open loop)`` successes on ``episodes`` perturbed episodes of the
    default (imperfect) cell: the demo policy through AutoSERL's interventions (default
    config, the shipped demo), and the demo's actions replayed open loop (then holding)."""
    demo = benchmark.load_demo(task)
    env = benchmark.make_env(task)
    steps = env.unwrapped.max_episode_steps
    policies = {True: demo_policy(task, demo),
                False: lambda t, obs: demo.actions[t] if t < len(demo) else ZERO}
    counts = []
    try:
        for intervene in (True, False):
            ok = 0
            for i in range(episodes):
                run = (InterventionWrapper(env, AutoIntervention(demo, InterventionConfig()))
                       if intervene else env)
                obs, info = run.reset(seed=seed + i)
                for t in range(steps):
                    obs, _, terminated, truncated, info = run.step(policies[intervene](t, obs))
                    if terminated or truncated:
                        break
                ok += bool(info["success"])
            counts.append(ok)
    finally:
        env.close()
    return counts[0], counts[1]


# (with interventions, open loop) successes of 20, measured with run_episodes at code 629b35d on
# the 2-CPU AMD EPYC family 25 (AVX2), 2026-12-23. The bounds allow 2 episodes either way for
# another CPU's kernels; the ordering is the claim.
MEASURED_SUCCESSES = {
    "plug_insertion": (15, 2),
    "usb_insertion": (15, 0),
    "tape_hanging": (20, 17),
    "hanger_hanging": (18, 3),
    "spoon_hanging": (20, 10),
    "drawer_opening": (20, 16),
}


def test_every_task_has_measured_successes():
    assert set(MEASURED_SUCCESSES) == set(benchmark.TASKS)


@pytest.mark.slow
@pytest.mark.parametrize("task", benchmark.TASKS)
def test_interventions_solve_the_imperfect_cell_that_open_loop_replay_does_not(task):
    """The driven policy is the demo's actions then the operator's push, not zeros: with a
    policy of zeros the interventions stop short of success on every task by design — the
    recovery replays the demo only up to ``rp1`` (engaged, not finished) and the window never
    moves when the demo's end is within ``th2`` (measured on the plug, in the legacy cell from
    the demo's own seed: one recovery after another to 4 mm deep, 0 of 4 episodes)."""
    with_interventions, open_loop = run_episodes(task)
    print(f"{task}: interventions {with_interventions}/20, open loop {open_loop}/20")
    measured_with, measured_open = MEASURED_SUCCESSES[task]
    assert with_interventions > open_loop
    assert with_interventions >= measured_with - 2
    assert open_loop <= measured_open + 2
