"""The shared trainer on the kinematic cell: buffer routing, checkpoints and exact resume."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from autoserl.checkpoint import load_checkpoint
from autoserl.evaluation import EPISODE_COLUMNS, episode_seed
from autoserl.intervention import InterventionConfig
from autoserl.learner import SACConfig
from autoserl.machine import source_commit
from autoserl.trainer import TrainConfig, Trainer
from benchmark.kinematic import KinematicInsertionEnv, record_demo

BIN = Path(sys.executable).parent
JAM = (0.003, 0.0, 0.0)


@contextlib.contextmanager
def reaped(proc):
    """Kill ``proc`` if it still runs when the block ends: a failed assertion must not leave a
    100,000-step training run behind to slow every later test."""
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=60)


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


AUTOSERL = InterventionConfig()


def small_trainer(run_dir, steps, interventions=AUTOSERL, **train):
    env = KinematicInsertionEnv(start_offset=JAM)
    cfg = TrainConfig(total_steps=steps, **{"eval_every": 0, "progress": False, **train})
    return Trainer(env, record_demo(), run_dir, interventions=interventions,
                   sac=SACConfig(batch_size=32), config=cfg)


def test_a_checkpoint_swapped_in_while_it_is_read_is_read_whole(tmp_path, monkeypatch):
    # `autoserl eval` on a run still training: the run writes its next checkpoint between the
    # reader's state.pt and its buffers; what the reader returns must be one checkpoint
    from autoserl import checkpoint

    trainer = small_trainer(tmp_path, 120, learning_starts=10_000)
    trainer.run()  # its checkpoint: step 120, 120 transitions
    obs, _ = trainer.base_env.reset(seed=0)
    read_demo_buffer = checkpoint.DemoBuffer.load
    swaps = []

    def read_after_the_run_saved_again(path, **kwargs):
        if not swaps:
            trainer.replay_buffer.add(obs, np.zeros(6, np.float32), 0.0, obs, False)
            trainer.step += 1
            trainer.save()
            swaps.append(trainer.step)
        return read_demo_buffer(path, **kwargs)

    monkeypatch.setattr(checkpoint.DemoBuffer, "load", read_after_the_run_saved_again)
    state, _, replay = checkpoint.load_checkpoint(tmp_path)
    assert swaps == [121]
    assert state["step"] == 121 and replay.size == 121  # the new checkpoint whole, not a mix


def test_intervention_transitions_go_to_both_buffers(tmp_path):
    # learning_starts beyond the budget: a pure collection run, no updates
    trainer = small_trainer(tmp_path, 700, learning_starts=10_000)
    result = trainer.run()
    assert result.steps == 700 and trainer.agent.num_updates == 0
    episodes = read_csv(tmp_path / "episodes.csv")
    assert episodes and all(int(e["intervention_steps"]) > 0 for e in episodes)
    replay, demo_buf = trainer.replay_buffer, trainer.demo_buffer
    assert replay.size == 700
    n_demo = len(record_demo())
    added_to_demo = demo_buf.size - n_demo
    assert added_to_demo >= sum(int(e["intervention_steps"]) for e in episodes)
    # every transition added to the demo buffer is also in the replay buffer, same action
    demo_actions = demo_buf._actions[n_demo:demo_buf.size]
    replay_actions = replay._actions[:replay.size]
    replay_set = {a.tobytes() for a in replay_actions}
    assert all(a.tobytes() in replay_set for a in demo_actions)
    # and the replay buffer holds policy steps the demo buffer does not
    assert replay.size > added_to_demo
    # interventions.csv accounts for every intervention step of every episode, by kind
    segments = read_csv(tmp_path / "interventions.csv")
    n_poses = len(record_demo().tcp_poses)
    for e in episodes:
        mine = [r for r in segments if r["episode"] == e["episode"]]
        assert all(r["step"] == e["step"] for r in mine)
        for kind in ("window", "recovery"):
            assert sum(int(r["steps"]) for r in mine if r["kind"] == kind) == int(
                e[f"{kind}_steps"])
        assert sum(r["kind"] == "recovery" for r in mine) == int(e["recoveries"])
        for r in mine:
            assert 0 <= int(r["start"]) and int(r["start"]) + int(r["steps"]) <= int(e["length"])
            assert 0 <= int(r["demo_start"]) < n_poses and 0 <= int(r["demo_end"]) < n_poses
        recoveries = [r for r in mine if r["kind"] == "recovery"]
        assert all(r["started_by"] == "stagnation" for r in recoveries)
    # the run's curves render from its CSVs
    from autoserl.plots import evaluation_points, plot_run
    assert plot_run(tmp_path, tmp_path / "curves.png").stat().st_size > 10_000
    # screened and full evaluations share the axis as rates
    rows = [{"step": "1000", "successes": "1", "episodes": "20"},
            {"step": "4800", "successes": "16", "episodes": "50"}]
    assert evaluation_points(rows) == [(1000, 5.0, "1/20"), (4800, 32.0, "16/50")]


def test_intervention_steps_kept_out_of_the_demo_buffer_go_to_the_replay_buffer(tmp_path):
    # the ablation: the same collection run, intervention steps to the replay buffer only
    both = small_trainer(tmp_path / "both", 700, learning_starts=10_000)
    both.run()
    apart = small_trainer(tmp_path / "apart", 700, learning_starts=10_000,
                          interventions=InterventionConfig(demo_buffer=False))
    apart.run()
    episodes = read_csv(tmp_path / "apart" / "episodes.csv")
    assert sum(int(e["intervention_steps"]) for e in episodes) > 0  # they did intervene
    assert apart.demo_buffer.size == len(record_demo())
    np.testing.assert_array_equal(apart.demo_buffer._actions[:apart.demo_buffer.size],
                                  both.demo_buffer._actions[:len(record_demo())])
    # nothing else changes: with no updates, both runs collect the same steps
    assert apart.replay_buffer.size == both.replay_buffer.size == 700
    np.testing.assert_array_equal(apart.replay_buffer._actions[:700],
                                  both.replay_buffer._actions[:700])
    # the command line reaches it, and the run config records it
    from autoserl.cli import build_parser
    from autoserl.commands.train import _run_config

    config = _run_config(build_parser().parse_args([
        "train", "--task", "kinematic_insertion", "--run-dir", str(tmp_path / "cli"),
        "--no-iv-demo-buffer"]))
    assert config["interventions"]["demo_buffer"] is False


def test_truncation_is_not_terminal(tmp_path):
    trainer = small_trainer(tmp_path, 300, interventions=None, learning_starts=10_000)
    trainer.run()
    replay = trainer.replay_buffer
    assert replay._truncated[299] == 1.0 and replay._terminated[299] == 0.0
    batch_masks = 1.0 - replay._terminated[:300]
    assert batch_masks.min() == 1.0  # no success, so nothing stops the bootstrap


def test_serl_run_has_no_interventions_and_eval_never_intervenes(tmp_path):
    trainer = small_trainer(tmp_path, 120, interventions=None, learning_starts=60,
                            eval_episodes=2)
    trainer.run()
    assert trainer.controller is None
    assert trainer.demo_buffer.size == len(record_demo())
    result = trainer.run_evaluation()
    assert result.episodes == 2 and result.successes == 0  # an untrained policy jams


def test_curve_points_are_screened_and_the_last_evaluation_plays_every_episode(tmp_path):
    trainer = small_trainer(tmp_path, 700, interventions=None, learning_starts=10_000,
                            eval_every=200, eval_episodes=3, eval_screen=1)
    trainer.run()
    evaluations = read_csv(tmp_path / "evaluations.csv")
    assert [int(e["step"]) for e in evaluations] == [300, 600, 700]  # at episode ends, last
    # an untrained policy jams: each curve point stops after its one screened episode ...
    assert all(int(e["episodes"]) == 1 for e in evaluations[:-1])
    # ... and the run's final evaluation is the full protocol
    assert int(evaluations[-1]["episodes"]) == 3 and int(evaluations[-1]["successes"]) == 0
    # every episode played is a row of eval_episodes.csv, under its evaluation's step and index
    episodes = read_csv(tmp_path / "eval_episodes.csv")
    assert [(int(r["step"]), int(r["evaluation"]), int(r["episode"])) for r in episodes] == [
        (300, 0, 0), (600, 1, 0), (700, 2, 0), (700, 2, 1), (700, 2, 2)]
    assert [int(r["success"]) for r in episodes] == [0] * 5
    assert [int(r["length"]) for r in episodes] == [300] * 5  # each jams to the time limit
    # each evaluation plays fresh resets, fixed by its index (so any of them can be replayed,
    # test_autoserl_eval_replays_an_evaluation_with_either_policy), not by the run's episodes
    seeds = [int(r["seed"]) for r in episodes]
    assert len(set(seeds)) == 5
    assert seeds[2:] == [episode_seed(trainer.evaluation_seed(2), ep) for ep in range(3)]


def _train_cmd(run_dir, *extra):
    return [str(BIN / "autoserl"), "train", "--task", "kinematic_insertion", "--run-dir",
            str(run_dir), "--steps", "420", "--eval-every", "0", "--checkpoint-every", "150",
            "--learning-starts", "40", "--sac-batch-size", "32", "--no-progress",
            "--env-options", json.dumps({"start_offset": list(JAM)}), *extra]


def test_sigkill_then_resume_continues_exactly(tmp_path):
    """A run killed with SIGKILL and resumed ends in exactly the state of an uninterrupted run:
    same step count, buffers, intervention state, policy weights and episode and step logs."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    full, killed = tmp_path / "full", tmp_path / "killed"
    subprocess.run(_train_cmd(full, "--log-steps"), check=True, capture_output=True, env=env,
                   timeout=600)

    proc = subprocess.Popen(_train_cmd(killed, "--log-steps"), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=env)
    with reaped(proc):
        deadline = time.monotonic() + 300
        while not (killed / "checkpoint" / "state.pt").exists():
            assert proc.poll() is None, "the run ended before its first checkpoint"
            assert time.monotonic() < deadline
            time.sleep(0.05)
        time.sleep(0.5)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    state, demo_buf, replay = load_checkpoint(killed)
    step = state["step"]
    assert 150 <= step < 420
    assert replay.size == step  # the checkpoint is consistent with its step count
    rows = read_csv(killed / "episodes.csv")

    out = subprocess.run([str(BIN / "autoserl"), "train", "--run-dir", str(killed), "--resume",
                          "--no-progress"], capture_output=True, text=True, env=env,
                         timeout=600)
    assert out.returncode == 0, out.stderr
    assert f"resumed {killed} at step {step}" in out.stdout

    a, a_demo, a_replay = load_checkpoint(full)
    b, b_demo, b_replay = load_checkpoint(killed)
    assert a["step"] == b["step"] == 420
    assert a["intervention"] == b["intervention"]
    for name, tensor in a["agent"]["actor"].items():
        assert torch.equal(tensor, b["agent"]["actor"][name]), name
    assert a_replay.size == b_replay.size and a_demo.size == b_demo.size
    np.testing.assert_array_equal(a_replay._actions, b_replay._actions)
    strip = [{k: v for k, v in r.items() if k != "wall_time"}
             for r in read_csv(full / "episodes.csv")]
    again = [{k: v for k, v in r.items() if k != "wall_time"}
             for r in read_csv(killed / "episodes.csv")]
    assert strip == again  # no episode lost or logged twice
    assert read_csv(full / "interventions.csv") == read_csv(killed / "interventions.csv")
    assert len(rows) >= 1
    # the step log: one row per env step, none lost or repeated across the kill, and each
    # episode's rows say who acted on each of its steps
    steps = read_csv(killed / "steps.csv")
    assert steps == read_csv(full / "steps.csv")
    assert [int(r["step"]) for r in steps] == list(range(1, 421))
    for episode in strip:
        mine = [r for r in steps if r["episode"] == episode["episode"]]
        assert [int(r["t"]) for r in mine] == list(range(1, int(episode["length"]) + 1))
        assert sum(r["actor"] != "policy" for r in mine) == int(episode["intervention_steps"])
        assert {r["actor"] for r in mine} <= {"policy", "window", "recovery"}
    assert float(steps[0]["z"]) > 0.1  # the kinematic cell starts 15 cm above the face
    # each start and resume recorded the machine it ran on, at the step it started from
    starts = [json.loads(line) for line in (killed / "machine.jsonl").read_text().splitlines()]
    assert [e["step"] for e in starts] == [0, step]
    assert starts[1]["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert starts[1]["torch"] == torch.__version__ and starts[1]["cpu"]
    assert starts[1]["code"] == source_commit()  # this checkout's commit (tests/test_machine.py)


class _ResetSeeds(gym.Wrapper):
    """Records the seed of every reset."""

    def __init__(self, env):
        super().__init__(env)
        self.seeds: list[int | None] = []

    def reset(self, *, seed=None, options=None):
        self.seeds.append(seed)
        return self.env.reset(seed=seed, options=options)


def test_a_run_extended_past_its_steps_drops_only_the_episode_its_stop_cut(tmp_path):
    """``--steps N`` stops at step N, inside an episode; ``--resume --steps M`` cannot restore the
    env mid-episode, so it starts that episode again from its own reset seed. The cut episode's
    transitions stay in the buffers and nothing else is lost or repeated."""
    def trainer(steps):
        env = _ResetSeeds(KinematicInsertionEnv(start_offset=JAM))
        cfg = TrainConfig(total_steps=steps, eval_every=0, progress=False, learning_starts=50)
        return env, Trainer(env, record_demo(), tmp_path, interventions=AUTOSERL,
                            sac=SACConfig(batch_size=32), config=cfg)

    env, first = trainer(500)
    first.run()
    before = read_csv(tmp_path / "episodes.csv")
    ended = int(before[-1]["step"])
    assert ended < 500, "the stop must fall inside an episode for this test"
    cut = first.episode  # the index of the episode the stop cut
    assert env.seeds[-1] == episode_seed(first.config.seed, cut)

    env, second = trainer(700)
    assert second.resume() and second.step == 500 and second.episode == cut
    assert second.controller.training.episodes == cut  # the cut one never ended
    _, _, replay = load_checkpoint(tmp_path)
    assert replay.size == 500  # with the cut episode's 500 - ended transitions
    second.run()
    assert env.seeds[0] == episode_seed(second.config.seed, cut)  # that episode again
    after = read_csv(tmp_path / "episodes.csv")
    assert after[:len(before)] == before
    first_new = after[len(before)]
    assert int(first_new["episode"]) == cut + 1
    assert int(first_new["step"]) - int(first_new["length"]) == 500
    assert second.replay_buffer.size == second.step == 700


def test_sigterm_stops_and_checkpoints(tmp_path):
    run_dir = tmp_path / "run"
    cmd = _train_cmd(run_dir)
    cmd[cmd.index("--steps") + 1] = "100000"
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    with reaped(proc):
        deadline = time.monotonic() + 300
        while not (run_dir / "episodes.csv").exists() or not read_csv(run_dir / "episodes.csv"):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in out
    state, _, replay = load_checkpoint(run_dir)
    assert replay.size == state["step"] > 0


def test_async_learner_updates_beside_the_env_and_checkpoints(tmp_path):
    trainer = small_trainer(tmp_path, 300, learning_starts=50, async_learner=True,
                            sync_every=25, checkpoint_every=100)
    result = trainer.run()
    assert result.steps == 300 and trainer.replay_buffer.size == 300
    # the learner kept pace (the env waits once it lags by more than sync_every steps) ...
    learner_steps = trainer.agent.num_updates // trainer.sac_config.critic_actor_ratio
    assert 250 - 25 <= learner_steps <= 250
    # ... and the checkpoint it paused for is consistent
    state, _, replay = load_checkpoint(tmp_path)
    assert state["step"] == 300 and replay.size == 300


class SlowStep:
    """Wraps an env so each step takes ``seconds`` (a 10 Hz robot's pace, shortened); with
    ``until``, the ``last``-th step also waits, up to ``patience`` seconds, until ``until()``
    holds: a robot's clock that does not assume how fast a loaded machine runs the learner."""

    def __init__(self, env, seconds, until=None, last=None, patience=120.0):
        self.env, self.seconds, self.steps = env, seconds, 0
        self.until, self.last, self.patience = until, last, patience

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, action):
        time.sleep(self.seconds)
        self.steps += 1
        if self.until is not None and self.steps == self.last:
            deadline = time.monotonic() + self.patience
            while not self.until() and time.monotonic() < deadline:
                time.sleep(0.01)
        return self.env.step(action)


