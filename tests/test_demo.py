"""Demonstration: validation, save/load round trip, and a clear error for each bad file."""

import json
import zipfile

import numpy as np
import pytest

from autoserl.demo import FORMAT_VERSION, Demonstration
from benchmark.kinematic import record_demo


@pytest.fixture(scope="module")
def demo():
    return record_demo()


def straight_demo(n=10):
    poses = np.zeros((n, 7))
    poses[:, 2] = np.linspace(0.1, 0.0, n)
    poses[:, 6] = 1.0
    actions = np.zeros((n, 6), dtype=np.float32)
    actions[:, 2] = -0.5
    return poses, actions


def test_round_trip_keeps_everything(demo, tmp_path):
    path = demo.save(tmp_path / "demo.npz")
    loaded = Demonstration.load(path)
    np.testing.assert_array_equal(loaded.tcp_poses, demo.tcp_poses)
    np.testing.assert_array_equal(loaded.actions, demo.actions)
    np.testing.assert_array_equal(loaded.rewards, demo.rewards)
    assert loaded.recover_points == demo.recover_points
    assert loaded.action_scale == demo.action_scale
    assert loaded.metadata == demo.metadata
    for key, value in demo.observations["state"].items():
        np.testing.assert_array_equal(loaded.observations["state"][key], value)
    assert not list(tmp_path.glob("*.tmp"))  # atomic write leaves no temporary behind


def test_save_adds_suffix_and_minimal_demo_round_trips(tmp_path):
    poses, actions = straight_demo()
    d = Demonstration(poses, actions, recover_points=(2, 5))
    path = d.save(tmp_path / "plain")
    assert path.suffix == ".npz"
    loaded = Demonstration.load(path)
    assert loaded.observations is None and loaded.rewards is None
    assert len(loaded) == 10 and loaded.rp0 == 2 and loaded.rp1 == 5


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda p, a: (p[:, :6], a), r"tcp_poses must have shape \(N, 7\)"),
        (lambda p, a: (p, a[:, :5]), r"actions must have shape \(N, 6\)"),
        (lambda p, a: (p, a[:-1]), "same length N"),
        (lambda p, a: (p[:1], a[:1]), "at least 2 poses"),
        (lambda p, a: (np.where(np.arange(7) == 0, np.nan, p), a), "NaN or inf"),
        (lambda p, a: (p, np.where(np.arange(6) == 1, np.inf, a)), "NaN or inf"),
        (lambda p, a: (p * np.array([1, 1, 1, 1, 1, 1, 2.0]), a), "unit length"),
        (lambda p, a: (p, a * 3), r"actions must lie in \[-1, 1\]"),
    ],
)
def test_bad_arrays_give_clear_errors(change, message):
    poses, actions = change(*straight_demo())
    with pytest.raises(ValueError, match=message):
        Demonstration(poses, actions, recover_points=(2, 5))


@pytest.mark.parametrize(
    "rps, message",
    [((5, 5), "rp0 < rp1"), ((6, 2), "rp0 < rp1"), ((-1, 3), "out of range"),
     ((2, 10), "out of range"), (("a", 3), "two integers")],
)
def test_bad_recover_points(rps, message):
    poses, actions = straight_demo()
    with pytest.raises(ValueError, match=message):
        Demonstration(poses, actions, recover_points=rps)


def test_bad_observations_and_rewards():
    poses, actions = straight_demo()
    with pytest.raises(ValueError, match="N \\+ 1 = 11 entries"):
        Demonstration(poses, actions, (2, 5), observations={"state": {"tcp_pose": poses}})
    with pytest.raises(ValueError, match="rewards must have shape"):
        Demonstration(poses, actions, (2, 5), rewards=np.zeros(3))


def test_unreadable_and_foreign_files(tmp_path):
    missing = tmp_path / "nope.npz"
    with pytest.raises(ValueError, match="not found"):
        Demonstration.load(missing)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"this is not a zip archive")
    with pytest.raises(ValueError, match="not a readable AutoSERL demonstration"):
        Demonstration.load(garbage)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, obs=np.zeros(3))
    with pytest.raises(ValueError, match="not an AutoSERL demonstration"):
        Demonstration.load(foreign)
    bare = tmp_path / "bare.npy"
    np.save(bare, np.zeros(3))
    with pytest.raises(ValueError, match="bare array"):
        Demonstration.load(bare)


def _rewrite_header(src, dst, **changes):
    with np.load(src) as archive:
        arrays = {k: archive[k] for k in archive.files}
    header = json.loads(arrays["header"].tobytes().decode())
    header.update(changes)
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez(dst, **arrays)


def test_wrong_format_or_version_or_content(tmp_path):
    poses, actions = straight_demo()
    good = Demonstration(poses, actions, (2, 5)).save(tmp_path / "good.npz")
    _rewrite_header(good, tmp_path / "v99.npz", version=FORMAT_VERSION + 98)
    with pytest.raises(ValueError, match="format version 99"):
        Demonstration.load(tmp_path / "v99.npz")
    _rewrite_header(good, tmp_path / "other.npz", format="someone-elses")
    with pytest.raises(ValueError, match="not an AutoSERL demonstration"):
        Demonstration.load(tmp_path / "other.npz")
    _rewrite_header(good, tmp_path / "badrp.npz", recover_points=[7, 3])
    with pytest.raises(ValueError, match="badrp.npz: invalid demonstration: recover_points"):
        Demonstration.load(tmp_path / "badrp.npz")


def test_truncated_file_is_refused(tmp_path):
    poses, actions = straight_demo()
    good = Demonstration(poses, actions, (2, 5)).save(tmp_path / "good.npz")
    data = good.read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="not a readable AutoSERL demonstration"):
        Demonstration.load(cut)
    assert zipfile.is_zipfile(good)


def test_a_run_trains_from_its_demo_files_else_from_its_tasks_demos(demo, tmp_path):
    from autoserl import tasks

    config = {"task": "kinematic_insertion", "num_demos": 1, "obs_mode": "state",
              "train": {"seed": 3}, "demo_files": []}
    shipped = tasks.run_demos(config)
    assert len(shipped) == 1
    np.testing.assert_array_equal(shipped[0].tcp_poses,
                                  tasks.load_demo("kinematic_insertion").tcp_poses)
    recorded = tasks.run_demos({**config, "num_demos": 3})
    assert len(recorded) == 3
    np.testing.assert_array_equal(
        recorded[1].tcp_poses, tasks.record_demos("kinematic_insertion", 3, 3)[1].tcp_poses)

    shifted = Demonstration(tcp_poses=demo.tcp_poses + [0.01, 0, 0, 0, 0, 0, 0],
                            actions=demo.actions, recover_points=demo.recover_points)
    files = [str(shifted.save(tmp_path / "a.npz")), str(demo.save(tmp_path / "b.npz"))]
    loaded = tasks.run_demos({**config, "demo_files": files})
    np.testing.assert_array_equal(loaded[0].tcp_poses, shifted.tcp_poses)
    np.testing.assert_array_equal(loaded[1].tcp_poses, demo.tcp_poses)
