"""The robot commands' mistakes get one clear line each (exit 2), and nothing moves."""

from __future__ import annotations

import numpy as np
import pytest

from autoserl.cli import main
from autoserl.demo import Demonstration


@pytest.fixture
def cell(write_cell):
    return write_cell(max_steps=20)


def demo_file(path, scale=(0.01, 0.06)):
    n = 6
    Demonstration(np.tile([0.5, 0.0, 0.25, 1, 0, 0, 0], (n, 1)),
                  np.tile([0, 0, -0.5, 0, 0, 0], (n, 1)), (1, 3), action_scale=scale).save(path)
    return path


@pytest.mark.parametrize("argv,message", [
    (["record-demo", "--robot", "{cell}", "--sim", "-o", "{existing}"], "exists; pass --force"),
    (["record-demo", "--robot", "{cell}", "--sim", "--rp0", "3", "-o", "{new}"],
     "both --rp0 and --rp1"),
    (["replay-demo", "--robot", "{cell}", "--sim", "{other_scale}", "--yes"],
     "recorded with action scale"),
    (["train", "--sim", "--run-dir", "{run}"], "--sim rehearses a lab robot"),
    (["train", "--robot", "{cell}", "--sim", "--run-dir", "{run}"], "--demo PATH"),
    (["record-demo", "--robot", "{missing}", "--sim", "-o", "{new}"], "not found"),
])
def test_mistakes_name_the_fix(cell, tmp_path, capsys, argv, message):
    paths = {"cell": cell, "existing": demo_file(tmp_path / "old.npz"),
             "other_scale": demo_file(tmp_path / "ur5.npz", scale=(0.005, 0.05)),
             "new": tmp_path / "new.npz", "run": tmp_path / "run",
             "missing": tmp_path / "nope.toml"}
    assert main([a.format(**paths) for a in argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "new.npz").exists()


def test_replay_without_a_terminal_asks_for_yes(cell, tmp_path, capsys, monkeypatch):
    demo = demo_file(tmp_path / "demo.npz")
    monkeypatch.setattr("sys.stdin.isatty", lambda: False, raising=False)
    assert main(["replay-demo", "--robot", str(cell), "--sim", str(demo), "--quiet"]) == 2
    assert "pass --yes" in capsys.readouterr().err
    assert Demonstration.load(demo).recover_points == (1, 3)  # untouched


def test_a_robot_run_lets_its_learner_run_free_unless_told_otherwise(cell, tmp_path):
    """A robot's budget is time: the learner thread updates as fast as it can (SERL's learner)
    instead of idling between 10 Hz steps at one learner step per env step."""
    from autoserl.cli import build_parser
    from autoserl.commands.train import _run_config
    from autoserl.trainer import TrainConfig

    demo = demo_file(tmp_path / "demo.npz")
    base = ["train", "--robot", str(cell), "--sim", "--demo", str(demo)]
    robot = _run_config(build_parser().parse_args(base + ["--run-dir", str(tmp_path / "a")]))
    assert robot["train"]["async_learner"] and robot["train"]["free_learner"]
    paced = _run_config(build_parser().parse_args(
        base + ["--run-dir", str(tmp_path / "b"), "--no-free-learner"]))
    assert paced["train"]["async_learner"] and not paced["train"]["free_learner"]
    sim = _run_config(build_parser().parse_args(
        ["train", "--task", "kinematic_insertion", "--run-dir", str(tmp_path / "c")]))
    assert not sim["train"]["free_learner"]  # a simulated run keeps its pacing
    with pytest.raises(ValueError, match="free_learner needs a learner beside the env loop"):
        TrainConfig(free_learner=True)


def test_a_demonstration_that_ends_without_success_is_one_line_and_saves_nothing(
        cell, tmp_path, capsys):
    six_steps_down = demo_file(tmp_path / "old.npz")  # stops short of the socket
    new = tmp_path / "new.npz"
    assert main(["record-demo", "--robot", str(cell), "--sim", "--teleop-actions",
                 str(six_steps_down), "-o", str(new)]) == 1
    assert capsys.readouterr().err.splitlines() == [
        "autoserl: DemoAborted: the demonstration ended without success after 20 recorded steps"]
    assert not new.exists()


def test_an_arm_lost_mid_replay_stops_it_and_ends_in_one_line(cell, tmp_path, capsys,
                                                               monkeypatch):
    import real.build
    from real.fakes import ArmFault

    arms, make_sim_drivers = [], real.build.make_sim_drivers

    def drivers_whose_arm_drops_the_link(config):
        drivers = make_sim_drivers(config)
        drivers.arm.inject(ArmFault("disconnect", method="move_to", after_calls=3))
        arms.append(drivers.arm)
        return drivers

    monkeypatch.setattr(real.build, "make_sim_drivers", drivers_whose_arm_drops_the_link)
    demo = demo_file(tmp_path / "demo.npz")
    assert main(["replay-demo", "--robot", str(cell), "--sim", "--yes", "--quiet",
                 str(demo)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err == ["autoserl: ConnectionLost: sim arm: connection lost during move_to "
                   "(injected)"]
    (arm,) = arms
    assert arm.stop_times and arm.stop_times[0] >= arm.fault_log[0][0] and not arm.moving
    assert Demonstration.load(demo).recover_points == (1, 3)  # untouched


def test_a_missing_driver_package_is_one_line_with_the_install_command(capsys):
    import argparse

    from autoserl.cli_base import run
    from real.interfaces import require_package

    parser = argparse.ArgumentParser(prog="autoserl")
    parser.set_defaults(func=lambda args: require_package("autoserl_no_such_sdk", "no-such-sdk"))
    assert run(parser, []) == 1
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("autoserl: MissingDriverPackage: this driver needs the Python "
                           "package 'no-such-sdk'")
    assert line.endswith("Install it with: pip install no-such-sdk  (or: pip install "
                         "'autoserl[robots]')")
