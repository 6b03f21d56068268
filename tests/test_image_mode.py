"""Image observations on the CPU renderer: the UR5 cell's wrist cameras, and a training run of
the image-mode learner from end to end (``autoserl train --obs image``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import benchmark


def test_the_ur5_cell_gives_two_distinct_wrist_images():
    env = benchmark.make_env("tape_hanging", obs_mode="image", seed=0)
    try:
        obs, _ = env.reset()
        first = {k: v.copy() for k, v in obs["images"].items()}
        for _ in range(3):
            obs, *_ = env.step(np.array([0, 0, -1, 0, 0, 0], np.float32))
        assert env.observation_space.contains(obs)
        images = obs["images"]
        assert set(images) == {"wrist_1", "wrist_2"}
        for key, img in images.items():
            assert img.shape == (128, 128, 3) and img.dtype == np.uint8
            assert img.std() > 5, f"{key} is a blank frame"
            # the cameras ride on the wrist: the scene moves in them as the arm goes down
            assert np.abs(img.astype(int) - first[key]).mean() > 1.0
        assert np.abs(images["wrist_1"].astype(int) - images["wrist_2"]).mean() > 5
    finally:
        env.close()


@pytest.mark.slow
def test_autoserl_train_with_images_learns_from_the_wrist_cameras(tmp_path):
    from autoserl.checkpoint import load_checkpoint
    from autoserl.cli import main

    run = tmp_path / "run"
    assert main(["train", "--task", "plug_insertion", "--obs", "image", "--run-dir", str(run),
                 "--steps", "40", "--learning-starts", "20", "--eval-every", "0",
                 "--sac-batch-size", "8", "--no-sac-compile", "--no-progress"]) == 0
    config = json.loads((run / "run_config.json").read_text())
    assert config["sac"]["image_keys"] == ["wrist_1", "wrist_2"]
    state, demo_buffer, replay = load_checkpoint(run)
    assert state["step"] == 40 and replay.size == 40
    assert state["agent"]["num_updates"] > 0
    for buffer in (demo_buffer, replay):
        frames = buffer.stored_observations("images/wrist_1")
        assert frames.shape[1:] == (128, 128, 3) and frames.std() > 5
