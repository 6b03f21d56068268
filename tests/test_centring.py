"""The centring check (``autoserl.centring``, ``autoserl centring``): a policy whose steering is
known is read back exactly (bias, gain, where it settles, or that it drives away), bad input is
named, and on a real run's checkpoint the numbers are the agent's own actions."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from page_tables import table_cells  # tests/ is on sys.path

from autoserl.centring import check_centring, default_indices
from autoserl.commands.train import _trainer_at_checkpoint
from autoserl.diagnostics import chronological_indices, first_demo_arrays
from autoserl.learner.buffers import DemoBuffer
from benchmark.kinematic import record_demo

BIN = Path(sys.executable).parent
OFFSETS_MM = (-2.0, -1.0, 0.0, 1.0, 2.0)


@pytest.fixture(scope="module")
def demo_arrays() -> dict:
    demo = record_demo()
    buffer = DemoBuffer.from_demonstrations(demo, capacity=1000, check_memory=False)
    return buffer.gather(chronological_indices(buffer)[:len(demo.actions)])


class LinearPolicy:
    """``a[:3] = bias + gain_per_m · (p − centre)``: steers toward ``centre`` when ``gain < 0``."""

    def __init__(self, centre: np.ndarray, gain_per_m: np.ndarray, bias: np.ndarray):
        self.centre = torch.as_tensor(centre, dtype=torch.float32)
        self.gain = torch.as_tensor(gain_per_m, dtype=torch.float32)
        self.bias = torch.as_tensor(bias, dtype=torch.float32)

    def act_batch(self, observations, deterministic=False):
        assert deterministic
        position = observations["state"]["tcp_pose"][:, :3].to(torch.float64)
        out = torch.zeros(len(position), 6, dtype=torch.float32)
        out[:, :3] = (self.bias + self.gain * (position - self.centre)).float()
        return out


def test_a_policy_that_steers_to_a_point_beside_the_path_is_read_as_settling_there(demo_arrays):
    index = 5
    centre = demo_arrays["obs/state/tcp_pose"][index, :3].astype(np.float64)
    # x: -80 per metre (-0.08 per mm) toward a point 1.5 mm to the +x side of the demo's pose;
    # y: steers straight to the pose; z: pushed away from it
    policy = LinearPolicy(centre, gain_per_m=np.array([-80.0, -150.0, 40.0]),
                          bias=np.array([0.12, 0.0, 0.0]))
    check = check_centring(policy, demo_arrays, [index], axes="xyz", offsets_mm=OFFSETS_MM)
    x, y, z = check.responses
    assert (x.index, x.axis, y.axis, z.axis) == (index, "x", "y", "z")
    assert x.bias == pytest.approx(0.12, abs=1e-5)
    assert x.gain == pytest.approx(-0.08, rel=1e-3)
    assert x.settles_mm == pytest.approx(1.5, rel=1e-3)
    np.testing.assert_allclose(x.actions, [0.28, 0.2, 0.12, 0.04, -0.04], atol=1e-4)
    assert y.bias == pytest.approx(0.0, abs=1e-5) and y.gain == pytest.approx(-0.15, rel=1e-3)
    assert y.settles_mm == pytest.approx(0.0, abs=1e-3)
    assert z.gain == pytest.approx(0.04, rel=1e-3) and z.settles_mm is None
    text = str(check)
    assert "settles at +1.5 mm" in text and "drives away" in text
    assert json.loads(json.dumps(check.to_dict()))["responses"][0]["settles_mm"] == pytest.approx(
        1.5, rel=1e-3)


def test_a_rest_point_past_the_probed_offsets_is_said_to_be_an_extrapolation(demo_arrays):
    centre = demo_arrays["obs/state/tcp_pose"][0, :3].astype(np.float64)
    policy = LinearPolicy(centre, gain_per_m=np.array([-10.0, -10.0, -10.0]),
                          bias=np.array([0.5, 0.0, 0.0]))
    check = check_centring(policy, demo_arrays, [0], axes="x", offsets_mm=OFFSETS_MM)
    (x,) = check.responses
    assert x.settles_mm == pytest.approx(50.0, rel=1e-3)
    assert "settles beyond the offsets (line at +50.0 mm)" in str(check)


def test_every_probe_moves_only_its_own_axis_and_keeps_the_rest_of_the_observation(demo_arrays):
    seen = []

    class Recorder:
        def act_batch(self, observations, deterministic=False):
            seen.append({k: v.clone() for k, v in observations["state"].items()})
            return torch.zeros(len(observations["state"]["tcp_pose"]), 6)

    check_centring(Recorder(), demo_arrays, [3, 7], axes="xy", offsets_mm=OFFSETS_MM)
    (state,) = seen
    pose = state["tcp_pose"].numpy().astype(np.float64)
    assert len(pose) == 2 * 2 * len(OFFSETS_MM)
    row = 0
    for index in (3, 7):
        demo_pose = demo_arrays["obs/state/tcp_pose"][index].astype(np.float64)
        for axis in (0, 1):
            for offset in OFFSETS_MM:
                expected = demo_pose.copy()
                expected[axis] += offset * 1e-3
                np.testing.assert_allclose(pose[row], expected, atol=1e-6)
                for key, value in state.items():
                    if key != "tcp_pose":
                        np.testing.assert_array_equal(
                            value[row].numpy(), demo_arrays[f"obs/state/{key}"][index])
                row += 1


@pytest.mark.parametrize("kwargs, message", [
    ({"indices": [0, 10_000]}, "must lie in [0, "),
    ({"indices": [-1]}, "must lie in [0, "),
    ({"indices": []}, "must lie in [0, "),
    ({"axes": "xw"}, "letters of 'xyz'"),
    ({"offsets_mm": (1.0, 2.0)}, "must include 0"),
    ({"offsets_mm": (0.0, 0.0)}, "another value"),
])
def test_bad_input_is_named(demo_arrays, kwargs, message):
    args = {"indices": [0], "axes": "xy", "offsets_mm": OFFSETS_MM, **kwargs}
    with pytest.raises(ValueError, match=message.replace("[", r"\[")):
        check_centring(LinearPolicy(np.zeros(3), np.zeros(3), np.zeros(3)), demo_arrays, **args)


def test_the_default_states_are_above_entering_and_engaged():
    assert default_indices((35, 47)) == [35, 41, 47]
    assert default_indices((3, 4)) == [3, 4]


def test_autoserl_centring_reports_a_runs_policy_at_its_checkpoint(tmp_path, kinematic_run):
    out = subprocess.run([str(BIN / "autoserl"), "centring", str(kinematic_run), "--axes", "xyz",
                          "--json", str(tmp_path / "centring.json")],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "step 300" in out.stdout and "gain" in out.stdout
    numbers = json.loads((tmp_path / "centring.json").read_text())
    trainer, _ = _trainer_at_checkpoint(kinematic_run)
    demo_arrays = first_demo_arrays(trainer)
    indices = default_indices(trainer.demos[0].recover_points)
    assert [r["index"] for r in numbers["responses"]] == [i for i in indices for _ in "xyz"]
    for response in numbers["responses"]:
        i, axis = response["index"], "xyz".index(response["axis"])
        obs = {"state": {k[len("obs/state/"):]: v[i] for k, v in demo_arrays.items()
                         if k.startswith("obs/state/")}}
        # the bias is the checkpoint's own deterministic action at the demo's state
        own = trainer.agent.act(obs, deterministic=True)[axis]
        assert response["bias"] == pytest.approx(float(own), abs=1e-5)
        assert (response["settles_mm"] is None) == (response["gain"] >= 0)
    bad = subprocess.run([str(BIN / "autoserl"), "centring", str(kinematic_run), "--indices",
                          "100000"], capture_output=True, text=True, timeout=600)
    assert bad.returncode == 2 and "must lie in [0, " in bad.stderr


def _average_ranks(values: np.ndarray) -> np.ndarray:
    order = np.argsort(values, kind="stable")
    ranks = np.empty(len(values))
    ranks[order] = np.arange(1, len(values) + 1)
    for value in np.unique(values):  # ties share their mean rank
        ranks[values == value] = ranks[values == value].mean()
    return ranks


def test_the_centring_page_quotes_its_checkpoints_numbers_and_scores():
    """Every row of ``docs/results/centring/``'s table is its JSON's ``rp0`` numbers and the
    score its run's evaluation logged at that step; the quoted rank correlations follow."""
    results = Path(__file__).resolve().parents[1] / "docs" / "results"
    text = (results / "centring" / "README.md").read_text()
    first, later = text.split("## Two later runs, probed after the rank was found")
    rows = [line for line in first.splitlines() if line.startswith("| [`")]
    later_rows = [line for line in later.splitlines() if line.startswith("| [`")]
    assert len(rows) == 22 and len(later_rows) == 2
    rows += later_rows
    scores, weaker, at_5000 = [], [], []
    for line in rows:
        cells = table_cells(line)
        page, run = cells[0].split("](../")[1].rstrip(")").split("/")
        step = int(cells[2].replace(",", ""))
        candidates = [results / "centring" / f"{page}__{run}@{step}.json",
                      results / "centring" / f"{page}__{run}.json"]
        numbers = json.loads(next(p for p in candidates if p.is_file()).read_text())
        rp0 = min(r["index"] for r in numbers["responses"])
        gain = {r["axis"]: r["gain"] for r in numbers["responses"] if r["index"] == rp0}
        assert float(cells[4]) == pytest.approx(gain["x"], abs=5e-4)
        assert float(cells[5]) == pytest.approx(gain["y"], abs=5e-4)
        assert float(cells[6]) == pytest.approx(max(gain.values()), abs=5e-4)
        logged = {int(r.split(",")[0]): int(r.split(",")[2]) for r in
                  (results / page / run / "evaluations.csv").read_text().splitlines()[1:]}
        assert cells[3] == f"{logged[step]}/50"
        scores.append(logged[step])
        weaker.append(max(gain.values()))
        at_5000.append(step == 5000)
    scores, weaker, at_5000 = np.array(scores, float), np.array(weaker), np.array(at_5000)

    def spearman(a, b):
        return float(np.corrcoef(_average_ranks(a), _average_ranks(b))[0, 1])

    assert round(spearman(scores[:22], weaker[:22]), 2) == -0.71
    assert round(spearman(scores[:22][at_5000[:22]], weaker[:22][at_5000[:22]]), 2) == -0.67
    assert at_5000[:22].sum() == 18
    assert "ρ = −0.71 over the 22 checkpoints" in first and "−0.67 over the 18" in first
    # with the two runs probed after the rank was found
    assert round(spearman(scores, weaker), 2) == -0.72
    assert round(spearman(scores[at_5000], weaker[at_5000]), 2) == -0.69
    assert at_5000.sum() == 20
    assert "ρ = −0.72 over the 24 checkpoints" in later and "−0.69 over the 20" in later