def test_a_free_learner_updates_past_the_paced_ratio_while_the_env_waits_on_time(tmp_path):
    """Paced, 200 steps past learning_starts allow 200 learner steps, however long the env
    waits; free, the learner keeps updating while the env waits (what it does beside a robot)."""
    steps, starts = 250, 50
    runs = {}
    for free in (False, True):
        trainer = small_trainer(tmp_path / str(free), steps, learning_starts=starts,
                                async_learner=True, sync_every=25, free_learner=free)
        agent, ratio = trainer.agent, trainer.sac_config.critic_actor_ratio

        def past_the_paced_ratio(agent=agent, ratio=ratio):
            return agent.num_updates // ratio > steps - starts

        # the paced run's last step waits 2 s, the free run's until it is past the ratio
        trainer.env = SlowStep(trainer.env, 0.02, until=past_the_paced_ratio, last=steps,
                               patience=120.0 if free else 2.0)
        assert trainer.run().steps == steps
        runs[free] = agent.num_updates // ratio
    assert runs[False] <= steps - starts
    assert runs[True] > steps - starts, runs


def test_resume_refuses_a_different_method(tmp_path):
    trainer = small_trainer(tmp_path, 50, learning_starts=10_000)
    trainer.run()
    other = small_trainer(tmp_path, 50, interventions=None)
    with pytest.raises(ValueError, match="written by a run with interventions"):
        other.resume()


