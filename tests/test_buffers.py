"""Replay, demo buffer and half/half sampler: ring semantics, masks, storage, key order."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from autoserl.demo import Demonstration
from autoserl.learner import Batch, DemoBuffer, MixedSampler, ObsSpec, ReplayBuffer, to_batch

QUAT = np.array([1.0, 0.0, 0.0, 0.0])


def make_obs(value: float, reverse: bool = False) -> dict:
    """A DESIGN.md state observation whose every entry is ``value`` (so a stored transition can
    be recognised); ``reverse`` builds the dicts in the opposite key order."""
    state = {"tcp_pose": np.full(7, value), "tcp_vel": np.full(6, value),
             "tcp_wrench": np.full(6, value), "gripper": np.full(1, value)}
    if reverse:
        state = dict(reversed(list(state.items())))
    return {"state": state}


SPEC = ObsSpec.from_observation(make_obs(0.0))


def fill(buf: ReplayBuffer, values, *, terminated_at=(), truncated_at=()) -> None:
    for v in values:
        buf.add(make_obs(v), np.full(6, v / 100.0), reward=v, next_obs=make_obs(v + 0.5),
                terminated=v in terminated_at, truncated=v in truncated_at)


def make_demo(n: int = 8, offset: float = 1000.0) -> Demonstration:
    poses = np.tile(np.concatenate([[0.0, 0.0, 0.1], QUAT]), (n, 1))
    poses[:, 2] -= 0.005 * np.arange(n)
    values = offset + np.arange(n + 1)
    obs = {"state": {k: np.stack([make_obs(v)["state"][k] for v in values])
                     for k in make_obs(0.0)["state"]}}
    return Demonstration(tcp_poses=poses, actions=np.full((n, 6), 0.1), recover_points=(1, n - 2),
                         observations=obs)


def stored_values(buf: ReplayBuffer) -> np.ndarray:
    return buf.stored_observations("state/tcp_pose")[:, 0]


# --- ring semantics --------------------------------------------------------------------------


def test_ring_wraps_and_overwrites_oldest():
    buf = ReplayBuffer(5, SPEC, 6)
    fill(buf, range(3))
    assert (buf.pos, buf.full, buf.size) == (3, False, 3)
    fill(buf, range(3, 7))
    assert (buf.pos, buf.full, len(buf)) == (2, True, 5)
    # slots 0 and 1 now hold transitions 5 and 6; 2..4 still hold 2..4
    np.testing.assert_array_equal(stored_values(buf), [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(buf._rewards, [5, 6, 2, 3, 4])
    np.testing.assert_allclose(buf._next_obs["state/gripper"][:, 0], [5.5, 6.5, 2.5, 3.5, 4.5])


def test_sample_draws_only_filled_slots():
    buf = ReplayBuffer(100, SPEC, 6, seed=0)
    fill(buf, range(4))
    batch = buf.sample(500)
    assert isinstance(batch, Batch)
    seen = set(batch.observations["state"]["tcp_pose"][:, 0].tolist())
    assert seen == {0.0, 1.0, 2.0, 3.0}
    assert batch.actions.dtype == torch.float32 and batch.actions.shape == (500, 6)
    assert batch.rewards.shape == batch.terminated.shape == batch.truncated.shape == (500,)
    # every field of a sampled row belongs to the same transition
    obs_v = batch.observations["state"]["tcp_vel"][:, 0]
    torch.testing.assert_close(batch.next_observations["state"]["tcp_wrench"][:, 0], obs_v + 0.5)
    torch.testing.assert_close(batch.rewards, obs_v)


def test_empty_buffer_refuses_to_sample():
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(10, SPEC, 6).sample(4)


def test_terminated_not_truncated_stops_bootstrap():
    buf = ReplayBuffer(10, SPEC, 6)
    fill(buf, [0.0, 1.0, 2.0], terminated_at=(1.0,), truncated_at=(2.0,))
    batch = to_batch(buf.gather(np.arange(3)))
    np.testing.assert_array_equal(batch.terminated.numpy(), [0, 1, 0])
    np.testing.assert_array_equal(batch.truncated.numpy(), [0, 0, 1])
    # the time limit is not terminal: the truncated transition keeps mask 1
    np.testing.assert_array_equal(batch.masks.numpy(), [1, 0, 1])


def test_add_rejects_a_different_layout():
    buf = ReplayBuffer(10, SPEC, 6)
    obs = make_obs(0.0)
    bad = {"state": {k: v for k, v in obs["state"].items() if k != "gripper"}}
    with pytest.raises(ValueError, match="missing.*gripper"):
        buf.add(bad, np.zeros(6), 0.0, obs, False)
    with pytest.raises(ValueError, match="action must have shape"):
        buf.add(obs, np.zeros(5), 0.0, obs, False)


def test_memory_check_refuses_impossible_capacity():
    images = {"state": {"tcp_pose": np.zeros(7)},
              "images": {"wrist_1": np.zeros((128, 128, 3), np.uint8)}}
    with pytest.raises(MemoryError, match="lower the capacity"):
        ReplayBuffer(10**9, ObsSpec.from_observation(images), 6)


def test_dict_key_order_does_not_matter():
    a, b = ReplayBuffer(4, SPEC, 6), ReplayBuffer(4, SPEC, 6)
    a.add(make_obs(3.0), np.zeros(6), 1.0, make_obs(4.0), False)
    b.add(make_obs(3.0, reverse=True), np.zeros(6), 1.0, make_obs(4.0, reverse=True), False)
    assert ObsSpec.from_observation(make_obs(0.0, reverse=True)) == SPEC
    for path in SPEC.paths:
        np.testing.assert_array_equal(a._obs[path], b._obs[path])
        np.testing.assert_array_equal(a._next_obs[path], b._next_obs[path])


# --- demo buffer and half/half sampling ------------------------------------------------------


def test_demo_buffer_starts_with_the_demo_and_keeps_it():
    demo = make_demo(8)
    buf = DemoBuffer.from_demonstrations(demo, capacity=12)
    assert buf.num_demo_transitions == 8 and len(buf) == 8
    np.testing.assert_array_equal(stored_values(buf), 1000 + np.arange(8))
    np.testing.assert_array_equal(buf.stored_observations("state/tcp_pose")[:, 0],
                                  demo.observations["state"]["tcp_pose"][:-1, 0])
    np.testing.assert_array_equal(buf._next_obs["state/tcp_pose"][:8, 0], 1001 + np.arange(8))
    np.testing.assert_array_equal(buf._terminated[:8], [0] * 7 + [1])  # demo succeeded at the end
    np.testing.assert_array_equal(buf._rewards[:8], [0] * 7 + [1])  # sparse reward when absent
    np.testing.assert_allclose(buf._actions[:8], 0.1)
    # intervention transitions fill the rest and then wrap around *after* the demo
    fill(buf, range(6))
    assert buf.full and buf.pos == 8 + (6 - 4)
    np.testing.assert_array_equal(stored_values(buf)[:8], 1000 + np.arange(8))
    np.testing.assert_array_equal(stored_values(buf)[8:], [4, 5, 2, 3])


def test_demo_buffer_from_several_demos_and_the_kinematic_demo():
    from benchmark.kinematic import record_demo

    real = record_demo()
    buf = DemoBuffer.from_demonstrations([real, real], capacity=1000)
    assert len(buf) == 2 * len(real)
    assert buf._terminated.sum() == 2 and buf._rewards.sum() == 2
    assert set(buf.obs_spec.state_keys) == {"gripper", "tcp_pose", "tcp_vel", "tcp_wrench"}


def test_demo_buffer_needs_observations_and_room():
    demo = make_demo(8)
    with pytest.raises(ValueError, match="must exceed"):
        DemoBuffer.from_demonstrations(demo, capacity=8)
    bare = Demonstration(tcp_poses=demo.tcp_poses, actions=demo.actions, recover_points=(1, 6))
    with pytest.raises(ValueError, match="no observations"):
        DemoBuffer.from_demonstrations(bare, capacity=100)


@pytest.mark.parametrize("fraction, n_demo", [(0.5, 128), (0.25, 64), (1.0, 256)])
def test_mixed_sampler_composition(fraction, n_demo):
    demo = DemoBuffer.from_demonstrations(make_demo(8), capacity=100, seed=1)
    replay = ReplayBuffer(100, SPEC, 6, seed=2)
    fill(replay, range(10))
    batch = MixedSampler(demo, replay, batch_size=256, demo_fraction=fraction)()
    v = batch.observations["state"]["tcp_pose"][:, 0]
    assert batch.size == 256
    assert bool((v[:n_demo] >= 1000).all()) and bool((v[n_demo:] < 1000).all())


def test_mixed_sampler_needs_replay_data():
    demo = DemoBuffer.from_demonstrations(make_demo(8), capacity=100)
    with pytest.raises(ValueError, match="replay buffer is empty"):
        MixedSampler(demo, ReplayBuffer(10, SPEC, 6))()


# --- storage ---------------------------------------------------------------------------------


def test_save_load_round_trip_continues_exactly(tmp_path):
    buf = DemoBuffer.from_demonstrations(make_demo(8), capacity=12, seed=3)
    fill(buf, range(7), terminated_at=(3,), truncated_at=(5,))
    buf.sample(5)  # advance the sampling generator
    path = buf.save(tmp_path / "demo_buffer")
    assert path.name == "demo_buffer.npz"
    loaded = DemoBuffer.load(path)
    assert (loaded.pos, loaded.full, loaded.capacity, loaded.wrap_to) == \
        (buf.pos, buf.full, buf.capacity, buf.wrap_to)
    for path_ in SPEC.paths:
        np.testing.assert_array_equal(loaded._obs[path_], buf._obs[path_])
        np.testing.assert_array_equal(loaded._next_obs[path_], buf._next_obs[path_])
    for name in ("_actions", "_rewards", "_terminated", "_truncated"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(buf, name))
    a, b = buf.sample(64), loaded.sample(64)  # same generator state → same draws
    torch.testing.assert_close(a.actions, b.actions)
    fill(buf, [50])
    fill(loaded, [50])
    assert loaded.pos == buf.pos


def test_load_refuses_foreign_or_mismatched_files(tmp_path):
    junk = tmp_path / "junk.npz"
    np.savez(junk, x=np.zeros(3))
    with pytest.raises(ValueError, match="header"):
        ReplayBuffer.load(junk)
    (tmp_path / "text.npz").write_text("not a zip")
    with pytest.raises(ValueError, match="not a readable"):
        ReplayBuffer.load(tmp_path / "text.npz")
    replay = ReplayBuffer(4, SPEC, 6)
    fill(replay, [1.0])
    path = replay.save(tmp_path / "replay.npz")
    with pytest.raises(ValueError, match="holds a ReplayBuffer"):
        DemoBuffer.load(path)


_WRITER = textwrap.dedent("""
    import sys, numpy as np
    from autoserl.learner import ObsSpec, ReplayBuffer
    spec = ObsSpec.from_observation({"state": {"x": np.zeros(2000)}})
    buf = ReplayBuffer(4000, spec, 6)
    obs = {"state": {"x": np.zeros(2000)}}
    for i in range(4000):
        buf.add(obs, np.zeros(6), 0.0, obs, False)
    i = 0
    while True:
        buf._rewards[:] = i
        buf.save(sys.argv[1])
        print(i, flush=True)
        i += 1
""")


def _kill_mid_save(path: Path, env: dict) -> bool:
    """Start the writer, SIGKILL it while its temporary file is being written; whether the kill
    landed there (SIGKILL skips the cleanup, so the temporary file is left behind)."""
    def temporary_files() -> set[Path]:
        return set(path.parent.glob(path.name + ".*.tmp"))

    left_before = temporary_files()  # by an earlier attempt's kill
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE,
                            text=True, env=env)
    try:
        assert proc.stdout is not None
        proc.stdout.readline()  # one complete save done
        deadline = time.monotonic() + 60
        while not temporary_files() - left_before:
            assert time.monotonic() < deadline, "the writer never started another save"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    return bool(temporary_files() - left_before)


def test_killed_save_never_leaves_a_broken_file(tmp_path):
    """SIGKILL a process while it rewrites a ~64 MB buffer file: what is left always loads."""
    path = tmp_path / "buffer.npz"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    # The kill can land just after a save's rename; then try again with a new writer.
    assert any(_kill_mid_save(path, env) for _ in range(5)), "no kill landed mid-save"
    loaded = ReplayBuffer.load(path)
    assert len(loaded) == 4000
    assert np.unique(loaded._rewards).size == 1  # one whole version, not a mixture
