"""The evaluation protocol: per-episode seeds, k/N, and the sequential screen of curve points."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from autoserl.evaluation import (
    EPISODE_COLUMNS,
    EvalResult,
    episode_seed,
    evaluate,
    stalled_steps,
)
from autoserl.trainer import TrainConfig


class CoinEnv(gym.Env):
    """One-step episodes whose success is drawn from the reset seed (P(success) = ``p``), so an
    episode's outcome is a function of its seed alone."""

    observation_space = gym.spaces.Box(-1.0, 1.0, shape=(1,))
    action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,))

    def __init__(self, p: float):
        self.p = p
        self.resets = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.resets += 1
        self._success = bool(self.np_random.random() < self.p)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.zeros(1, np.float32), float(self._success), self._success, \
            not self._success, {"success": self._success}


def zero_policy(obs):
    return np.zeros(1, np.float32)


def test_a_screen_stops_a_failing_policy_after_the_screen_episodes():
    env = CoinEnv(p=0.5)
    screened = evaluate(zero_policy, env, episodes=50, seed=3, screen=20)
    assert (screened.episodes, len(screened.lengths), env.resets) == (20, 20, 20)
    full = evaluate(zero_policy, CoinEnv(p=0.5), episodes=50, seed=3)
    assert full.episodes == 50 and 0 < full.successes < 50
    # the screen plays the full evaluation's first episodes: same seeds, same outcomes
    assert screened.returns == full.returns[:20]
    assert screened.successes == sum(full.returns[:20])


def test_a_policy_that_passes_the_screen_is_measured_on_every_episode():
    env = CoinEnv(p=1.0)
    result = evaluate(zero_policy, env, episodes=50, seed=0, screen=20)
    assert (result.successes, result.episodes, env.resets) == (50, 50, 50)


def test_a_screen_outside_one_to_episodes_is_refused():
    with pytest.raises(ValueError, match="screen must be between 1 and episodes"):
        evaluate(zero_policy, CoinEnv(p=1.0), episodes=10, screen=11)
    with pytest.raises(ValueError, match="eval_screen must be between 0 and eval_episodes"):
        TrainConfig(eval_episodes=10, eval_screen=20)


def test_an_env_without_progress_or_a_safety_box_reports_nan_progress_and_no_clipping():
    result = evaluate(zero_policy, CoinEnv(p=0.5), episodes=4, seed=1)
    assert np.isnan(result.final_progress).all() and np.isnan(result.mean_final_progress)
    assert result.box_clipped == [0.0] * 4 and result.action_saturation == [0.0] * 4


def test_stalled_steps_count_the_last_steps_at_the_final_progress():
    assert stalled_steps([-0.05, -0.01, 0.0101, 0.01, 0.01005]) == 3  # within 0.1 mm
    assert stalled_steps([0.0, 0.001, 0.002]) == 1                    # still moving at the end
    assert stalled_steps([0.004] * 7) == 7
    assert stalled_steps([]) == 0 and stalled_steps([0.0, float("nan")]) == 0


def test_each_episode_is_a_row_named_by_its_reset_seed_and_failures_are_listed():
    result = evaluate(zero_policy, CoinEnv(p=0.5), episodes=12, seed=5)
    rows = result.episode_rows()
    assert [list(r) for r in rows] == [list(EPISODE_COLUMNS)] * 12
    assert [r["episode"] for r in rows] == list(range(12))
    assert [r["seed"] for r in rows] == [episode_seed(5, ep) for ep in range(12)]
    assert [r["success"] for r in rows] == [int(r) for r in result.returns]
    # CoinEnv reports no progress, offset or force: empty cells, not NaN
    assert all(r["final_progress"] is r["lateral_offset"] is r["contact_force"] is None
               for r in rows)
    failed = [r for r in rows if not r["success"]]
    assert len(failed) == 12 - result.successes > 2
    lines = result.describe_failures(limit=2)
    assert lines == [f"episode {r['episode']} (reset seed {r['seed']}): 1 step, clutter touched "
                     f"on 0 steps, box clipped 0% of steps" for r in failed[:2]] \
        + [f"... and {len(failed) - 2} more"]
    assert evaluate(zero_policy, CoinEnv(p=1.0), episodes=3).describe_failures() == []