def test_the_command_line_sets_optional_fields_such_as_serls_critic_subsample(tmp_path):
    """SERL's REDQ critic (10 critics, the minimum of a random 2) is a named SAC config; its
    ``int | None`` subsample field must be reachable from ``autoserl train`` like any other."""
    from autoserl.cli import build_parser
    from autoserl.commands.train import _run_config

    args = build_parser().parse_args([
        "train", "--task", "kinematic_insertion", "--run-dir", str(tmp_path / "run"),
        "--sac-critic-ensemble-size", "10", "--sac-critic-subsample-size", "2",
        "--sac-target-entropy", "-2.5"])
    sac = SACConfig.from_dict(_run_config(args)["sac"])
    assert (sac.critic_ensemble_size, sac.critic_subsample_size) == (10, 2)
    assert sac.target_entropy == -2.5
    defaults = _run_config(build_parser().parse_args([
        "train", "--task", "kinematic_insertion", "--run-dir", str(tmp_path / "other")]))
    assert SACConfig.from_dict(defaults["sac"]).critic_subsample_size is None


class _SignalAt(gym.Wrapper):
    """SIGTERM arrives during the env's ``at``-th step, inside a destructor if
    ``in_destructor`` (as it did in SAPIEN's ``Scene.__del__`` during a reset)."""

    def __init__(self, env, at: int, in_destructor: bool):
        super().__init__(env)
        self.at, self.in_destructor, self.steps = at, in_destructor, 0

    def step(self, action):
        self.steps += 1
        if self.steps == self.at:
            if self.in_destructor:
                _SignalledDestructor()  # collected at once: its handler raises in __del__
            else:
                signal.raise_signal(signal.SIGTERM)
        return self.env.step(action)


