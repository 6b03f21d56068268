"""The Franka insertion tasks (plug, USB) on ManiSkill/SAPIEN, CPU physics: the env contract, the
shipped demos, the safety box, the jams and the core's recovery from them, no-Vulkan state mode,
image mode, positional variation, and that a held object never ends up inside a fixture.

About a minute and a half on 2 CPUs; the speed check is behind ``-m slow``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import benchmark
from autoserl.intervention import AutoIntervention, InterventionConfig, InterventionWrapper
from autoserl.pose import rotation_distance, translation_distance
from benchmark.demos.record import replay_demo
from benchmark.recovery_planning import make_planner

TASKS = ("plug_insertion", "usb_insertion")
PENETRATION_LIMIT = 0.001  # m: PhysX contact slop is ~0.1 mm; 1 mm would be a hole in the wall
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class Watch:
    """Runs an env and checks at every step that the held object stays out of the fixture: no
    deep interpenetration, never deeper than fully seated, the tips never past the fixture."""

    def __init__(self, env):
        self.env = env
        task = env.unwrapped.task
        self.full_depth = task.full_depth
        self.max_penetration = 0.0
        self.max_depth = -np.inf

    def check(self, info: dict) -> None:
        self.max_penetration = max(self.max_penetration, info["penetration"])
        self.max_depth = max(self.max_depth, info["insertion_depth"])
        assert info["penetration"] < PENETRATION_LIMIT, info
        assert info["insertion_depth"] <= self.full_depth + 0.0005, info
        if info["insertion_depth"] > 0.0005:  # past the face: only inside the opening
            assert info["lateral_offset"] < 0.0015, info

    def run(self, policy, steps: int = 300, **reset_kwargs):
        obs, info = self.env.reset(**reset_kwargs)
        self.check(info)
        infos = []
        for t in range(steps):
            obs, reward, terminated, truncated, info = self.env.step(policy(t, obs))
            self.check(info)
            infos.append(info)
            if terminated or truncated:
                return t + 1, reward, terminated, truncated, infos
        return steps, reward, terminated, truncated, infos


@pytest.fixture(scope="module", params=TASKS)
def task(request):
    return request.param


@pytest.fixture(scope="module")
def env(task):
    # the cell the demos were recorded in: their stuck cases and exact replays are its own
    e = benchmark.make_env(task, deterministic_resets=True, imperfections="legacy")
    yield e
    e.close()


@pytest.fixture(scope="module")
def demo(task):
    return benchmark.load_demo(task)


# --- names and contract ------------------------------------------------------------------------


def test_unknown_task_lists_valid_names():
    with pytest.raises(ValueError, match="plug_insertion.*usb_insertion"):
        benchmark.make_env("peg_insertion")
    with pytest.raises(ValueError, match="valid tasks"):
        benchmark.load_demo("nope")
    assert set(TASKS) <= set(benchmark.TASKS)


def test_an_unknown_env_option_is_named_with_the_valid_ones():
    with pytest.raises(ValueError) as err:
        benchmark.make_env("usb_insertion", clutter=False, clutterr=False, noisy=True)
    message = str(err.value)
    assert message.startswith("make_env('usb_insertion'): unknown options 'clutterr', 'noisy'; "
                              "valid options: clutter, deterministic_resets, enable_pcm, "
                              "image_size, ")
    # the parameters make_env fills itself are not offered as options
    assert "task_cls" not in message and "obs_mode" not in message


def test_a_bad_episode_length_is_named():
    for bad in (0, None, 2.5):
        with pytest.raises(ValueError, match=f"max_episode_steps must be an integer >= 1, got "
                                             f"{bad!r}"):
            benchmark.make_env("usb_insertion", max_episode_steps=bad)


def test_observation_and_info_contract(env):
    obs, info = env.reset(seed=0)
    state = obs["state"]
    assert set(state) == {"tcp_pose", "tcp_vel", "tcp_wrench", "gripper"}
    assert [state[k].shape for k in ("tcp_pose", "tcp_vel", "tcp_wrench", "gripper")] == [
        (7,), (6,), (6,), (1,)]
    assert abs(np.linalg.norm(state["tcp_pose"][3:]) - 1.0) < 1e-9
    assert env.observation_space.contains(obs)
    assert env.action_space.shape == (6,) and env.action_space.dtype == np.float32
    # the reset pose varies by the arm's repeatability around the nominal 15 cm above the goal
    start = info["start_pose"]
    assert np.all(np.abs(start[:3] - env.reset_pose[:3]) <= 0.002 + 1e-6)
    assert float(rotation_distance(start, env.reset_pose)) <= np.deg2rad(0.5) + 1e-6
    assert abs(translation_distance(env.reset_pose, env.inserted_pose) - 0.15) < 1e-9
    assert info["success"] is False and info["insertion_depth"] < -0.13
    obs, reward, terminated, truncated, info = env.step(np.zeros(6, np.float32))
    for key in ("success", "insertion_depth", "lateral_offset", "contact_force", "penetration",
                "target", "target_clipped", "elapsed_steps"):
        assert key in info
    assert reward == 0.0 and not terminated and not truncated
    with pytest.raises(ValueError):
        env.step(np.zeros(5))
    # the gripper holds the object: closed to its body width
    assert 0.0 < state["gripper"][0] < 0.3


def test_insertion_state_matches_the_asset_library(env):
    env.reset(seed=1)
    for _ in range(3):
        env.step(np.array([0.3, -0.2, -1.0, 0.1, 0.0, -0.1], np.float32))
    fast = env.unwrapped.task.insertion_state()
    ref = env.unwrapped.task.insertion_state_reference()
    assert np.allclose(fast, ref, atol=1e-9)


def test_scene_description_matches_the_simulated_scene(task, env):
    from autoserl.scene import SceneDescription

    desc = benchmark.scene_description(task)
    assert isinstance(desc, SceneDescription)
    json.dumps(desc.to_dict())
    socket = desc.fixtures[0]
    assert len(socket.convex_parts()) >= 4 and desc.held_object.convex_parts()
    np.testing.assert_allclose(socket.pose, env.unwrapped.task.fixture_pose())
    # the held object's grasp is the one the arm holds it with
    env.reset(seed=0)
    from autoserl.pose import compose

    held = compose(env.tcp_pose, desc.held_object.pose)
    np.testing.assert_allclose(held[:3], env.unwrapped.task.held_pose()[:3], atol=1e-5)
    assert desc.metadata["success"]["full_depth"] > 0


# --- demos ---------------------------------------------------------------------------------------


def test_demo_replays_to_success_deterministically(task, demo):
    assert demo.observations is not None and demo.rewards is not None
    assert len(demo.observations["state"]["tcp_pose"]) == len(demo) + 1
    assert 0 <= demo.rp0 < demo.rp1 < len(demo)
    first = replay_demo(task, demo, imperfections="legacy")  # a fresh env, the demo's seed
    second = replay_demo(task, demo, imperfections="legacy")
    assert first.success and second.success
    assert first.steps == second.steps == len(demo)
    np.testing.assert_array_equal(first.true_poses, second.true_poses)
    # ... and it reproduces the recording exactly (observation noise included)
    np.testing.assert_allclose(first.tcp_poses[: len(demo)], demo.tcp_poses, atol=1e-12)
    assert first.penetration.max() < PENETRATION_LIMIT


def _open_loop_end(env, demo, seed: int, steps: int | None = None) -> np.ndarray:
    env.reset(seed=seed)
    for action in demo.actions[:steps]:
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    return np.concatenate([obs["state"]["tcp_pose"], obs["state"]["tcp_wrench"]])


def test_an_evaluation_episode_depends_only_on_its_seed(task, demo):
    """``make_eval_env``: the same seed and actions give the same episode whatever ran before
    it, in this env or in another of the same process. (With ``make_env`` the second replay
    below ends up to 0.47 apart in its readings: PhysX's contact bookkeeping of the first
    episode carries over, and a closed-loop policy's outcomes in contact then differ.)"""
    evaluation = benchmark.make_eval_env(task)
    other = None
    try:
        first = _open_loop_end(evaluation, demo, seed=111)
        other = benchmark.make_env(task)
        np.testing.assert_array_equal(_open_loop_end(evaluation, demo, seed=111), first)
        _open_loop_end(other, demo, seed=9, steps=40)
        np.testing.assert_array_equal(_open_loop_end(evaluation, demo, seed=111), first)
    finally:
        evaluation.close()
        if other is not None:
            other.close()


def test_runs_evaluate_on_an_env_that_rebuilds_its_scene_at_every_reset(tmp_path):
    from autoserl import tasks
    from autoserl.commands.train import build_trainer, make_run_config
    from benchmark.kinematic import KinematicInsertionEnv

    # a provider without make_eval_env evaluates on make_env's env
    assert isinstance(tasks.make_eval_env("kinematic_insertion"), KinematicInsertionEnv)
    config = make_run_config("plug_insertion", "serl", sac={"compile": False})
    trainer = build_trainer(config, tmp_path, progress=False)
    try:
        assert trainer.eval_env.deterministic_resets  # evaluations repeat from a checkpoint
        assert not trainer.env.deterministic_resets  # training keeps the fast reset
    finally:
        trainer.env.close()
        trainer.eval_env.close()


def test_a_run_keeps_the_physics_its_config_records_and_an_older_config_its_tasks_of_then(
        tmp_path):
    """USB insertion ran with persistent contact manifolds until 4c602b7: a run config records
    the physics it resolved, so a run's env keeps them whatever the task's default becomes, and
    a config from before the record (every published USB run) builds the cell it trained in."""
    from autoserl import tasks
    from autoserl.commands.train import build_trainer, make_run_config
    from autoserl.plots import run_settings

    config = make_run_config("usb_insertion", "serl", sac={"compile": False})
    assert config["physics"] == {"enable_pcm": False}
    assert make_run_config("usb_insertion", env_options={"enable_pcm": True})["physics"] == {
        "enable_pcm": True}
    assert make_run_config("plug_insertion")["physics"] == {"enable_pcm": True}
    assert make_run_config("kinematic_insertion")["physics"] == {}  # a provider without physics
    older = {key: value for key, value in config.items() if key != "physics"}
    recorded_on = {**config, "physics": {"enable_pcm": True}}
    assert tasks.run_physics(older) == {"enable_pcm": True}
    assert tasks.run_physics({**older, "task": "plug_insertion"}) == {"enable_pcm": True}
    assert tasks.run_physics({**config, "robot": {"task": "usb_insertion"}}) == {}
    # a robot run records none, and one from before the record reads the same
    robot = make_run_config("usb_insertion", robot={"task": "usb_insertion"})
    assert robot["physics"] is None
    robot_older = {key: value for key, value in robot.items() if key != "physics"}
    assert run_settings(robot)["physics"] is None and run_settings(robot_older)["physics"] is None
    assert run_settings(older)["physics.enable_pcm"] is True
    for name, run, pcm in [("now", config, False), ("older", older, True),
                           ("recorded_on", recorded_on, True)]:
        trainer = build_trainer(run, tmp_path / name, progress=False)
        try:
            assert trainer.env.unwrapped.task.enable_pcm is pcm
            assert trainer.eval_env.unwrapped.task.enable_pcm is pcm
        finally:
            trainer.env.close()
            trainer.eval_env.close()


def test_recover_points_bracket_the_engagement(demo):
    depth = np.asarray(demo.metadata["insertion_depth"])
    force = np.asarray(demo.metadata["contact_force"])
    assert depth[demo.rp0] <= -0.03 and force[demo.rp0] < 1.0  # safe: 3 cm up, no contact
    assert depth[demo.rp1] >= 0.003  # engaged: the inserts are 3 mm into the openings
    assert np.all(depth[demo.rp1:] >= 0.003)
    assert np.all(depth[: demo.rp0 + 1] < 0)


def test_zero_and_random_actions_do_not_succeed(env):
    watch = Watch(env)
    steps, _, terminated, truncated, infos = watch.run(lambda t, o: np.zeros(6), seed=3)
    assert steps == 300 and truncated and not terminated
    assert not any(i["success"] for i in infos)
    rng = np.random.default_rng(0)
    steps, _, terminated, truncated, infos = watch.run(
        lambda t, o: rng.uniform(-1, 1, 6).astype(np.float32), seed=4)
    assert steps == 300 and truncated and not terminated
    assert not any(i["success"] for i in infos)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(6))