def test_each_column_of_an_episode_row_reads_its_own_per_episode_list():
    """Every column holds a value no other column has, so a column read from the wrong list
    (the lists are paired with the columns by name) shows up as a wrong value."""
    result = EvalResult(
        successes=1, episodes=2, seeds=[11, 12], success=[True, False], lengths=[40, 300],
        returns=[1.0, 0.0], final_progress=[0.0123, -0.0456], lateral_offset=[0.0007, 0.0189],
        stalled_steps=[3, 250], contact_force=[4.5, 169.25], clutter_contacts=[0, 17],
        box_clipped=[0.125, 0.875], action_saturation=[0.0625, 0.3125],
        max_penetration=[0.00002, 0.01174])
    assert result.episode_rows() == [
        {"episode": 0, "seed": 11, "success": 1, "length": 40, "return": 1.0,
         "final_progress": 0.0123, "lateral_offset": 0.0007, "stalled_steps": 3,
         "contact_force": 4.5, "clutter_contacts": 0, "box_clipped": 0.125,
         "action_saturation": 0.0625, "max_penetration": 0.00002},
        {"episode": 1, "seed": 12, "success": 0, "length": 300, "return": 0.0,
         "final_progress": -0.0456, "lateral_offset": 0.0189, "stalled_steps": 250,
         "contact_force": 169.25, "clutter_contacts": 17, "box_clipped": 0.875,
         "action_saturation": 0.3125, "max_penetration": 0.01174},
    ]
    # an episode missing from one list is an error, not a row quietly dropped
    result.contact_force.pop()
    with pytest.raises(ValueError, match="per-episode lists differ in length.*contact_force 1"):
        result.episode_rows()


def test_a_policy_pressing_into_the_safety_box_is_seen_as_saturated_and_clipped():
    """On the real plug task: full speed along +x reaches the box's +3 cm wall within a few
    steps and keeps pushing; a still policy never leaves the reset pose."""
    import benchmark

    env = benchmark.make_env("plug_insertion", imperfections="off", max_episode_steps=20)
    push_x = np.array([1.0, 0, 0, 0, 0, 0], np.float32)
    try:
        pushed = evaluate(lambda obs: push_x, env, episodes=1)
        still = evaluate(lambda obs: np.zeros(6, np.float32), env, episodes=1)
    finally:
        env.close()
    assert pushed.action_saturation == [pytest.approx(1 / 6)]  # one of six components at 1.0
    assert pushed.box_clipped[0] >= 0.8                          # the wall from step 4 on
    assert still.action_saturation == [0.0] and still.box_clipped == [0.0]
    # neither got near the socket: the plug ends ~14 cm above its entry face, touching nothing
    for result in (pushed, still):
        assert -0.16 < result.final_progress[0] < -0.10
        assert result.contact_force == [0.0]
    # off the insertion line by the box's 3 cm wall, or still on it (the reset is straight above)
    assert 0.025 < pushed.lateral_offset[0] < 0.035 and still.lateral_offset[0] < 0.001
    # the still arm holds its depth throughout; the pushed one dips while it speeds up sideways,
    # then sits at one depth against the wall (14 of its 20 steps here)
    assert still.stalled_steps == [20]
    assert 10 <= pushed.stalled_steps[0] < 20
    line = pushed.describe_failures()[0]
    assert line.startswith(f"episode 0 (reset seed {episode_seed(0, 0)}): 20 steps, final "
                           f"progress {pushed.final_progress[0] * 1000:.1f} mm, within 0.1 mm "
                           f"of it for the last {pushed.stalled_steps[0]} steps, lateral offset ")
    assert line.endswith("contact force 0.0 N, clutter touched on 0 steps, box clipped "
                         f"{pushed.box_clipped[0]:.0%} of steps")


class DepthEnv(gym.Env):
    """Three-step failed episodes whose ``info["penetration"]`` (m) reads ``depths``."""

    observation_space = gym.spaces.Box(-1.0, 1.0, shape=(1,))
    action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,))

    def __init__(self, depths):
        self.depths = depths

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        info = {"success": False, "penetration": self.depths[self.t - 1]}
        return np.zeros(1, np.float32), 0.0, False, self.t == len(self.depths), info


def test_an_episode_row_keeps_the_deepest_penetration_of_any_step():
    # a phantom contact that comes and goes mid-episode is still seen at the episode's end
    result = evaluate(zero_policy, DepthEnv([0.0001, 0.0117, 0.0002]), episodes=2, seed=0)
    assert result.max_penetration == [0.0117, 0.0117]
    assert [row["max_penetration"] for row in result.episode_rows()] == [0.0117, 0.0117]
    assert result.describe_failures()[0].endswith(
        "a penetration 11.7 mm deep (a phantom contact?)")
    shallow = evaluate(zero_policy, DepthEnv([0.0001, 0.0015]), episodes=1, seed=0)
    assert "penetration" not in shallow.describe_failures()[0]
    # an env that reports none leaves the cell empty
    coin = evaluate(zero_policy, CoinEnv(p=0.5), episodes=2, seed=0)
    assert np.isnan(coin.max_penetration).all()
    assert [row["max_penetration"] for row in coin.episode_rows()] == [None, None]