class _SignalledDestructor:
    def __del__(self):
        signal.raise_signal(signal.SIGTERM)


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the point
def test_a_signal_swallowed_by_a_destructor_still_stops_the_run(tmp_path):
    env = _SignalAt(KinematicInsertionEnv(start_offset=JAM), at=40, in_destructor=True)
    trainer = Trainer(env, record_demo(), tmp_path, interventions=AUTOSERL,
                      sac=SACConfig(batch_size=32),
                      config=TrainConfig(total_steps=200, eval_every=0, progress=False,
                                         learning_starts=10_000))
    previous = signal.getsignal(signal.SIGTERM)
    result = trainer.run()
    assert result.interrupted and trainer.step == 40
    assert load_checkpoint(tmp_path)[0]["step"] == 40
    assert signal.getsignal(signal.SIGTERM) is previous


def _evaluating_trainer(run_dir, eval_env):
    """400 steps, an evaluation of 2 episodes every 100, no learning: a fast run whose
    evaluations a signal can cut."""
    return Trainer(KinematicInsertionEnv(start_offset=JAM), record_demo(), run_dir,
                   interventions=AUTOSERL, sac=SACConfig(batch_size=32), eval_env=eval_env,
                   config=TrainConfig(total_steps=400, eval_every=100, eval_episodes=2,
                                      progress=False, learning_starts=10_000))