def test_safety_box_clips_every_target(env):
    box = env.safety_box
    env.reset(seed=5)
    for _ in range(3):  # holding still inside the box clips nothing (q and -q are one pose)
        info = env.step(np.zeros(6, np.float32))[4]
        assert not info["target_clipped"] and not info["position_clipped"]
    turned = [env.step(np.array([0, 0, 0, 1.0, 0, 0], np.float32))[4] for _ in range(3)]
    # 0.06 rad a step passes the ±0.01 rad range at once: the turn is clipped, not the position
    assert all(i["target_clipped"] and not i["position_clipped"] for i in turned)
    pushes = [np.array([1, 1, 1, 0, 0, 0.0]), np.array([-1, -1, 0, 1, -1, 1.0])]
    for action in pushes:
        clipped = 0
        for _ in range(12):
            obs, _, _, _, info = env.step(action.astype(np.float32))
            assert box.contains(info["target"], tol=1e-9)
            clipped += info["position_clipped"]
        assert clipped > 0
        rel_t, rel_r = box.relative(env.tcp_pose)
        assert np.all(rel_t <= box.translation_high + 0.002)
        assert np.all(rel_t >= box.translation_low - 0.002)
        assert np.all(np.abs(rel_r) <= box.rotation_high + 0.005)
    # the clip is the shared one: commanding far below the socket stops 1 cm under the goal
    assert box.translation_low[2] == pytest.approx(-0.16)


