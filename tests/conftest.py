"""Fixtures shared by the test folders."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

#: A lab config (``autoserl train --robot``) for a Franka plug cell, run with ``--sim``.
FRANKA_CELL = """\
task = "plug_insertion"
robot = "franka"

[arm]
hostname = "172.16.0.2"
{gripper}
[episode]
home_pose = [0.5, 0.0, 0.25, 1.0, 0.0, 0.0, 0.0]
control_hz = 20.0
max_steps = {max_steps}
settle_time = 0.0

[reward]
mode = "region"
region_low = [-0.004, -0.004, -0.06]
region_high = [0.004, 0.004, -0.03]
"""


@pytest.fixture
def write_cell(tmp_path):
    """``write_cell(max_steps=20, gripper=None)`` writes the Franka cell config and returns its
    path; ``gripper="closed"`` adds a ``[gripper]`` table with that grasp."""

    def write(max_steps: int = 20, gripper: str | None = None):
        table = f'\n[gripper]\ngrasp = "{gripper}"\n' if gripper else ""
        path = tmp_path / "cell.toml"
        path.write_text(FRANKA_CELL.format(max_steps=max_steps, gripper=table))
        return path

    return write


@pytest.fixture(scope="session")
def kinematic_run(tmp_path_factory) -> Path:
    """A finished 300-step ``autoserl train`` run on the kinematic cell, trained once through
    the installed command for the tests that only read its checkpoint."""
    run = tmp_path_factory.mktemp("kinematic") / "run"
    subprocess.run([str(Path(sys.executable).parent / "autoserl"), "train", "--task",
                    "kinematic_insertion", "--run-dir", str(run), "--steps", "300",
                    "--eval-every", "0", "--learning-starts", "50", "--sac-batch-size", "32",
                    "--no-sac-compile", "--no-progress"],
                   check=True, capture_output=True, timeout=600)
    return run