def test_an_evaluation_cut_by_a_signal_is_played_when_the_run_resumes(tmp_path):
    first = _evaluating_trainer(tmp_path, _SignalAt(KinematicInsertionEnv(), at=5,
                                                    in_destructor=False))
    assert first.run().interrupted and first.evaluations == []
    cut_at = first.step  # the episode end past step 100 that started the evaluation
    assert cut_at >= 100 and load_checkpoint(tmp_path)[0]["step"] == cut_at
    resumed = _evaluating_trainer(tmp_path, KinematicInsertionEnv())
    assert resumed.resume()
    resumed.run()
    steps = [row["step"] for row in resumed.evaluations]
    assert steps[0] == cut_at and len(steps) == len(set(steps))
    assert [int(r["step"]) for r in read_csv(tmp_path / "evaluations.csv")] == steps
    # the cut evaluation wrote no episode rows: each evaluation's two episodes appear once
    rows = [(int(r["step"]), int(r["evaluation"]), int(r["episode"]))
            for r in read_csv(tmp_path / "eval_episodes.csv")]
    assert rows == [(step, i, ep) for i, step in enumerate(steps) for ep in range(2)]


def test_an_evaluation_played_after_the_checkpoint_at_its_step_is_not_logged_twice(tmp_path):
    """A run resumed into the evaluation a signal cut short plays it at the checkpoint's own
    step; killed before its next checkpoint, it leaves that evaluation's rows behind. The next
    resume plays the evaluation again, and its rows appear once."""
    first = _evaluating_trainer(tmp_path, _SignalAt(KinematicInsertionEnv(), at=5,
                                                    in_destructor=False))
    assert first.run().interrupted
    cut_at = first.step
    # what the killed resume left: the replayed evaluation's rows at the checkpoint's step
    with open(tmp_path / "evaluations.csv", "a", newline="") as fh:
        fh.write(f"{cut_at},{first.episode},0,2,0.0,300.0,1.0,0,,0.0,0.0\n")
    with open(tmp_path / "eval_episodes.csv", "a", newline="") as fh:
        fh.writelines(f"{cut_at},0,{ep},1,0,300,0.0,,,0,,0,0.0,0.0\n" for ep in range(2))
    resumed = _evaluating_trainer(tmp_path, KinematicInsertionEnv())
    assert resumed.resume()
    assert read_csv(tmp_path / "evaluations.csv") == []  # the checkpoint has no evaluation
    resumed.run()
    steps = [int(r["step"]) for r in read_csv(tmp_path / "evaluations.csv")]
    assert steps[0] == cut_at and steps == [row["step"] for row in resumed.evaluations]
    rows = [(int(r["step"]), int(r["evaluation"]))
            for r in read_csv(tmp_path / "eval_episodes.csv")]
    assert rows == [(step, i) for i, step in enumerate(steps) for _ in range(2)]