def test_an_object_pressed_into_the_clutter_does_not_throw_the_arm():
    """A SERL policy's episode (plug, default cell, its reset seed and its 117 actions) in which
    the plug, a millimetre into a finger while the hand met the outlet plate, was pushed out at
    PhysX's unbounded depenetration speed: 358 N, a 3.5 cm jump and a 1.37 rad twist in one
    step, then 7 cm beyond the safety box. With the robot's links capped at
    ``HoldingTask.max_depenetration_velocity`` the arm stays as the impedance holds it."""
    data = np.load(Path(__file__).parent / "data" / "plug_clutter_blowup_actions.npz")
    env = benchmark.make_env("plug_insertion")
    try:
        obs, _ = env.reset(seed=int(data["reset_seed"]))
        start = obs["state"]["tcp_pose"]
        box = env.safety_box
        for action in data["actions"]:
            obs, *_ = env.step(action)
            pose = obs["state"]["tcp_pose"]
            assert rotation_distance(pose, start) < 0.1
            rel_t, _ = box.relative(pose)
            assert np.all(rel_t <= box.translation_high + 0.01)
            assert np.all(rel_t >= box.translation_low - 0.01)
    finally:
        env.close()


@pytest.mark.parametrize("enable_pcm", [True, False])
def test_a_phantom_contact_locks_the_usb_plug_only_with_persistent_contact_manifolds(enable_pcm):
    """An evaluation episode of a USB policy (hub on; its reset seed and first 192 actions)
    that leaves the shell's tip resting across the opening's edge, 4 mm off the axis. With
    PhysX's persistent contact manifolds a phantom contact 11.7 mm deep appears there (the
    shell is in 0.2 mm), its push balanced by another contact's, and it holds the plug for
    good: pulled straight up at full action for three steps it moves 0.01 mm. Without them the
    deepest penetration is 0.06 mm and the same pull lifts it 2 cm: the task's default."""
    from benchmark.tasks import task_class

    assert task_class("usb_insertion").enable_pcm is False
    data = np.load(Path(__file__).parent / "data" / "usb_phantom_lock_actions.npz")
    env = benchmark.make_eval_env("usb_insertion", enable_pcm=enable_pcm)
    try:
        env.reset(seed=int(data["reset_seed"]))
        deepest = 0.0
        for action in data["actions"]:
            *_, info = env.step(action)
            deepest = max(deepest, info["penetration"])
        task = env.unwrapped.task
        before = task.tcp_pose()[2]
        for _ in range(3):
            env.step(np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0], np.float32))
        lifted = task.tcp_pose()[2] - before
    finally:
        env.close()
    if enable_pcm:
        assert deepest > 0.01 and lifted < 0.001
    else:
        assert deepest < 0.001 and lifted > 0.015


