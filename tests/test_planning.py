"""The OMPL planner, its PyBullet collision world and the scene description — real OMPL and real
PyBullet, no mocks.

Every path the planner returns is re-checked here in an independent PyBullet world built another
way (``independent_world.py``), densely along each step.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from independent_world import IndependentWorld

from autoserl.demo import Demonstration
from autoserl.intervention import AutoIntervention, InterventionConfig
from autoserl.planning.base import PlanResult, StraightLinePlanner
from autoserl.planning.collision import CollisionWorld
from autoserl.planning.ompl_planner import OMPLPlanner
from autoserl.pose import (
    SafetyBox,
    action_between,
    apply_action,
    quat_from_rotvec,
    quat_multiply,
    rotation_distance,
    slerp_path,
    translation_distance,
)
from autoserl.scene import ConvexBody, SceneDescription, SceneError, box_part
from benchmark.speed_planner import (
    DOWN,
    franka_box,
    plug_tool,
    recovery_queries,
    socket_scene,
    tcp_above_face,
)

SCALE = (0.01, 0.06)


# --- scenes ------------------------------------------------------------------------------------


def plate_scene() -> SceneDescription:
    """A solid 40×40×12 mm plate, top face at z = 0, and the plug in the gripper."""
    plate = ConvexBody("plate", parts=[box_part((0.04, 0.04, 0.012), (0.0, 0.0, -0.006))])
    plug, gripper = plug_tool()
    return SceneDescription([plate], held_object=plug, end_effector=gripper)


BESIDE = tcp_above_face(-0.006, (-0.031, 0.0))  # prong tips 6 mm below the face, beside the plate
FAR_SIDE = tcp_above_face(-0.006, (0.031, 0.0))


@pytest.fixture(scope="module")
def plate():
    scene = plate_scene()
    box = franka_box(0.04)
    planner = OMPLPlanner(scene, box, SCALE)
    check = IndependentWorld(scene)
    yield scene, box, planner, check
    planner.close()
    check.close()


@pytest.fixture(scope="module")
def socket():
    scene = socket_scene()
    planner = OMPLPlanner(scene, franka_box(), SCALE)
    check = IndependentWorld(scene)
    yield scene, planner, check
    planner.close()
    check.close()


def assert_steps_within_scale(start: np.ndarray, poses: np.ndarray) -> None:
    seq = np.vstack([start, poses])
    assert np.all(translation_distance(seq[:-1], seq[1:]) <= SCALE[0] + 1e-9)
    assert np.all(rotation_distance(seq[:-1], seq[1:]) <= SCALE[1] + 1e-9)


# --- the acceptance test: a straight line through an obstacle ---------------------------------


def test_straight_line_through_plate_is_invalid_and_planned_path_is_valid(plate):
    scene, box, planner, check = plate
    assert check.distance(BESIDE) > 0 and check.distance(FAR_SIDE) > 0
    straight = StraightLinePlanner(SCALE).plan(BESIDE, FAR_SIDE).poses
    assert min(check.distance(p) for p in straight) < 0, "the straight line must hit the plate"

    result = planner.plan(BESIDE, FAR_SIDE)
    assert result.ok, result.reason
    assert result.extras["method"] == "rrt"
    assert 0 < result.planning_time < planner.time_budget + 0.05
    poses = result.poses
    assert poses.shape[1] == 7 and len(poses) >= 7  # 62 mm in 10 mm steps, and over the plate
    np.testing.assert_allclose(poses[-1], FAR_SIDE, atol=1e-12)
    # Valid at every interpolated state, and between them, checked independently (that world
    # reads ~2 mm short, so >= 0 there is >= ~2 mm of true clearance).
    assert check.dense(BESIDE, poses).min() >= 0.0
    assert all(box.contains(p) for p in poses)
    assert_steps_within_scale(BESIDE, poses)
    assert max(p[2] for p in poses) > BESIDE[2] + 0.006  # it went over the plate


def test_collision_world_distances_are_exact_for_boxes(plate):
    scene, _, planner, _ = plate
    world = planner.world
    # Prong tips 10 mm above the face; the tips are the lowest part of the tool.
    assert world.distance(tcp_above_face(0.010)) == pytest.approx(0.010, abs=2e-5)
    assert world.is_valid(tcp_above_face(0.010))
    assert not world.is_valid(tcp_above_face(0.002))
    assert world.is_valid(tcp_above_face(0.002), margin=0.001)
    assert world.distance(tcp_above_face(-0.004)) == pytest.approx(-0.004, abs=2e-5)
    assert world.distance(tcp_above_face(0.2)) == np.inf
    contacts = world.contacts(tcp_above_face(0.001))
    assert len(contacts) == 2  # one per prong
    for contact in contacts:
        assert contact.fixture == "plate" and contact.distance == pytest.approx(0.001, abs=2e-5)
        np.testing.assert_allclose(contact.normal, [0, 0, 1], atol=1e-6)
    # Several worlds side by side, each with its own client; close() is idempotent.
    other = CollisionWorld(scene)
    assert other._client != world._client
    assert other.distance(tcp_above_face(0.010)) == pytest.approx(0.010, abs=2e-5)
    other.close()
    other.close()
    assert world.distance(tcp_above_face(0.010)) == pytest.approx(0.010, abs=2e-5)


# --- start in contact, goal in contact ----------------------------------------------------------


def test_jammed_start_backs_off_then_keeps_the_margin(socket):
    scene, planner, check = socket
    forced = OMPLPlanner(planner.world, franka_box(), SCALE, direct=False, seed=None)
    for start, goal in recovery_queries(5, seed=3):
        assert not planner.world.is_valid(start), "a jammed plug starts in contact"
        for p in (planner, forced):
            result = p.plan(start, goal)
            assert result.ok, result.reason
            d = check.dense(start, result.poses)
            free = np.flatnonzero(d >= 0.0)
            # Out of contact within the first step, clearance never shrinking before that, and
            # free for good afterwards.
            assert free[0] <= 8 and np.all(np.diff(d[: free[0] + 1]) >= -1e-4)
            assert d[free[0]:].min() >= 0.0
            assert_steps_within_scale(start, result.poses)
            assert all(franka_box().contains(q) for q in result.poses)
            np.testing.assert_allclose(result.poses[-1], goal, atol=1e-12)
        assert result.extras["method"] == "rrt" and result.extras["start_escape"] > 0.001


def test_start_or_goal_inside_an_obstacle_fails_with_a_reason(plate):
    _, _, planner, _ = plate
    inside = tcp_above_face(-0.010)  # prongs 10 mm deep in the solid plate
    above = tcp_above_face(0.03)
    for start, goal, which in ((above, inside, "goal"), (inside, above, "start")):
        result = planner.plan(start, goal)
        assert not result.ok and result.poses is None
        assert which in result.reason and "inside an obstacle" in result.reason
        assert result.extras["method"] == "failed"
        assert result.planning_time < 0.1


def test_goal_in_contact_gets_an_approach_or_fails_when_refused(plate):
    scene, box, planner, check = plate
    touching = tcp_above_face(0.0005)  # prong tips 0.5 mm above the face: inside the margin
    start = tcp_above_face(0.03, (0.01, 0.0))
    result = planner.plan(start, touching)
    assert result.ok, result.reason
    d = check.dense(start, result.poses)
    assert np.all(np.diff(d[-10:]) <= 1e-4)  # the last stretch only approaches the face
    strict = OMPLPlanner(planner.world, box, SCALE, goal_contact=False)
    refused = strict.plan(start, touching)
    assert not refused.ok and "goal is in collision" in refused.reason


# --- failure handling ---------------------------------------------------------------------------


def enclosure_scene() -> tuple[SceneDescription, SafetyBox, np.ndarray, np.ndarray]:
    """A closed box of walls around the goal; the start outside it."""
    inner, wall, c = 0.03, 0.005, np.array([0.0, 0.0, 0.1])
    walls = []
    for axis in range(3):
        for sign in (-1, 1):
            size = np.full(3, 2 * (inner + wall))
            size[axis] = wall
            centre = c.copy()
            centre[axis] += sign * (inner + wall / 2)
            walls.append(box_part(size, centre))
    scene = SceneDescription([ConvexBody("cage", parts=walls)],
                             held_object=ConvexBody("cube", parts=[box_part((0.01,) * 3)]))
    reset = np.concatenate([c, DOWN])
    box = SafetyBox.symmetric_rotation(reset, (-0.1,) * 3, (0.1,) * 3, 0.01)
    return scene, box, np.concatenate([c + [0.08, 0, 0], DOWN]), reset


def test_walled_off_goal_fails_within_the_budget():
    scene, box, start, goal = enclosure_scene()
    planner = OMPLPlanner(scene, box, SCALE, time_budget=0.05)
    result = planner.plan(start, goal)
    assert not result.ok
    assert "no path found" in result.reason and "straight path collides" in result.reason
    assert result.planning_time < 0.05 + 0.05
    planner.close()


def test_straight_fallback_when_the_budget_runs_out_but_the_line_is_free(plate):
    _, box, planner, check = plate
    hurried = OMPLPlanner(planner.world, box, SCALE, time_budget=1e-6, direct=False)
    start, goal = tcp_above_face(0.03, (-0.02, 0.0)), tcp_above_face(0.03, (0.02, 0.0))
    result = hurried.plan(start, goal)
    assert result.ok and result.extras["method"] == "straight-fallback"
    assert check.dense(start, result.poses).min() >= 0.0


def test_bad_queries_never_raise(plate):
    _, box, planner, _ = plate
    outside = box.reset_pose + np.array([0.2, 0, 0, 0, 0, 0, 0])
    cases = [(np.full(7, np.nan), BESIDE, "finite"), (BESIDE, np.zeros(3), "7 finite"),
             (outside, BESIDE, "outside the safety box")]
    for start, goal, words in cases:
        result = planner.plan(start, goal)
        assert not result.ok and words in result.reason


def test_a_start_pushed_out_of_the_box_by_a_jam_is_planned_from_the_box(plate):
    """A compliant arm pressed by a jam ends up outside the box (19 mm / 0.39 rad seen in
    training); the plan starts at the nearest pose inside it, which the clipped commands reach.
    A goal that far out is still a bad query."""
    _, box, planner, _ = plate
    goal = tcp_above_face(0.03, (0.0, 0.0))
    twist = quat_multiply(quat_from_rotvec(np.array([0.35, 0.0, 0.0])), box.reset_pose[3:])
    pushed = np.concatenate([box.clip(goal)[:3], twist])
    pushed[0] = box.reset_pose[0] + box.translation_high[0] + 0.019
    assert not box.contains(pushed)
    result = planner.plan(pushed, goal)
    assert result.ok, result.reason
    assert all(box.contains(p, tol=1e-6) for p in result.poses)
    assert translation_distance(result.poses[0], box.clip(pushed)) < 0.01  # from the box edge
    assert np.allclose(result.poses[-1], goal, atol=1e-6)
    refused = planner.plan(goal, pushed)
    assert not refused.ok and "goal lies outside the safety box" in refused.reason


def test_an_error_inside_the_validity_checker_becomes_a_reason(plate, monkeypatch):
    _, box, planner, _ = plate
    forced = OMPLPlanner(planner.world, box, SCALE, direct=False)
    calls = []

    def broken(*args):
        calls.append(args)
        if len(calls) > 3:  # past the end checks: inside OMPL's solve
            raise RuntimeError("checker broke")
        return True

    monkeypatch.setattr(planner.world, "valid_at", broken)
    result = forced.plan(BESIDE, FAR_SIDE)
    assert not result.ok and "RuntimeError: checker broke" in result.reason
    assert result.extras["stage"] == "error"
    monkeypatch.undo()
    assert forced.plan(BESIDE, FAR_SIDE).ok  # the planner still works afterwards


# --- the intervention controller with this planner ----------------------------------------------


class Recording:
    """Passes plans through and keeps them."""

    def __init__(self, planner):
        self.planner = planner
        self.results: list[PlanResult] = []

    def plan(self, start, goal):
        result = self.planner.plan(start, goal)
        self.results.append(result)
        return result


def far_side_demo(rp0_pose: np.ndarray) -> Demonstration:
    """A short demo starting at ``rp0_pose`` and moving 2 cm along +x; rp0 = 0, rp1 = N - 1."""
    poses = np.vstack([rp0_pose, slerp_path(rp0_pose, rp0_pose + [0.008, 0, 0, 0, 0, 0, 0], 4)])
    actions = [action_between(a, b, SCALE) for a, b in zip(poses[:-1], poses[1:])]
    actions.append(np.zeros(6))
    return Demonstration(poses, np.asarray(actions), (0, len(poses) - 1), SCALE)


def drive(ctl: AutoIntervention, box: SafetyBox, start: np.ndarray, steps: int):
    """A kinematic arm: each action moves the TCP exactly, clipped to the box; the policy is
    still (zero action), so the robot stagnates and the recovery fires."""
    pose, poses, decisions = start.copy(), [], []
    ctl.reset()
    for _ in range(steps):
        d = ctl.step(pose)
        decisions.append(d)
        action = d.action if d.action is not None else np.zeros(6)
        pose = box.clip(apply_action(pose, action, SCALE))
        poses.append(pose)
    return np.asarray(poses), decisions


def test_recovery_follows_the_planned_path_around_the_plate(plate):
    _, box, planner, check = plate
    recording = Recording(planner)
    cfg = InterventionConfig(l_stag=3, window=False)
    ctl = AutoIntervention(far_side_demo(FAR_SIDE), cfg, planner=recording)
    poses, decisions = drive(ctl, box, BESIDE, 30)
    events = [d.event for d in decisions]
    assert "stagnation" in events and "plan-failed" not in events
    result = recording.results[0]  # later recoveries start at the demo, straight
    assert result.extras["method"] == "rrt"
    first = events.index("stagnation")
    replay = events.index("recovery-replay-start")
    moved = poses[first:replay]  # the move to rp0, step by step
    np.testing.assert_allclose(moved, result.poses[: len(moved)], atol=1e-9)
    assert float(translation_distance(moved[-1], FAR_SIDE)) < cfg.th1
    assert check.dense(BESIDE, poses).min() >= 0.0
    assert "recovery-replay" in events


def test_a_failed_plan_skips_the_intervention_without_raising(plate):
    _, box, planner, _ = plate
    inside = tcp_above_face(-0.010)
    ctl = AutoIntervention(far_side_demo(inside), InterventionConfig(l_stag=3, window=False),
                           planner=planner)
    poses, decisions = drive(ctl, box, tcp_above_face(0.03, (0.02, 0.0)), 10)
    assert "plan-failed" in [d.event for d in decisions]
    assert all(d.kind == "none" for d in decisions)
    assert ctl.episode.plan_failures >= 1


def test_planner_none_keeps_the_straight_path(plate):
    ctl = AutoIntervention(far_side_demo(FAR_SIDE), InterventionConfig(l_stag=3, window=False))
    assert isinstance(ctl.planner, StraightLinePlanner)
    poses, decisions = drive(ctl, franka_box(0.04), BESIDE, 12)
    move = poses[[i for i, d in enumerate(decisions) if d.kind == "recovery"]][:5]
    assert len(move) == 5
    np.testing.assert_allclose(move[:, 1:], np.tile(BESIDE[1:], (len(move), 1)), atol=1e-9)
    assert np.all(np.diff(np.abs(move[:, 0] - FAR_SIDE[0])) < 0)  # straight at rp0, along x


# --- determinism ----------------------------------------------------------------------------------


def test_same_seed_same_path_across_processes():
    script = textwrap.dedent("""
        import numpy as np
        from autoserl.planning.ompl_planner import OMPLPlanner
        from benchmark.speed_planner import socket_scene, franka_box, detour_queries
        p = OMPLPlanner(socket_scene(), franka_box(0.04), (0.01, 0.06), seed=7, direct=False)
        for start, goal in detour_queries(2, 5):
            r = p.plan(start, goal)
            print(np.round(r.poses, 9).tolist())
    """)
    runs = [subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                           timeout=60, check=True).stdout for _ in range(2)]
    assert runs[0] == runs[1] and "[[" in runs[0]


# --- the scene description ------------------------------------------------------------------------


def test_scene_json_round_trip(tmp_path):
    import trimesh
    (tmp_path / "meshes").mkdir()
    trimesh.creation.box((10.0, 20.0, 5.0)).export(tmp_path / "meshes" / "block_mm.stl")
    two = trimesh.util.concatenate([trimesh.creation.box((1, 1, 1)),
                                    trimesh.creation.box((1, 1, 1)).apply_translation((3, 0, 0))])
    two.export(tmp_path / "meshes" / "two.obj")
    scene = SceneDescription(
        fixtures=[
            ConvexBody("socket", np.array([0.5, 0, 0.1, 0, 0, 0, 1.0]),
                       parts=[box_part((0.04, 0.04, 0.012))]),
            ConvexBody("block", np.array([0.4, 0.1, 0, 0, 0, np.sin(0.3), np.cos(0.3)]),
                       mesh_files=[tmp_path / "meshes" / "block_mm.stl"], mesh_scale=0.001),
            ConvexBody("pair", mesh_files=[tmp_path / "meshes" / "two.obj"], mesh_scale=0.01),
        ],
        held_object=ConvexBody("plug", np.array([0, 0, 0.02, 0, 0, 0, 1.0]),
                               [box_part((0.01, 0.016, 0.012))]),
        metadata={"task": "test"},
    )
    path = scene.to_json(tmp_path / "cell.json")
    data = json.loads(path.read_text())
    assert data["fixtures"][1]["mesh_files"] == ["meshes/block_mm.stl"]  # relative to the file
    loaded = SceneDescription.from_json(path)
    assert loaded.to_dict(tmp_path) == scene.to_dict(tmp_path)
    block = loaded.fixtures[1].convex_parts()[0]
    np.testing.assert_allclose(np.ptp(block, axis=0), [0.010, 0.020, 0.005])
    assert len(loaded.fixtures[2].convex_parts()) == 2  # one part per body in the file
    assert loaded.end_effector is None and loaded.metadata == {"task": "test"}
    # The collision world takes the loaded scene; poses are honoured (socket top at z = 0.106,
    # the plug 10 mm above it).
    with CollisionWorld(loaded) as world:
        tcp = np.array([0.5, 0, 0.106 + 0.01 - 0.014, 0, 0, 0, 1.0])  # plug bottom 14 mm up
        assert world.distance(tcp) == pytest.approx(0.01, abs=2e-5)


def _write(tmp_path, data) -> str:
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(data))
    return str(path)


def _base(**fixture) -> dict:
    body = {"name": "socket", "pose": [0, 0, 0, 0, 0, 0, 1],
            "parts": [box_part((1, 1, 1)).tolist()]}
    body.update(fixture)
    return {"format": "autoserl-scene", "version": 1, "fixtures": [body],
            "held_object": {"name": "plug", "parts": [box_part((1, 1, 1)).tolist()]}}


@pytest.mark.parametrize("change, words", [
    (dict(mesh_files=["missing.obj"]), "mesh file not found"),
    (dict(pose=[0, 0, 0, 0, 0, 1]), "7 finite numbers"),
    (dict(pose=[0, 0, 0, 0, 0, 0, 2]), "has norm 2, not 1"),
    (dict(pose=[0, 0, "x", 0, 0, 0, 1]), "7 numbers"),
    (dict(parts=[[[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]]), "flat"),
    (dict(parts=[[[0, 0], [1, 0]]]), "(V, 3)"),
    (dict(parts=[]), "no convex parts"),
    (dict(colour="red"), "unknown key"),
])
def test_scene_validation_errors(tmp_path, change, words):
    with pytest.raises(SceneError, match="fixtures\\[0\\]") as info:
        SceneDescription.from_json(_write(tmp_path, _base(**change)))
    assert words in str(info.value)


def test_scene_file_level_errors(tmp_path):
    with pytest.raises(SceneError, match="scene file not found"):
        SceneDescription.from_json(tmp_path / "nope.json")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(SceneError, match="not valid JSON"):
        SceneDescription.from_json(tmp_path / "bad.json")
    data = _base()
    data["format"] = "other"
    with pytest.raises(SceneError, match="not an AutoSERL scene"):
        SceneDescription.from_json(_write(tmp_path, data))
    data = _base()
    data["fixtures"].append(dict(data["fixtures"][0]))
    with pytest.raises(SceneError, match="unique"):
        SceneDescription.from_json(_write(tmp_path, data))
    data = _base()
    data["held_object"] = None
    with pytest.raises(SceneError, match="held_object and/or an end_effector"):
        SceneDescription.from_json(_write(tmp_path, data))


def test_non_convex_mesh_is_refused(tmp_path):
    import trimesh
    ell = trimesh.boolean.union([trimesh.creation.box((3, 1, 1)),
                                 trimesh.creation.box((1, 3, 1)).apply_translation((-1, 1, 0))])
    ell.export(tmp_path / "ell.stl")
    with pytest.raises(SceneError, match="not convex"):
        SceneDescription.from_json(_write(tmp_path, _base(mesh_files=["ell.stl"], parts=[])))


def test_benchmark_script_runs():
    from benchmark.speed_planner import main

    assert main(["--plans", "3", "--no-pin"]) == 0


# --- the asset helper's CoACD socket, when it has been built -----------------------------------


def _asset_parts(name: str) -> list[str] | None:
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1] / "assets" / name
    try:
        manifest = json.loads((folder / "manifest.json").read_text())
        files = [folder / f for f in manifest["parts"]]
    except (OSError, KeyError, TypeError, ValueError):
        return None
    return [str(f) for f in files] if files and all(f.is_file() for f in files) else None


def test_coacd_socket_asset_inserted_plug_reads_free_and_plans_out():
    socket_parts, plug_parts = _asset_parts("socket"), _asset_parts("plug")
    assert socket_parts is not None and plug_parts is not None, \
        "assets/socket and assets/plug are missing: run `autoserl-bench assets build`"
    # Socket frame: origin at the entry face's centre, +z out of the face. Plug frame: origin at
    # the body's bottom face, prongs along -z (assets/*/manifest.json). The TCP points down and
    # holds the body 10 mm above its bottom face, so the prong tips are 20 mm along the TCP's z.
    scene = SceneDescription(
        [ConvexBody("socket", mesh_files=socket_parts)],
        held_object=ConvexBody("plug", np.array([0, 0, 0.01, 1.0, 0, 0, 0]), mesh_files=plug_parts))
    inserted = np.concatenate([[0.0, 0.0, 0.01], DOWN])
    reset = inserted + [0, 0, 0.15, 0, 0, 0, 0]
    box = SafetyBox.symmetric_rotation(reset, (-0.03, -0.03, -0.16), (0.03, 0.03, 0.01), 0.01)
    planner = OMPLPlanner(scene, box, SCALE, seed=None)
    try:
        # Exact convex distances: the fully inserted plug (0.5 mm clearance) is not a collision,
        # only closer than the margin.
        assert 0.0 < planner.world.distance(inserted) < planner.margin
        jammed = inserted + [0.0015, 0, 0.01, 0, 0, 0, 0]  # tips on the face, 1.5 mm off
        above = inserted + [0, 0, 0.03, 0, 0, 0, 0]  # tips 2 cm above the face
        assert planner.world.distance(jammed) == pytest.approx(0.0, abs=1e-4)
        check = IndependentWorld(scene)
        for start in (jammed, inserted):
            result = planner.plan(start, above)
            assert result.ok, result.reason
            d = check.dense(start, result.poses)
            assert d[-8:].min() >= 0.0 and np.all(np.diff(d[:8]) >= -1e-4)
            assert_steps_within_scale(start, result.poses)
        # Out of the holes: straight up the insertion axis first.
        result = OMPLPlanner(planner.world, box, SCALE, direct=False).plan(inserted, above)
        assert result.ok and result.extras["start_escape"] >= 0.010
        check.close()
    finally:
        planner.close()