def test_a_signal_during_a_checkpoint_write_takes_effect_once_it_is_written(tmp_path,
                                                                            monkeypatch):
    """SIGTERM inside ``torch.save`` broke the archive and ended the run as a fault; now the
    write completes and the interrupt follows it."""
    import autoserl.trainer as trainer_module

    trainer = small_trainer(tmp_path, 60, learning_starts=10_000)
    trainer.run()
    write = trainer_module.save_checkpoint

    def signalled_write(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)  # arrives mid-write ...
        time.sleep(0.05)  # ... its handler runs here
        return write(*args, **kwargs)

    monkeypatch.setattr(trainer_module, "save_checkpoint", signalled_write)
    previous = signal.signal(signal.SIGTERM, trainer_module.StopSignal())
    try:
        trainer.step = 61  # a state the earlier checkpoint does not hold
        with pytest.raises(KeyboardInterrupt):
            trainer.save()
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert load_checkpoint(tmp_path)[0]["step"] == 61
    assert signal.getsignal(signal.SIGTERM) is previous


def test_a_sampled_evaluation_draws_from_its_own_seeded_generator(tmp_path):
    """``eval_policy="sampled"`` (the authors' and HIL-SERL's evaluation) samples the policy
    with a generator seeded by the evaluation: it repeats, and training's draws stay as they
    would be with the deterministic evaluation."""
    trainer = small_trainer(tmp_path, 10, eval_policy="sampled")
    obs, _ = trainer.eval_env.reset(seed=0)
    before = trainer.agent.generator.get_state()
    first = [trainer.evaluation_policy(7)(obs) for _ in range(2)]
    policy = trainer.evaluation_policy(7)
    draws = [policy(obs) for _ in range(3)]
    other = trainer.evaluation_policy(8)(obs)
    assert np.array_equal(first[0], first[1]) and np.array_equal(draws[0], first[0])
    assert not np.array_equal(draws[0], draws[1])  # each step draws anew
    assert not np.array_equal(other, draws[0])
    mean = trainer.policy(obs)
    assert all(not np.allclose(d, mean) for d in draws)
    assert torch.equal(trainer.agent.generator.get_state(), before)
    trainer.run_evaluation()
    assert torch.equal(trainer.agent.generator.get_state(), before)

    deterministic = small_trainer(tmp_path / "det", 10)
    assert deterministic.config.eval_policy == "deterministic"
    assert deterministic.evaluation_policy(7) == deterministic.policy
    with pytest.raises(ValueError, match=r"eval_policy must be one of \('deterministic', "
                                         r"'sampled'\), got 'mean'"):
        TrainConfig(eval_policy="mean")


