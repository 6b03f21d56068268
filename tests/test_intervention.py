"""The three interventions (paper §3.3, DESIGN.md), each rule on the kinematic stand-in cell."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autoserl.intervention import AutoIntervention, InterventionConfig, InterventionWrapper
from autoserl.planning import PlanResult, StraightLinePlanner
from autoserl.pose import apply_action, translation_distance
from benchmark.kinematic import KinematicInsertionEnv, record_demo

PUSH_DOWN = np.array([0, 0, -0.5, 0, 0, 0], dtype=np.float32)
ZERO = np.zeros(6, dtype=np.float32)


@pytest.fixture(scope="module")
def demo():
    return record_demo()


def run_episode(demo, policy, config=None, start_offset=(0, 0, 0), planner=None, enabled=True,
                controller=None):
    """Roll out one episode through the wrapper; ``policy(t, obs) -> action``."""
    ctl = controller or AutoIntervention(demo, config or InterventionConfig(), planner=planner)
    env = InterventionWrapper(KinematicInsertionEnv(start_offset=start_offset), ctl,
                              enabled=enabled)
    obs, _ = env.reset()
    log = []
    for t in range(300):
        pose = obs["state"]["tcp_pose"].copy()
        policy_action = np.asarray(policy(t, obs), dtype=np.float32)
        obs, _, terminated, truncated, info = env.step(policy_action)
        executed = info.get("intervene_action", policy_action)
        log.append({"pose": pose, "kind": info["intervention"], "event": info["intervention_event"],
                    "executed": np.asarray(executed), "next_pose": obs["state"]["tcp_pose"].copy()})
        if terminated or truncated:
            break
    return ctl, log, info


def demo_replay(demo):
    return lambda t, obs: demo.actions[t] if t < len(demo) else ZERO


def kinds(log):
    return [s["kind"] for s in log]


# --- sliding window ------------------------------------------------------------------------------


def test_following_the_demo_never_intervenes(demo):
    _, log, info = run_episode(demo, demo_replay(demo))
    assert info["success"]
    assert len(log) == len(demo)
    assert set(kinds(log)) == {"none"}


def test_window_intervenes_when_robot_lags_behind_advancing_window(demo):
    th2 = InterventionConfig().th2
    ctl = AutoIntervention(demo, InterventionConfig(recovery=False))
    ctl.reset()
    start = demo.tcp_poses[0]
    # The robot stands still at the start while the window slides forward.
    for t in range(200):  # noqa: B007 (t is read after the loop)
        _, dist = ctl.window.pipoint(start[:3])
        d = ctl.step(start)
        if d.kind != "none":
            break
        assert dist <= th2
    assert dist > th2
    assert d.kind == "window" and d.event == "window-start"
    assert translation_distance(start, demo.tcp_poses[d.pipoint]) > th2
    assert ctl.window.start == t  # advanced once per step without intervention
    assert np.all(np.abs(d.action) <= 1.0)
    # The action pulls toward pipoint along the demo's forward direction.
    direction = demo.tcp_poses[d.pipoint, :3] - start[:3]
    assert np.dot(d.action[:3], direction) > 0


def test_window_move_ends_within_th1(demo):
    cfg = InterventionConfig(recovery=False)
    _, log, _ = run_episode(demo, lambda t, obs: ZERO, config=cfg)
    starts = [i for i, s in enumerate(log) if s["event"] == "window-start"]
    assert starts, "a standing robot must be pulled along"
    # Find where the first move ended and check it ended within th1 of its target.
    first = starts[0]
    end = next(i for i in range(first + 1, len(log)) if log[i]["kind"] != "window")
    assert log[end]["event"] in ("window-reached", "window-start")
    ctl = AutoIntervention(demo, cfg)
    ctl.reset()
    for s in log[: first + 1]:
        d = ctl.step(s["pose"])
    target = demo.tcp_poses[d.pipoint]
    assert translation_distance(log[end]["pose"], target) < cfg.th1
    assert all(translation_distance(s["pose"], target) >= cfg.th1 for s in log[first:end])


def test_window_does_not_pull_back_to_a_past_segment(demo):
    ctl = AutoIntervention(demo, InterventionConfig(recovery=False))
    ctl.reset()
    ahead = demo.tcp_poses[len(demo) - 5].copy()  # far ahead of the fresh window [0, L)
    ahead[0] += 0.004
    _, dist = ctl.window.pipoint(ahead[:3])
    assert dist > ctl.config.th2
    d = ctl.step(ahead)
    assert d.kind == "none"
    # the direction check is what refused it: the vector to pipoint points against the tangent
    pipoint, _ = ctl.window.pipoint(ahead[:3])
    assert not ctl.window.points_forward(ahead[:3], ctl.reference.nearest(ahead[:3]), pipoint)


def test_window_is_clamped_at_the_demo_end_and_never_moves_back(demo):
    ctl = AutoIntervention(demo, InterventionConfig(window=False, recovery=False))
    ctl.reset()
    seen = []
    for _ in range(len(demo) + 30):
        ctl.step(demo.tcp_poses[0])
        seen.append(ctl.window.indices.copy())
    length = demo.rp1 - demo.rp0
    assert all(len(w) == length for w in seen)
    assert all(np.all(b >= a) for a, b in zip(seen, seen[1:]))
    assert np.all(seen[-1] == len(demo) - 1)


def test_blocked_move_ends_instead_of_holding_the_episode(demo):
    # Jammed 3 mm beside the hole with a small th2: the nearest window point lies inside the
    # hole, unreachable from the face. Without the blocked rule the move would last forever.
    cfg = InterventionConfig(th2=0.005, recovery=False)
    _, log, info = run_episode(demo, lambda t, obs: PUSH_DOWN, config=cfg,
                               start_offset=(0.003, 0, 0))
    assert not info["success"]
    events = [s["event"] for s in log]
    assert "window-blocked" in events
    jammed = [s for s in log if s["pose"][2] == 0.0]
    assert len(jammed) > 100, "the peg must really be jammed on the face"
    assert sum(s["kind"] == "window" for s in log) < len(log) / 2
    for i, s in enumerate(log):
        if s["event"] == "window-blocked":
            assert s["kind"] == "none"  # that step the policy acts
            assert translation_distance(log[i - 1]["pose"], s["pose"]) < cfg.blocked_translation


# --- safety recovery -----------------------------------------------------------------------------


def test_stagnation_inside_recover_segment_triggers_recovery_and_replays_demo(demo):
    _, log, info = run_episode(demo, lambda t, obs: PUSH_DOWN, start_offset=(0.003, 0, 0))
    events = [s["event"] for s in log]
    assert "stagnation" in events
    first = events.index("stagnation")
    # 20 steps of stagnation at a cpoint inside [rp0, rp1] preceded it
    ctl = AutoIntervention(demo)
    ctl.reset()
    cp = ctl.reference.nearest(log[first]["pose"][:3])
    assert demo.rp0 <= cp <= demo.rp1
    assert first >= ctl.config.l_stag
    # then the move to rp0, then exactly actions[rp0:rp1]
    replay_start = events.index("recovery-replay-start")
    assert all(k == "recovery" for k in kinds(log)[first:replay_start])
    assert translation_distance(log[replay_start]["pose"], demo.tcp_poses[demo.rp0]) < 0.005
    n = demo.rp1 - demo.rp0
    replayed = np.stack([s["executed"] for s in log[replay_start: replay_start + n]])
    np.testing.assert_array_equal(replayed, demo.actions[demo.rp0:demo.rp1])
    assert all(k == "recovery" for k in kinds(log)[replay_start: replay_start + n])
    # the recovery freed the jam: the push-down policy then finishes the insertion
    assert info["success"]


def test_recovery_takes_precedence_over_a_window_move(demo):
    ctl = AutoIntervention(demo, InterventionConfig(l_stag=3))
    ctl.reset()
    jam = demo.tcp_poses[demo.rp0 + 1].copy()
    ctl.window.start = demo.rp1  # window far ahead: a window move starts
    ctl.step(jam)
    assert ctl.move is not None
    decisions = [ctl.step(jam) for _ in range(4)]
    assert "stagnation" in [d.event for d in decisions]
    assert ctl.move is None and ctl.recovery is not None


def test_stagnation_outside_recover_segment_does_not_recover(demo):
    cfg = InterventionConfig(window=False)
    _, log, info = run_episode(demo, lambda t, obs: ZERO, config=cfg)
    assert len(log) == 300 and not info["success"]
    assert set(kinds(log)) == {"none"}  # stuck at the start, cpoint 0 < rp0: no recovery


def _beside_the_end(demo):
    """A pose 25 mm beside the demo's last pose and 5 mm below it: a part pushed down next to
    the target, past ``rp1`` and off the demo, with every window point behind it."""
    pose = demo.tcp_poses[-1].copy()
    pose[0] += 0.025
    pose[2] -= 0.005
    return pose


@pytest.mark.parametrize("recover_off_path", [False, True])
def test_stuck_beside_the_target_recovers_only_with_recover_off_path(demo, recover_off_path):
    ctl = AutoIntervention(demo, InterventionConfig(recover_off_path=recover_off_path))
    ctl.reset()
    ctl.window.start = len(demo) - 1  # the window has reached the demo's end
    stuck = _beside_the_end(demo)
    assert ctl.reference.nearest(stuck[:3]) > demo.rp1
    decisions = [ctl.step(stuck) for _ in range(ctl.config.l_stag + 1)]
    if not recover_off_path:  # the paper's rule: neither the window nor the recovery acts
        assert all(d.kind == "none" for d in decisions)
        assert ctl.recovery is None and ctl.move is None
        return
    assert [d.event for d in decisions].index("stagnation") == ctl.config.l_stag
    assert decisions[-1].kind == "recovery"
    # the robot follows the commands from there: to rp0, then exactly actions[rp0:rp1]
    pose = apply_action(stuck, decisions[-1].action, ctl.scale)
    replayed = []
    while (decision := ctl.step(pose)).kind == "recovery":
        if decision.event in ("recovery-replay-start", "recovery-replay"):
            replayed.append(decision.action)
        pose = apply_action(pose, decision.action, ctl.scale)
    assert ctl.recovery is None and ctl.episode.recoveries == 1
    np.testing.assert_array_equal(np.stack(replayed), demo.actions[demo.rp0:demo.rp1])
    assert translation_distance(pose, demo.tcp_poses[demo.rp1]) < 0.005


@pytest.mark.parametrize("recover_off_path", [False, True])
def test_still_on_the_demo_past_rp1_never_recovers(demo, recover_off_path):
    """Engaged or inserted (on the demo past ``rp1``) and still is not stuck, either rule."""
    ctl = AutoIntervention(demo, InterventionConfig(recover_off_path=recover_off_path))
    ctl.reset()
    ctl.window.start = len(demo) - 1
    near_end = demo.tcp_poses[-1].copy()
    near_end[0] += 0.5 * ctl.config.th2  # off the axis, but within th2 of the demo
    for pose in (demo.tcp_poses[-1], near_end):
        ctl.stagnation.clear()
        assert all(ctl.step(pose).kind == "none" for _ in range(3 * ctl.config.l_stag))


def test_recovery_switch_off(demo):
    cfg = InterventionConfig(recovery=False, window=False)
    _, log, _ = run_episode(demo, lambda t, obs: PUSH_DOWN, config=cfg,
                            start_offset=(0.003, 0, 0))
    assert set(kinds(log)) == {"none"}


# --- termination ---------------------------------------------------------------------------------


def test_termination_after_a_clean_success(demo):
    ctl, _, info = run_episode(demo, demo_replay(demo))
    assert info["success"] and info["termination_fired"]
    assert not ctl.active and ctl.training.terminated_at_episode == 1
    # afterwards nothing intervenes, even a standing robot
    _, log, info = run_episode(demo, lambda t, obs: ZERO, controller=ctl)
    assert set(kinds(log)) == {"none"} and not info["interventions_active"]


def test_no_termination_after_failure(demo):
    cfg = InterventionConfig(recovery=False)
    ctl, log, info = run_episode(demo, lambda t, obs: ZERO, config=cfg)
    assert not info["success"]
    assert ctl.active and not info["termination_fired"]


def test_no_termination_after_success_with_many_interventions(demo):
    ctl, _, info = run_episode(demo, lambda t, obs: PUSH_DOWN, start_offset=(0.003, 0, 0))
    assert info["success"]
    assert info["episode_interventions"]["total"] >= ctl.config.l_term
    assert ctl.active and not info["termination_fired"]


def test_termination_counts_intervention_steps_against_l_term(demo):
    ctl = AutoIntervention(demo, InterventionConfig(l_term=10))
    ctl.reset()
    ctl.episode.window_steps = 9
    assert ctl.end_episode(success=True)
    ctl = AutoIntervention(demo, InterventionConfig(l_term=10))
    ctl.reset()
    ctl.episode.window_steps = 10
    assert not ctl.end_episode(success=True)


@pytest.mark.parametrize("cfg", [InterventionConfig(termination=False),
                                 InterventionConfig(keep_active=True)])
def test_termination_off_or_keep_active(demo, cfg):
    ctl, _, info = run_episode(demo, demo_replay(demo), config=cfg)
    assert info["success"] and ctl.active


# --- evaluation, bounds, planner, checkpoints ----------------------------------------------------


def test_evaluation_mode_never_intervenes(demo):
    ctl, log, info = run_episode(demo, lambda t, obs: PUSH_DOWN, start_offset=(0.003, 0, 0),
                                 enabled=False)
    assert set(kinds(log)) == {"none"}
    assert not any("intervene_action" in s for s in log)
    assert ctl.training.episodes == 0  # evaluation does not feed the termination rule


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), offset=st.tuples(*[st.floats(-0.02, 0.02)] * 3))
def test_every_executed_action_lies_in_bounds(demo, seed, offset):
    rng = np.random.default_rng(seed)
    _, log, _ = run_episode(demo, lambda t, obs: rng.uniform(-1, 1, 6), start_offset=offset)
    executed = np.stack([s["executed"] for s in log])
    assert executed.dtype == np.float32
    assert np.all(np.abs(executed) <= 1.0)


def test_wrapper_info_fields(demo):
    _, log, info = run_episode(demo, lambda t, obs: ZERO, config=InterventionConfig(recovery=False))
    assert {"window", "none"} <= set(kinds(log))
    assert set(info["episode_interventions"]) == {"window", "recovery", "total", "recoveries"}
    assert info["episode_interventions"]["window"] == kinds(log).count("window")


class RecordingPlanner:
    def __init__(self, inner, fail=False):
        self.inner, self.fail, self.calls = inner, fail, []

    def plan(self, start, goal):
        self.calls.append((start.copy(), goal.copy()))
        if self.fail:
            return PlanResult(None, reason="no path within 0.5 s")
        return self.inner.plan(start, goal)


def test_moves_go_through_the_planner(demo):
    planner = RecordingPlanner(StraightLinePlanner(demo.action_scale))
    _, log, info = run_episode(demo, lambda t, obs: PUSH_DOWN, start_offset=(0.003, 0, 0),
                               planner=planner)
    assert info["success"]
    goals = [g for _, g in planner.calls]
    assert any(np.allclose(g, demo.tcp_poses[demo.rp0]) for g in goals)


def test_planning_failure_skips_the_intervention(demo):
    planner = RecordingPlanner(None, fail=True)
    ctl, log, info = run_episode(demo, lambda t, obs: PUSH_DOWN, start_offset=(0.003, 0, 0),
                                 planner=planner)
    assert planner.calls
    assert "plan-failed" in [s["event"] for s in log]
    assert "recovery" not in kinds(log)
    assert ctl.training.history[-1]["steps"] == len(log)


def test_failed_window_plan_waits_before_planning_again(demo):
    planner = RecordingPlanner(None, fail=True)
    cfg = InterventionConfig(recovery=False, plan_retry_steps=10)
    ctl = AutoIntervention(demo, cfg, planner=planner)
    ctl.reset()
    events = [ctl.step(demo.tcp_poses[0]).event for _ in range(60)]
    failed = [i for i, e in enumerate(events) if e == "plan-failed"]
    assert len(failed) >= 2
    assert all(b - a >= 10 for a, b in zip(failed, failed[1:]))
    assert len(planner.calls) == len(failed)


def test_reference_prefix_shifts_recover_points(demo):
    ctl = AutoIntervention(demo, InterventionConfig(keep_active=True))
    prefix = np.repeat(demo.tcp_poses[:1], 5, axis=0)
    prefix[:, 0] += np.linspace(0.03, 0.006, 5)
    ctl.reset(prefix)
    assert len(ctl.reference) == len(demo) + 5
    assert (ctl.reference.rp0, ctl.reference.rp1) == (demo.rp0 + 5, demo.rp1 + 5)
    np.testing.assert_array_equal(ctl.reference.replay_actions, demo.actions[demo.rp0:demo.rp1])


def test_state_dict_round_trip_continues_exactly(demo):
    cfg = InterventionConfig()
    env = KinematicInsertionEnv(start_offset=(0.003, 0, 0))
    ctl = AutoIntervention(demo, cfg)
    wrapped = InterventionWrapper(env, ctl)
    obs, _ = wrapped.reset()
    for _ in range(60):  # into the middle of a recovery
        obs, *_ = wrapped.step(PUSH_DOWN)
    assert ctl.recovery is not None
    state = wrapped.state_dict()
    twin = AutoIntervention(demo, cfg)
    twin.load_state_dict(state)
    pose = obs["state"]["tcp_pose"]
    events = []
    for _ in range(40):
        a, b = ctl.step(pose), twin.step(pose)
        assert (a.kind, a.event) == (b.kind, b.event)
        events.append(a.event)
        if a.action is not None:
            np.testing.assert_array_equal(a.action, b.action)
            # the commanded motion, exactly: the move reaches rp0 and the replay starts
            pose = env.safety_box.clip(apply_action(pose, a.action, env.scale))
    assert "recovery-replay-start" in events
    assert twin.state_dict() == ctl.state_dict()


def test_bad_pose_input_is_refused(demo):
    ctl = AutoIntervention(demo)
    with pytest.raises(ValueError, match="7 finite numbers"):
        ctl.step(np.array([np.nan] * 7))
    with pytest.raises(ValueError, match="7 finite numbers"):
        ctl.step(np.zeros(3))


# --- the segment log ------------------------------------------------------------------------------


def test_segments_are_unbroken_runs_of_one_kind():
    from autoserl.intervention.segments import Segment, SegmentRecorder

    def info(kind, event="", index=None):
        return {"intervention": kind, "intervention_event": event, "demo_index": index}

    rec = SegmentRecorder()
    for i in [info("none", "", 0), info("window", "window-start", 3), info("window", "window", 4),
              info("none", "window-reached", 5), info("window", "window-start", 5),
              info("recovery", "stagnation", 6), info("recovery", "recovery-replay", 2),
              {"intervention": "none"}, info("human", "", None)]:
        rec.observe(i)
    assert rec.finish() == [
        Segment("window", 1, 2, "window-start", "window-reached", 3, 4),
        Segment("window", 4, 1, "window-start", "stagnation", 5, 5),
        Segment("recovery", 5, 2, "stagnation", "handed-back", 6, 2),
        Segment("human", 8, 1, "", "episode-end", None, None)]


def test_wrapper_reports_the_demo_index_before_each_step(demo):
    # replaying the demo, each step's demo index names a demo pose at the TCP's position before
    # that step (the demo pauses, so the index may stand still), and it never goes back
    env = InterventionWrapper(KinematicInsertionEnv(), AutoIntervention(demo, InterventionConfig()))
    obs, _ = env.reset()
    indices = []
    for t in range(len(demo)):
        before = obs["state"]["tcp_pose"][:3].copy()
        obs, _, terminated, _, info = env.step(demo.actions[t])
        indices.append(info["demo_index"])
        assert np.linalg.norm(demo.tcp_poses[indices[-1], :3] - before) < 1e-4, t
    assert indices[0] == 0 and indices[-1] == len(demo) - 1
    assert all(b >= a for a, b in zip(indices, indices[1:]))
