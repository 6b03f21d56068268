"""The takeover profile (``autoserl.takeover``, ``autoserl takeover``): a policy that knows only
the end of the task succeeds only where the demo's replay has brought it there."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autoserl.takeover import default_takeover_indices, takeover_profile
from benchmark.kinematic import KinematicInsertionEnv, record_demo

BIN = Path(sys.executable).parent


def _finisher(obs) -> np.ndarray:
    """Pushes down once the peg is over the hole and within 3 cm of the face; else holds still:
    it can insert, but not approach."""
    x, y, z = obs["state"]["tcp_pose"][:3]
    action = np.zeros(6, dtype=np.float32)
    if np.hypot(x, y) <= 0.001 and z < 0.03:
        action[2] = -0.5
    return action


def test_a_policy_that_can_only_insert_succeeds_from_the_recover_point_on():
    demo = record_demo()
    rp0, rp1 = demo.recover_points
    indices = default_takeover_indices(demo)
    assert indices == sorted({0, rp0 // 2, rp0, (rp0 + rp1) // 2, rp1})
    points = takeover_profile(_finisher, KinematicInsertionEnv(), demo, episodes=3)
    by_index = {p.index: p for p in points}
    # the start and the detour are out of its reach; the pause above the hole is not
    assert by_index[0].successes == 0 and by_index[rp0 // 2].successes == 0
    assert by_index[rp0].successes == by_index[rp1].successes == 3
    # holding still after the replayed prefix inserts nothing, anywhere before the end
    assert all(p.control_successes == 0 for p in points)
    assert np.isnan(by_index[rp1].mean_final_progress)  # the kinematic cell reports no progress


def test_the_whole_demo_replayed_is_a_success_for_the_control_too():
    demo = record_demo()
    (point,) = takeover_profile(lambda obs: np.zeros(6, np.float32), KinematicInsertionEnv(),
                                demo, indices=[len(demo.actions)], episodes=2)
    assert point.successes == point.control_successes == 2


@pytest.mark.parametrize("indices", [[-1], [10_000]])
def test_an_index_outside_the_demo_is_refused_with_its_range(indices):
    demo = record_demo()
    with pytest.raises(ValueError, match=rf"0\.\.{len(demo.actions)}"):
        takeover_profile(_finisher, KinematicInsertionEnv(), demo, indices=indices)


def test_an_intervening_env_is_refused():
    from autoserl.intervention import AutoIntervention, InterventionWrapper

    demo = record_demo()
    env = InterventionWrapper(KinematicInsertionEnv(), AutoIntervention(demo))
    with pytest.raises(ValueError, match="a takeover profile must not intervene"):
        takeover_profile(_finisher, env, demo)


def test_autoserl_takeover_reports_a_runs_checkpoint(tmp_path, kinematic_run):
    out = subprocess.run([str(BIN / "autoserl"), "takeover", str(kinematic_run), "--indices",
                          "0", "5", "--episodes", "1", "--json", str(tmp_path / "takeover.json")],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "from demo index   0: " in out.stdout and "from demo index   5: " in out.stdout
    points = json.loads((tmp_path / "takeover.json").read_text())
    assert [p["index"] for p in points] == [0, 5]
    assert all(p["episodes"] == 1 and p["successes"] in (0, 1) for p in points)
