"""Recovery planning on the simulated insertion tasks (issue: planner, acceptance per task)."""

import pytest
from independent_world import IndependentWorld

import benchmark
from autoserl.intervention import InterventionConfig
from autoserl.pose import translation_distance
from benchmark.recovery_planning import drive, jam, make_planner

TH1 = InterventionConfig().th1


@pytest.mark.parametrize("task", ["plug_insertion", "usb_insertion"])
def test_recovery_from_a_jam_plans_a_valid_path_and_the_sim_arrives_at_rp0(task):
    demo = benchmark.load_demo(task)
    env = benchmark.make_env(task, seed=demo.metadata["seed"], deterministic_resets=True,
                             noise=False)
    try:
        stuck = jam(env, demo, offset=(0.0025, -0.001, 0.0))
        assert stuck.contact_force > 1.0  # really pressing on the face
        goal = demo.tcp_poses[demo.rp0]
        with make_planner(task, env) as planner:
            result = planner.plan(stuck.pose, goal)
        assert result.ok, result.reason
        box = env.unwrapped.safety_box
        assert all(box.contains(p, tol=1e-6) for p in result.poses)
        # after the escape from the face the path, densely, keeps off the fixtures, measured in
        # a world built another way than the planner's (the task's nominal grasp: the real
        # check is the PhysX drive below)
        check = IndependentWorld(benchmark.scene_description(task))
        try:
            assert check.dense(result.poses[1], result.poses[2:]).min() > 0.0
        finally:
            check.close()
        infos = drive(env, result.poses, demo.action_scale)
        assert infos[-1]["move"] == "reached"
        assert translation_distance(env.unwrapped.tcp_pose, goal) < TH1
        # the plug lifted off the face on the first step and touched nothing after that
        assert all(i["contact_force"] < 0.5 for i in infos[1:]), [i["contact_force"] for i in infos]
        assert all(i["penetration"] < 0.0005 for i in infos)
    finally:
        env.close()