def test_fully_inserted_object_overlaps_no_convex_part(task):
    env = benchmark.make_env(task, noise=False, imperfections="legacy")  # the nominal grasp
    try:
        obs, info = env.reset(options={"start_pose": env.inserted_pose})
        assert info["success"] and info["penetration"] < 0.0005
        obs, _, terminated, _, info = env.step(np.zeros(6, np.float32))
        assert terminated
        assert info["penetration"] < 0.0005
        assert abs(info["insertion_depth"] - env.unwrapped.task.full_depth) < 0.0005
        assert info["success"]
    finally:
        env.close()


# --- stuck cases and the core's recovery (paper Fig. 7) -----------------------------------------


def _demo_then_push(demo):
    push = np.array([0, 0, -0.3, 0, 0, 0], np.float32)
    return lambda t, obs: demo.actions[t] if t < len(demo) else push


@pytest.mark.parametrize("offset", [(0.002, 0.0, 0.0), (0.0, -0.003, 0.0)])
def test_offset_plug_jams_and_recovery_frees_it(task, env, demo, offset):
    seed = demo.metadata["seed"]
    policy = _demo_then_push(demo)
    # Open loop from a start a few mm off: the object jams on the entry face and stays there.
    watch = Watch(env)
    steps, _, _, truncated, infos = watch.run(policy, steps=200, seed=seed,
                                              options={"start_offset": offset})
    assert not any(i["success"] for i in infos)
    assert abs(infos[-1]["insertion_depth"]) < 0.0005  # resting on the face
    assert infos[-1]["contact_force"] > 2.0
    wrench = env.unwrapped.task.wrench  # the face pushes the pressing arm back up
    assert wrench[2] > 2.0 and abs(wrench[2]) > 3 * np.linalg.norm(wrench[:2])
    # The same policy with the core's interventions: stagnation -> recovery -> success.
    with make_planner(task, env) as planner:  # the OMPL planner, as the trainer uses it
        controller = AutoIntervention(demo, InterventionConfig(), planner=planner)
        wrapped = InterventionWrapper(env, controller)
        watch = Watch(wrapped)
        steps, reward, terminated, _, infos = watch.run(policy, seed=seed,
                                                        options={"start_offset": offset})
    events = [i["intervention_event"] for i in infos]
    assert "stagnation" in events
    assert terminated and reward == 1.0 and infos[-1]["success"]
    assert infos[-1]["episode_interventions"]["recoveries"] >= 1