def test_autoserl_eval_replays_an_evaluation_with_either_policy(tmp_path, capsys):
    from autoserl.cli import main

    run = tmp_path / "run"
    assert main(["train", "--task", "kinematic_insertion", "--run-dir", str(run), "--steps",
                 "320", "--eval-every", "200", "--eval-episodes", "2", "--eval-policy",
                 "sampled", "--learning-starts", "40", "--sac-batch-size", "32",
                 "--no-progress", "--env-options", json.dumps({"start_offset": list(JAM)})]) == 0
    assert json.loads((run / "run_config.json").read_text())["train"]["eval_policy"] == "sampled"
    evaluations = read_csv(run / "evaluations.csv")
    assert len(evaluations) == 2  # at the episode end past step 200, and the run's last
    capsys.readouterr()
    # as if the run were still training: a row logged past its last checkpoint, in a file its
    # process holds open; evaluating the checkpoint must neither drop the row nor swap the file
    with open(run / "episodes.csv", "a") as fh:
        fh.write("999,99,0.0,300,0,0,0,0,0,1,1.0,0\n")
    logs = {name: ((run / name).read_bytes(), (run / name).stat().st_ino)
            for name in ("episodes.csv", "learner.csv", "interventions.csv", "evaluations.csv",
                         "eval_episodes.csv")}
    table = tmp_path / "eval0.csv"
    assert main(["eval", str(run), "--episodes", "2", "--index", "0",
                 "--episodes-csv", str(table)]) == 0
    assert {name: ((run / name).read_bytes(), (run / name).stat().st_ino)
            for name in logs} == logs
    out = capsys.readouterr().out
    assert "sampled policy): 0/2 successes" in out
    replayed = read_csv(table)
    # the replay played evaluation 0's resets, and names both failures
    logged = [r for r in read_csv(run / "eval_episodes.csv") if r["evaluation"] == "0"]
    assert [r["seed"] for r in replayed] == [r["seed"] for r in logged] and len(logged) == 2
    assert list(replayed[0]) == list(EPISODE_COLUMNS)
    assert f"failed episodes:\n  episode 0 (reset seed {replayed[0]['seed']}): 300 steps" in out
    assert f"  episode 1 (reset seed {replayed[1]['seed']}): 300 steps" in out
    assert f"2 episodes written to {table}" in out
    assert main(["eval", str(run), "--episodes", "1", "--policy", "deterministic"]) == 0
    assert "deterministic policy): 0/1" in capsys.readouterr().out
    # the same resets in another cell: every episode starts elsewhere, the run's files stay
    config_before = (run / "run_config.json").read_text()
    moved = tmp_path / "eval0_moved.csv"
    assert main(["eval", str(run), "--episodes", "2", "--index", "0", "--episodes-csv",
                 str(moved), "--env-options", json.dumps({"start_offset": [0.0, 0.02, 0.0]})]) == 0
    assert ('sampled policy, env options {"start_offset": [0.0, 0.02, 0.0]}): 0/2'
            in capsys.readouterr().out)
    elsewhere = read_csv(moved)
    assert [r["seed"] for r in elsewhere] == [r["seed"] for r in replayed]
    from autoserl.commands.train import _trainer_at_checkpoint

    moved_trainer, _ = _trainer_at_checkpoint(run, {"start_offset": [0.0, 0.02, 0.0]})
    assert np.allclose(moved_trainer.eval_env.unwrapped.start_offset, [0.0, 0.02, 0.0])
    assert moved_trainer.step == 320
    assert (run / "run_config.json").read_text() == config_before
    assert main(["eval", str(run), "--episodes", "1", "--env-options",
                 json.dumps({"bogus": 1})]) == 2
    assert "unknown option 'bogus'; valid options: config, start_offset" in capsys.readouterr().err
    assert main(["eval", str(run), "--index", "2"]) == 2
    assert "--index 2: the run has 2 evaluations, so pass 0 to 1" in capsys.readouterr().err
