"""The clutter around each task's target (paper §3.2, obstacles around the path): built from its
CoACD parts, counted from PhysX's contacts, left untouched by the shipped demonstrations, in the
scene description the OMPL planner avoids. Real SAPIEN, CoACD parts and OMPL; about a minute on
2 CPUs.
"""

from __future__ import annotations

import numpy as np
import pytest
from independent_world import IndependentWorld

import benchmark
from autoserl.planning.collision import CollisionWorld
from autoserl.scene import SceneDescription
from benchmark.assets import TASK_CLUTTER, load_asset
from benchmark.tasks import task_class

# The cell the shipped demos were recorded in (they replay bit for bit there); the ideal cell
# without reset error ("off") starts the open-loop insertion demos 2 mm from where they were
# recorded, and they jam with or without clutter.
DEMO_CELL = "legacy"
PUSH_Y = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0], np.float32)  # 1 cm a step along +y
DOWN = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0], np.float32)


def _push_sideways(clutter: bool) -> list[dict]:
    """The plug 2 cm above its seat, then pushed along +y out of the demo's corridor: the
    fingers reach the outlet box's rim (inner face 47 mm out) before the safety box stops them
    (53 mm out)."""
    env = benchmark.make_env("plug_insertion", imperfections="off", clutter=clutter)
    try:
        start = env.unwrapped.inserted_pose.copy()
        start[2] += 0.02
        _, info = env.reset(seed=0, options={"start_pose": start})
        assert not info["clutter_contact"] and info["clutter_contacts"] == 0
        return [env.step(PUSH_Y)[-1] for _ in range(8)]
    finally:
        env.close()


def test_straying_into_the_clutter_is_detected_and_counted():
    infos = _push_sideways(clutter=True)
    touching = [i["clutter_contact"] for i in infos]
    assert not touching[0] and touching[-1], touching  # free at first, then on the rim
    # the count is the number of steps that ended touching the clutter
    assert [i["clutter_contacts"] for i in infos] == list(np.cumsum(touching))
    assert infos[-1]["clutter_contacts"] >= 3
    assert infos[-1]["contact_force"] > 1.0  # the rim pushes back: the wrench feels it
    # the same actions without clutter touch nothing
    free = _push_sideways(clutter=False)
    assert not any(i["clutter_contact"] for i in free) and free[-1]["clutter_contacts"] == 0
    assert free[-1]["contact_force"] < 0.5


@pytest.mark.parametrize("task", benchmark.TASKS)
def test_the_shipped_demo_succeeds_without_touching_the_clutter(task):
    demo = benchmark.load_demo(task)
    env = benchmark.make_env(task, imperfections=DEMO_CELL, deterministic_resets=True)
    try:
        assert env.unwrapped.clutter and env.unwrapped.task.clutter_actor is not None
        obs, info = env.reset(seed=demo.metadata["seed"])
        poses, infos = [obs["state"]["tcp_pose"]], [info]
        for action in demo.actions:
            obs, _, terminated, truncated, info = env.step(action)
            poses.append(obs["state"]["tcp_pose"])
            infos.append(info)
            if terminated or truncated:
                break
    finally:
        env.close()
    assert info["success"] and len(infos) == len(demo) + 1
    assert not any(i["clutter_contact"] for i in infos) and info["clutter_contacts"] == 0
    # the clutter changes nothing the demo touches: it replays the recording bit for bit
    np.testing.assert_allclose(np.asarray(poses[:len(demo)]), demo.tcp_poses, atol=1e-12)


@pytest.mark.parametrize("task", benchmark.TASKS)
def test_the_scene_description_holds_the_clutter(task):
    cls = task_class(task)
    clutter = load_asset(TASK_CLUTTER[task])
    with_clutter = benchmark.scene_description(task)
    without = benchmark.scene_description(task, clutter=False)
    names = [f.name for f in with_clutter.fixtures]
    assert names == [f.name for f in without.fixtures] + [clutter.name]
    body = with_clutter.fixtures[-1]
    np.testing.assert_allclose(body.pose, cls.fixture_pose())
    assert len(body.convex_parts()) == len(clutter.parts) > 4  # the CoACD parts
    assert clutter.manifest["decomposition"]["method"] == "coacd"