@pytest.mark.parametrize("offset", [(-0.003, 0.0, 0.0), (0.0025, 0.0025, 0.0)])
def test_recovery_on_the_straight_path_frees_the_jam_too(task, env, demo, offset):
    seed = demo.metadata["seed"]
    policy = _demo_then_push(demo)
    controller = AutoIntervention(demo, InterventionConfig())  # planner=None: straight path
    watch = Watch(InterventionWrapper(env, controller))
    steps, reward, terminated, _, infos = watch.run(policy, seed=seed,
                                                    options={"start_offset": offset})
    events = [i["intervention_event"] for i in infos]
    assert "stagnation" in events
    assert terminated and reward == 1.0 and infos[-1]["success"]
    assert infos[-1]["episode_interventions"]["recoveries"] >= 1


def test_demo_from_the_demo_start_needs_no_intervention(task, env, demo):
    controller = AutoIntervention(demo, InterventionConfig())
    wrapped = InterventionWrapper(env, controller)
    steps, reward, terminated, _, infos = Watch(wrapped).run(
        _demo_then_push(demo), seed=demo.metadata["seed"])
    assert terminated and reward == 1.0
    assert infos[-1]["episode_interventions"]["total"] == 0


# --- positional variation (paper §4.3) -----------------------------------------------------------


def test_positional_variation_prepends_a_connector(task, demo):
    env = benchmark.make_env(task, positional_variation=True, seed=11)
    try:
        controller = AutoIntervention(demo, InterventionConfig(keep_active=True))
        wrapped = InterventionWrapper(env, controller)
        offsets = []
        for _ in range(4):
            obs, info = wrapped.reset()
            prefix = info["reference_prefix"]
            start = info["start_pose"]
            offsets.append(start[:2] - env.reset_pose[:2])
            assert prefix.ndim == 2 and prefix.shape[1] == 7
            np.testing.assert_allclose(prefix[0], start, atol=1e-12)
            steps = np.linalg.norm(np.diff(np.vstack([prefix, demo.tcp_poses[:1]])[:, :3],
                                           axis=0), axis=1)
            assert np.all(steps <= demo.action_scale[0] + 1e-9)
            assert controller.reference.offset == len(prefix)
            assert controller.reference.rp0 == demo.rp0 + len(prefix)
            wrapped.step(np.zeros(6, np.float32))
        offsets = np.asarray(offsets)
        assert np.all(np.abs(offsets) <= 0.03 + 1e-9)
        assert np.abs(offsets).max() > 0.005  # it does vary by centimetres
    finally:
        env.close()


# --- rendering -----------------------------------------------------------------------------------


def test_state_mode_runs_with_no_vulkan_driver_and_image_mode_says_how_to_get_one():
    code = textwrap.dedent("""
        import numpy as np, benchmark
        env = benchmark.make_env("plug_insertion", seed=0)
        obs, info = env.reset()
        for _ in range(3):
            obs, r, term, trunc, info = env.step(np.array([0, 0, -1, 0, 0, 0], np.float32))
        assert obs["state"]["tcp_pose"].shape == (7,)
        try:
            benchmark.make_env("plug_insertion", obs_mode="image")
        except RuntimeError as exc:
            assert "scripts/setup.sh" in str(exc) and "mesa-vulkan-drivers" in str(exc), exc
            print("IMAGE-ERROR-OK")
        else:
            raise SystemExit("image mode did not fail without a render device")
        print("STATE-OK")
    """)
    env = dict(os.environ, VK_ICD_FILENAMES="/nonexistent", VK_DRIVER_FILES="/nonexistent",
               VK_ADD_DRIVER_FILES="")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True,
                         text=True, timeout=240)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-4000:]
    assert "STATE-OK" in out.stdout and "IMAGE-ERROR-OK" in out.stdout


def test_image_mode_gives_two_wrist_images():
    env = benchmark.make_env("plug_insertion", obs_mode="image", seed=0)
    try:
        obs, _ = env.reset()
        for _ in range(2):
            obs, *_ = env.step(np.array([0, 0, -1, 0, 0, 0], np.float32))
        assert set(obs["images"]) == {"wrist_1", "wrist_2"}
        for img in obs["images"].values():
            assert img.shape == (128, 128, 3) and img.dtype == np.uint8
            assert img.std() > 5  # not a blank frame
        assert env.observation_space.contains(obs)
    finally:
        env.close()


# --- speed ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["plug_insertion", "drawer_opening"])  # one per robot
def test_speed_command_reports_state_mode(name):
    from benchmark.cli import main

    assert main(["speed", name, "--modes", "state", "--steps", "30"]) == 0


@pytest.mark.slow
@pytest.mark.parametrize("name", benchmark.TASKS)  # all six, both robots
def test_state_mode_reaches_100_steps_per_second(name):
    import torch

    from benchmark.commands.speed import measure

    torch.set_num_threads(1)
    best = max(measure(name, "state", 600)["steps_per_s"] for _ in range(2))
    assert best >= 100.0, f"{name}: {best:.0f} steps/s"


def test_reset_and_step_times_are_reasonable(env):
    t = time.perf_counter()
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.zeros(6, np.float32))
    assert time.perf_counter() - t < 10.0