def _clutter_scene(task: str) -> SceneDescription:
    scene = benchmark.scene_description(task)
    return SceneDescription([scene.fixtures[-1]], held_object=scene.held_object,
                            end_effector=scene.end_effector)


def _clutter_world(task: str) -> CollisionWorld:
    return CollisionWorld(_clutter_scene(task), margin=0.0)


def _dense(start: np.ndarray, poses: np.ndarray, step: float = 0.0005) -> list[np.ndarray]:
    out, prev = [], start
    for pose in poses:
        n = max(1, int(np.ceil(np.linalg.norm(pose[:3] - prev[:3]) / step)))
        for k in range(1, n + 1):
            q = pose.copy()
            q[:3] = prev[:3] + (pose[:3] - prev[:3]) * k / n
            out.append(q)
        prev = pose
    return out


# A start beside the demo's corridor, near the clutter but clear of it (TCP offset from the
# goal, m), and a goal inside the clutter deeper than the planner's contact tolerance.
BESIDE = {"plug_insertion": (0.02, 0.012, 0.02), "tape_hanging": (-0.056, 0.025, 0.017)}
INSIDE = {"plug_insertion": (-0.028, -0.028, -0.008), "tape_hanging": (-0.016, 0.038, -0.015)}


@pytest.mark.parametrize("task", sorted(BESIDE))
def test_the_planner_keeps_off_the_clutter_and_refuses_a_goal_inside_it(task):
    demo = benchmark.load_demo(task)
    env = benchmark.make_env(task, imperfections="off")
    world = _clutter_world(task)
    try:
        goal = demo.tcp_poses[demo.rp0]
        start = env.unwrapped.inserted_pose.copy()
        start[:3] += BESIDE[task]
        assert 0.003 < world.distance(start, 0.05) < 0.03  # beside the clutter, not in it
        with benchmark.make_planner(task, env) as planner:
            result = planner.plan(start, goal)
            assert result.ok, result.reason
            path = _dense(start, result.poses)
            clearance = min(world.distance(p, 0.05) for p in path)
            assert clearance > 0.0  # the whole path, densely, stays off the clutter
            check = IndependentWorld(_clutter_scene(task))  # ... also measured another way
            try:
                assert min(check.distance(p) for p in path) > 0.0
            finally:
                check.close()
            inside = env.unwrapped.inserted_pose.copy()
            inside[:3] += INSIDE[task]
            assert world.distance(inside, 0.05) < -planner.contact_tolerance
            refused = planner.plan(start, inside)
        assert not refused.ok and "obstacle" in refused.reason
    finally:
        world.close()
        env.close()


def test_evaluation_and_the_trainer_report_clutter_contacts():
    from autoserl.evaluation import evaluate
    from autoserl.trainer import EPISODE_FIELDS, EVAL_FIELDS

    env = benchmark.make_env("plug_insertion", imperfections="off", max_episode_steps=28)
    low = env.unwrapped.inserted_pose[2] + 0.02

    def down_then_sideways(obs):  # down to 2 cm above the seat, then out along +y
        return PUSH_Y if obs["state"]["tcp_pose"][2] < low else DOWN

    try:
        result = evaluate(down_then_sideways, env, episodes=1)
    finally:
        env.close()
    assert result.clutter_contacts[0] >= 3 and result.mean_clutter_contacts >= 3
    # the trainer's CSVs keep their columns and order, the clutter count appended
    assert EPISODE_FIELDS[-2:] == ["wall_time", "clutter_contacts"]
    assert EVAL_FIELDS[6:8] == ["wall_time", "mean_clutter_contacts"]
