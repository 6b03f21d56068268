"""The one training loop: collect, store, update, evaluate — for any env keeping the contract.

The same :class:`Trainer` drives a simulated task or the real robot: it only needs a gymnasium
env with DESIGN.md's dict observations, 6-D normalized actions and ``info["success"]``. With an
:class:`~autoserl.intervention.InterventionConfig` it runs AutoSERL (the env is wrapped by the
intervention wrapper); with ``interventions=None`` it is SERL.

What goes where (DESIGN.md): policy transitions go to the replay buffer; intervention transitions,
stored with the executed action, go to both buffers; a 300-step truncation is not terminal.

Checkpoints (policy, optimizers, buffers, intervention state including termination, counters,
random generators) are written every ``checkpoint_every`` steps at the next episode end, at the end
of the run, on Ctrl-C and after any fault (once the robot has been stopped); :meth:`Trainer.resume`
continues with the same step count, buffers and intervention state. Each episode resets with a
seed derived from ``(seed, episode)``. A checkpoint written inside an episode (the end of the
run, Ctrl-C) keeps that episode's transitions, but the env cannot be restored mid-episode: the
resumed run starts that episode again from its reset seed, and it is never logged as ended.

The learner runs inline (the default, reproducible), in a background thread
(``async_learner``), or in another process on Ray (``ray_address``; :mod:`autoserl.distributed`).
"""

from __future__ import annotations

import contextlib
import csv
import logging
import signal
import threading
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch

from autoserl import machine
from autoserl.actor_learner import Learner, ThreadLearner
from autoserl.atomic import atomic_write_csv
from autoserl.checkpoint import find_checkpoint, load_checkpoint, save_checkpoint
from autoserl.demo import Demonstration
from autoserl.evaluation import (
    EPISODE_COLUMNS,
    EVAL_POLICIES,
    EvalResult,
    episode_seed,
    evaluate,
    rounded,
)
from autoserl.intervention import AutoIntervention, InterventionConfig, InterventionWrapper
from autoserl.intervention.segments import SegmentRecorder
from autoserl.learner import DemoBuffer, MixedSampler, ReplayBuffer, SACAgent, SACConfig
from autoserl.learner.sac import metrics_to_floats
from autoserl.learner.spec import ObsSpec
from autoserl.planning.base import Planner

log = logging.getLogger(__name__)


@dataclass
class TrainConfig:
    """Budget and bookkeeping of one training run.

    Args:
        total_steps: env steps to collect (8 real minutes at 10 Hz ≈ 4,800).
        learning_starts: env steps before the first update, so the replay half of a batch has
            something to draw from.
        updates_per_step: learner steps per env step (each does the SAC config's
            critic-to-actor ratio of gradient updates).
        eval_every: evaluate (interventions off) every this many env steps; 0 disables.
        eval_episodes: episodes per evaluation (the paper's protocol: 50).
        eval_screen: 0, or the screen of the evaluations during training (not the last one):
            after this many episodes an evaluation stops unless all succeeded, so a curve point
            of a failing policy costs ``eval_screen`` episodes and a ``50/50`` is still
            measured on 50 (:func:`autoserl.evaluation.evaluate`). The evaluation at the end of
            the run always plays ``eval_episodes``.
        eval_policy: how the evaluated policy acts: ``"deterministic"`` plays ``tanh(μ)``
            (SERL's simulated evaluation, and every result recorded in ``docs/results`` before
            this option existed); ``"sampled"`` draws from the policy, as the authors' AutoSERL
            code and HIL-SERL evaluate (``sample_actions(argmax=False)``), with a generator
            seeded by the evaluation, so it repeats and leaves training's draws alone.
        checkpoint_every: write a checkpoint at the first episode end past every multiple.
        buffer_capacity: transitions each buffer holds.
        seed: seeds the agent, the buffers and every episode's reset.
        log_every: write learner metrics every this many env steps.
        log_steps: also write ``steps.csv``, one row per env step: who acted (the policy, the
            window or the recovery), the reward, the TCP position read, and the env's
            ``contact_force``, ``progress``, ``lateral_offset``, ``clutter_contact``,
            ``position_clipped`` and ``penetration`` where it reports them — where a training
            episode went, step by step. Off by default (a row per step).
        progress: show a progress bar.
        async_learner: run the learner in a background thread while the env steps (SERL's
            actor/learner split inside one process): the env never waits for an update, which
            is what a 10 Hz robot needs. It does not speed up a simulated run: the two threads
            share one interpreter lock and the learner keeps under half its rate
            (``python -m benchmark.speed_concurrency``; a plug run took 291 s against the
            synchronous loop's 243 s on 2 CPUs, README). The actor acts with a copy of the
            policy refreshed every ``sync_every`` steps. Not bit-for-bit reproducible; the
            default synchronous loop is.
        sync_every: env steps between policy refreshes in ``async_learner`` mode (SERL: 50).
        free_learner: with ``async_learner`` or ``ray_address`` only: once ``learning_starts``
            transitions are in, the learner updates as fast as it can (SERL's and HIL-SERL's
            learner, which never waits for data) instead of at most ``updates_per_step``
            learner steps per env step. A robot run turns it on by default: its budget is
            time, and a paced learner would idle between 10 Hz steps (this learner makes 113
            learner steps/s on 2 CPUs, ``python -m autoserl.learner.bench``: ~11 per robot
            step). Simulated runs keep the pacing, which makes them reproducible.
        learner_threads: torch threads of the learner (0 keeps torch's default).
        ray_address: run the learner in a separate process on Ray — an existing cluster's
            address, or ``"local"`` to start a local instance (:mod:`autoserl.distributed`);
            ``None`` keeps everything in this process.
        learner_gpus: GPUs the Ray learner asks for (0: it runs on a CPU node).
        learner_timeout: seconds a Ray learner may leave a call unanswered before the actor
            holds the robot and waits.
        learner_wait: seconds the actor waits for an unreachable learner before it stops the
            run (stop the robot, save, raise :class:`~autoserl.distributed.LearnerUnreachable`).
    """

    total_steps: int = 5_000
    learning_starts: int = 100
    updates_per_step: int = 1
    eval_every: int = 1_000
    eval_episodes: int = 50
    eval_screen: int = 0
    eval_policy: str = "deterministic"
    checkpoint_every: int = 1_000
    buffer_capacity: int = 100_000
    seed: int = 40
    log_every: int = 100
    log_steps: bool = False
    progress: bool = True
    async_learner: bool = False
    sync_every: int = 50
    free_learner: bool = False
    learner_threads: int = 0
    ray_address: str | None = None
    learner_gpus: float = 0.0
    learner_timeout: float = 5.0
    learner_wait: float = 300.0

    def __post_init__(self) -> None:
        for name in ("total_steps", "eval_episodes", "checkpoint_every", "buffer_capacity",
                     "log_every", "updates_per_step", "sync_every"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not 0 <= int(self.eval_screen) <= int(self.eval_episodes):
            raise ValueError(f"TrainConfig.eval_screen must be between 0 and eval_episodes "
                             f"({self.eval_episodes}), got {self.eval_screen}")
        if self.eval_policy not in EVAL_POLICIES:
            raise ValueError(f"TrainConfig.eval_policy must be one of {EVAL_POLICIES}, got "
                             f"{self.eval_policy!r}")
        for name in ("learning_starts", "eval_every"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"TrainConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.free_learner and not (self.async_learner or self.ray_address):
            raise ValueError("TrainConfig.free_learner needs a learner beside the env loop: "
                             "set async_learner (--async-learner) or ray_address (--ray)")
        if self.learner_gpus < 0 or self.learner_timeout <= 0 or self.learner_wait <= 0:
            raise ValueError("TrainConfig: learner_gpus must be >= 0 and learner_timeout, "
                             "learner_wait > 0")


@dataclass
class TrainResult:
    steps: int
    episodes: int
    evaluations: list[dict] = field(default_factory=list)
    terminated_at_step: int | None = None
    interrupted: bool = False
    wall_time: float = 0.0


class CsvLog:
    """Append-only CSV with a fixed header (a resumed run appends to the same file)."""

    def __init__(self, path: Path, fields: Sequence[str]):
        self.path, self.fields = path, list(fields)
        new = not path.exists() or path.stat().st_size == 0
        if not new:  # a run resumed from a file with an older header keeps its columns
            with open(path, newline="") as fh:
                self.fields = next(csv.reader(fh), None) or self.fields
        self._fh = open(path, "a", newline="")
        self._writer = csv.DictWriter(self._fh, fieldnames=self.fields, extrasaction="ignore")
        if new:
            self._writer.writeheader()

    def write(self, row: dict) -> None:
        self._writer.writerow(row)
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


def _truncate_csv(path: Path, last_step: int, keep_last_step: bool = True) -> None:
    """Drop rows logged after the checkpoint a run resumes from (they will be logged again):
    rows past ``last_step``, and those at it too unless ``keep_last_step``."""
    if not path.is_file():
        return
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
        fieldnames = rows and list(rows[0].keys())
    if not rows:
        return
    keep = [r for r in rows if int(float(r["step"])) < last_step + keep_last_step]
    atomic_write_csv(path, fieldnames, keep)


def _step_row(step: int, episode: int, t: int, reward: float, obs: Any, info: dict) -> dict:
    """One row of ``steps.csv``; an env that reports no such reading leaves its cell empty."""
    state = obs.get("state", {}) if isinstance(obs, Mapping) else {}
    pose = state.get("tcp_pose") if isinstance(state, Mapping) else None
    x, y, z = (round(float(v), 5) for v in pose[:3]) if pose is not None else ("", "", "")
    kind = info.get("intervention", "none")
    row = {"step": step, "episode": episode, "t": t, "reward": float(reward),
           "actor": "policy" if kind == "none" else kind, "x": x, "y": y, "z": z}
    for key, digits in (("contact_force", 2), ("progress", 5), ("lateral_offset", 5),
                        ("penetration", 5)):
        row[key] = round(float(info[key]), digits) if key in info else ""
    for key in ("clutter_contact", "position_clipped"):
        row[key] = int(bool(info[key])) if key in info else ""
    return row


def _tensorboard(run_dir: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is optional: CSVs are always written
        return None
    return SummaryWriter(str(run_dir / "tensorboard"))


EPISODE_FIELDS = ["step", "episode", "return", "length", "success", "window_steps",
                  "recovery_steps", "intervention_steps", "recoveries", "interventions_active",
                  "wall_time", "clutter_contacts"]
EVAL_FIELDS = ["step", "episode", "successes", "episodes", "success_rate", "mean_length",
               "wall_time", "mean_clutter_contacts", "mean_final_progress", "box_clipped",
               "action_saturation"]
#: one row per episode of every evaluation: the run's step, which evaluation (0 the first, as
#: ``autoserl eval --index`` counts) and the episode's outcome
EVAL_EPISODE_FIELDS = ["step", "evaluation", *EPISODE_COLUMNS]
#: ``steps.csv`` (``TrainConfig.log_steps``): ``t`` counts the episode's steps from 1, ``actor``
#: is ``policy``, ``window``, ``recovery`` (or the simulated human's ``human``), ``x y z`` the TCP
#: position the policy observed next
STEP_FIELDS = ["step", "episode", "t", "actor", "reward", "x", "y", "z", "contact_force",
               "progress", "lateral_offset", "clutter_contact", "position_clipped", "penetration"]
INTERVENTION_FIELDS = ["step", "episode", "kind", "start", "steps", "started_by", "ended_by",
                       "demo_start", "demo_end"]
LEARNER_FIELDS = ["step", "updates", "critic_loss", "actor_loss", "temperature", "entropy",
                  "q_mean", "env_steps_per_s", "updates_per_s"]


class Trainer:
    """SERL / AutoSERL training on one env.

    Args:
        env: the training env (unwrapped: the trainer adds the intervention wrapper).
        demos: demonstrations for the demo buffer; the first one also drives the interventions.
        run_dir: where checkpoints, CSV metrics and TensorBoard logs go.
        interventions: AutoSERL's intervention settings, or ``None`` for plain SERL.
        sac: learner hyperparameters.
        config: budget and bookkeeping.
        eval_env: env for evaluation (default: ``env`` itself, with interventions off).
        planner: planner for the intervention moves (default straight slerp path).
    """

    def __init__(
        self,
        env: Any,
        demos: Demonstration | Sequence[Demonstration],
        run_dir: str | Path,
        interventions: InterventionConfig | None = None,
        sac: SACConfig | None = None,
        config: TrainConfig | None = None,
        eval_env: Any | None = None,
        planner: Planner | None = None,
    ):
        self.demos = [demos] if isinstance(demos, Demonstration) else list(demos)
        if not self.demos:
            raise ValueError("training needs at least one demonstration")
        self.config = config or TrainConfig()
        self.sac_config = sac or SACConfig()
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.base_env = env
        self.controller: AutoIntervention | None = None
        self._interventions_to_demo = interventions is not None and interventions.demo_buffer
        if interventions is not None:
            self.controller = AutoIntervention(self.demos[0], interventions, planner=planner)
            self.env = InterventionWrapper(env, self.controller)
        else:
            self.env = env
        self.eval_env = eval_env if eval_env is not None else env
        seed = self.config.seed
        spec = ObsSpec.from_space(env.observation_space)
        self.agent = SACAgent(spec, int(np.prod(env.action_space.shape)), self.sac_config,
                              seed=seed)
        device = self.agent.device
        cap = self.config.buffer_capacity
        self.demo_buffer = DemoBuffer.from_demonstrations(self.demos, cap, obs_spec=spec,
                                                          device=device, seed=seed + 1)
        self.replay_buffer = ReplayBuffer(cap, spec, self.agent.action_dim, device=device,
                                          seed=seed + 2)
        # Standardize the state by the demo's statistics: absolute poses vary by millimetres
        # around a large offset, and unscaled they leave the critic blind to the state.
        self.agent.fit_state_normalizer(self.demo_buffer)
        self.step = 0
        self.episode = 0
        self.terminated_at_step: int | None = None
        self.evaluations: list[dict] = []
        self._next_checkpoint = self.config.checkpoint_every
        self._next_eval = self.config.eval_every or None
        self._stop: StopSignal | None = None  # while run() handles Ctrl-C and SIGTERM
        self._wall_offset = 0.0
        self._buffer_lock = threading.Lock()
        self.learner: Learner | None = None
        """The background learner of the current or last :meth:`run` (``None``: inline)."""

    # --- checkpoints -------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "episode": self.episode,
            "terminated_at_step": self.terminated_at_step,
            "evaluations": self.evaluations,
            "next_checkpoint": self._next_checkpoint,
            "next_eval": self._next_eval,
            "wall_time": self._wall_offset + (time.monotonic() - self._t0
                                              if hasattr(self, "_t0") else 0.0),
            "train_config": asdict(self.config),
            "agent": self.agent.state_dict(),
            "intervention": None if self.controller is None else self.controller.state_dict(),
        }

    def save(self) -> Path:
        with interrupts_deferred():
            path = save_checkpoint(self.run_dir, self.state_dict(), self.demo_buffer,
                                   self.replay_buffer)
        log.info("checkpoint at step %d → %s", self.step, path)
        return path

    def resume(self) -> bool:
        """Continue the run: load its checkpoint (:meth:`load`) and drop the log rows written
        after it, which the run will write again. Returns whether there was a checkpoint."""
        if not self.load():
            return False
        for name in ("episodes.csv", "learner.csv", "interventions.csv", "steps.csv"):
            _truncate_csv(self.run_dir / name, self.step)
        # an evaluation at the checkpoint's own step may have been played after it was written
        # (one a signal cut short, replayed on resume): its rows go unless the checkpoint has it
        for name in ("evaluations.csv", "eval_episodes.csv"):
            _truncate_csv(self.run_dir / name, self.step,
                          keep_last_step=self._evaluated_at_this_step())
        return True

    def load(self) -> bool:
        """Load the run directory's checkpoint if there is one, leaving the run's logs as they
        are: to evaluate or inspect a run, even one still training (whose logs are open in its
        own process). Returns whether there was a checkpoint."""
        path = find_checkpoint(self.run_dir)
        if path is None:
            return False
        state, demo_buffer, replay_buffer = load_checkpoint(path, device=self.agent.device)
        if (state["intervention"] is None) != (self.controller is None):
            other = "without" if self.controller else "with"
            raise ValueError(f"{path} was written by a run {other} interventions; resume it "
                             f"with the same method")
        self.agent.load_state_dict(state["agent"])
        self.demo_buffer, self.replay_buffer = demo_buffer, replay_buffer
        self.step, self.episode = int(state["step"]), int(state["episode"])
        self.terminated_at_step = state["terminated_at_step"]
        self.evaluations = list(state["evaluations"])
        self._next_checkpoint, self._next_eval = state["next_checkpoint"], state["next_eval"]
        self._wall_offset = float(state["wall_time"])
        if self.controller is not None:
            self.controller.load_state_dict(state["intervention"])
        return True

    # --- the loop ----------------------------------------------------------------------------

    def policy(self, obs: Any) -> np.ndarray:
        return self.agent.act(obs, deterministic=True)

    def evaluation_policy(self, seed: int) -> Callable[[Any], np.ndarray]:
        """The policy an evaluation plays (``config.eval_policy``); a sampled one draws from
        its own generator seeded with ``seed``."""
        if self.config.eval_policy == "deterministic":
            return self.policy
        generator = torch.Generator(device=self.agent.device)
        generator.manual_seed(seed)
        return lambda obs: self.agent.act(obs, deterministic=False, generator=generator)

    def run_evaluation(self, final: bool = True, index: int | None = None) -> EvalResult:
        """The paper's evaluation of the current policy; ``final=False`` applies
        ``eval_screen`` (a curve point during training). ``index`` replays the episodes of
        the run's ``index``-th evaluation (default: the next one's)."""
        if isinstance(self.eval_env, InterventionWrapper):
            raise ValueError("the evaluation env must not carry the intervention wrapper")
        screen = None if final or not self.config.eval_screen else self.config.eval_screen
        stop = self._stop
        seed = self.evaluation_seed(len(self.evaluations) if index is None else index)
        return evaluate(self.evaluation_policy(seed), self.eval_env, self.config.eval_episodes,
                        seed=seed, screen=screen,
                        progress=None if stop is None else lambda *_: stop.check())

    def evaluation_seed(self, index: int) -> int:
        """The reset seed of the run's ``index``-th evaluation (0 the first): each evaluation
        plays fresh episodes, and any of them can be replayed later."""
        return self.config.seed + 10_000 + index

    def run(self) -> TrainResult:
        """Train until ``total_steps`` env steps.

        Ctrl-C (or SIGTERM) stops the robot, saves a checkpoint and returns with
        ``interrupted``; any other exception (a driver timeout, a policy error, an unreachable
        learner) stops the robot first, then saves the checkpoint and buffers, then re-raises.
        """
        cfg = self.config
        self._t0 = time.monotonic()
        logs = _RunLogs(self.run_dir, cfg, self.step)
        sampler = MixedSampler(self.demo_buffer, self.replay_buffer, self.sac_config.batch_size,
                               self.sac_config.demo_fraction)
        interrupted = False
        if cfg.learner_threads:
            torch.set_num_threads(cfg.learner_threads)
        learner = self.learner = self._make_learner(sampler, logs.rate)  # before the handler:
        # Ray installs its own SIGTERM handler when it starts
        stop = self._stop = StopSignal.install()
        act = learner.act if learner is not None else self.agent.act
        metrics: dict = {}
        error: BaseException | None = None
        try:
            self._play_pending_evaluation(logs)
            if learner is not None:
                learner.start()
            obs, _ = self.env.reset(seed=episode_seed(cfg.seed, self.episode))
            ep_return, ep_len, segments = 0.0, 0, SegmentRecorder()
            while self.step < cfg.total_steps:
                stop.check()
                action = act(obs)
                next_obs, reward, terminated, truncated, info = self.env.step(action)
                segments.observe(info)
                executed = info.get("intervene_action", action)
                intervened = info.get("intervention", "none") != "none"
                to_demo = intervened and self._interventions_to_demo
                self._store(obs, executed, reward, next_obs, terminated, truncated, to_demo)
                ep_return += float(reward)
                ep_len += 1
                logs.env_step(self.step, self.episode + 1, ep_len, reward, next_obs, info)
                if learner is not None:
                    learner.on_transition(obs, executed, reward, next_obs, terminated,
                                          truncated, to_demo_buffer=to_demo)
                    learner.after_env_step()
                    metrics = learner.metrics
                elif self.step > cfg.learning_starts:
                    for _ in range(cfg.updates_per_step):
                        metrics = self.agent.train_step(sampler.sample)
                        logs.rate.updates += 1
                logs.after_step(self.step, self.agent.num_updates, metrics,
                                self.step > cfg.learning_starts)
                if not (terminated or truncated):
                    obs = next_obs
                    continue
                self._end_episode(info, ep_return, ep_len, logs, learner, segments)
                obs, _ = self.env.reset(seed=episode_seed(cfg.seed, self.episode))
                ep_return, ep_len, segments = 0.0, 0, SegmentRecorder()
        except KeyboardInterrupt:
            interrupted = True
            _stop_robot(self.base_env)
            log.warning("interrupted at step %d: saving a checkpoint", self.step)
        except BaseException as exc:  # a driver fault, a policy error, a lost learner
            error = exc
            _stop_robot(self.base_env)  # the robot first, then the bookkeeping
            log.error("training stopped at step %d by %r: saving a checkpoint", self.step, exc)
        finally:
            if learner is not None:
                learner.stop()
            stop.restore()
            self._stop = None
            logs.close_bar()
        if (error is None and not interrupted and self._next_eval is not None
                and not self._evaluated_at_this_step()):
            self._evaluate(logs)
        try:
            self.save()
        except Exception:
            if error is None:
                raise
            log.exception("the checkpoint after the fault could not be written")
        finally:
            logs.close()
        if error is not None:
            raise error
        return TrainResult(self.step, self.episode, list(self.evaluations),
                           self.terminated_at_step, interrupted, self._elapsed())

    def _make_learner(self, sampler: MixedSampler, rate: "_Rate") -> Learner | None:
        if self.config.ray_address:
            from autoserl.distributed import RayLearner

            return RayLearner(self, rate)
        if self.config.async_learner:
            return ThreadLearner(self, sampler, rate)
        return None

    def _store(self, obs, executed, reward, next_obs, terminated, truncated,
               to_demo_buffer: bool) -> None:
        """Every step goes to the replay buffer; intervention steps to the demo buffer too
        (DESIGN.md), unless ``InterventionConfig.demo_buffer`` is off."""
        with self._buffer_lock:
            self.replay_buffer.add(obs, executed, reward, next_obs, terminated, truncated)
            if to_demo_buffer:
                self.demo_buffer.add(obs, executed, reward, next_obs, terminated, truncated)
        self.step += 1

    def _end_episode(self, info: dict, ep_return: float, ep_len: int, logs: "_RunLogs",
                     learner: Learner | None, segments: SegmentRecorder) -> None:
        stats = info.get("episode_interventions", {})
        if info.get("termination_fired"):
            self.terminated_at_step = self.step
        self.episode += 1
        logs.episode({
            "step": self.step, "episode": self.episode, "return": ep_return, "length": ep_len,
            "success": int(bool(info.get("success"))),
            "window_steps": stats.get("window", 0), "recovery_steps": stats.get("recovery", 0),
            "intervention_steps": stats.get("total", 0), "recoveries": stats.get("recoveries", 0),
            "interventions_active": int(bool(info.get("interventions_active"))),
            "wall_time": round(self._elapsed(), 2),
            "clutter_contacts": int(info.get("clutter_contacts", 0))})
        for segment in segments.finish():
            logs.interventions.write({"step": self.step, "episode": self.episode,
                                      **segment.to_dict()})
        if self._next_eval is not None and self.step >= self._next_eval:
            with _paused(learner):
                self._evaluate(logs, final=self.step >= self.config.total_steps)
        if self.step >= self._next_checkpoint:
            while self._next_checkpoint <= self.step:
                self._next_checkpoint += self.config.checkpoint_every
            with _paused(learner):
                self.save()

    def _elapsed(self) -> float:
        return self._wall_offset + time.monotonic() - self._t0

    def _play_pending_evaluation(self, logs: "_RunLogs") -> None:
        """The evaluation a signal cut short, when the checkpoint resumed from was written
        during it (otherwise an episode end past ``_next_eval`` evaluates, then checkpoints)."""
        due = self._next_eval is not None and 0 < self.step < self.config.total_steps
        if due and self.step >= self._next_eval and not self._evaluated_at_this_step():
            self._evaluate(logs, final=False)

    def _evaluated_at_this_step(self) -> bool:
        return bool(self.evaluations) and self.evaluations[-1]["step"] == self.step

    def _evaluate(self, logs: "_RunLogs", final: bool = True) -> None:
        result = self.run_evaluation(final)
        # only now: a checkpoint written while it ran keeps it due, and the resumed run plays it
        while self._next_eval is not None and self._next_eval <= self.step:
            self._next_eval += self.config.eval_every
        row = {"step": self.step, "episode": self.episode, "successes": result.successes,
               "episodes": result.episodes, "success_rate": result.success_rate,
               "mean_length": float(np.mean(result.lengths)),
               "wall_time": round(self._elapsed(), 2),
               "mean_clutter_contacts": result.mean_clutter_contacts,
               "mean_final_progress": rounded(result.mean_final_progress, 5),
               "box_clipped": rounded(result.mean_box_clipped, 4),
               "action_saturation": rounded(result.mean_action_saturation, 4)}
        logs.evaluation(row, len(self.evaluations), result)
        self.evaluations.append(row)
        log.info("step %d: evaluation %s", self.step, result)


class _RunLogs:
    """The run's CSV files, TensorBoard writer and progress bar, and the machine it (re)starts
    on (``machine.jsonl``)."""

    def __init__(self, run_dir: Path, cfg: TrainConfig, initial_step: int):
        self.cfg = cfg
        machine.record(run_dir, initial_step)
        self.episodes = CsvLog(run_dir / "episodes.csv", EPISODE_FIELDS)
        self.evaluations = CsvLog(run_dir / "evaluations.csv", EVAL_FIELDS)
        self.learner = CsvLog(run_dir / "learner.csv", LEARNER_FIELDS)
        self.interventions = CsvLog(run_dir / "interventions.csv", INTERVENTION_FIELDS)
        self.eval_episodes = CsvLog(run_dir / "eval_episodes.csv", EVAL_EPISODE_FIELDS)
        self.steps = CsvLog(run_dir / "steps.csv", STEP_FIELDS) if cfg.log_steps else None
        self.tb = _tensorboard(run_dir)
        self.bar = _progress(cfg, initial_step)
        self.rate = _Rate()
        self.recent_success: deque[bool] = deque(maxlen=20)
        self.recent_interventions: deque[int] = deque(maxlen=20)

    def after_step(self, step: int, updates: int, metrics: dict, learning: bool) -> None:
        self.rate.env_steps += 1
        if learning and metrics and step % self.cfg.log_every == 0:
            row = {"step": step, "updates": updates, **metrics_to_floats(metrics),
                   **self.rate.read()}
            self.learner.write(row)
            _tb_write(self.tb, "learner", row, step)
        if self.bar is not None:
            self.bar.update(1)

    def env_step(self, step: int, episode: int, t: int, reward: float, obs: Any,
                 info: dict) -> None:
        if self.steps is not None:
            self.steps.write(_step_row(step, episode, t, reward, obs, info))

    def episode(self, row: dict) -> None:
        self.episodes.write(row)
        _tb_write(self.tb, "episode", row, row["step"])
        self.recent_success.append(bool(row["success"]))
        self.recent_interventions.append(row["intervention_steps"])
        if self.bar is not None:
            self.bar.set_postfix(success=f"{np.mean(self.recent_success):.2f}",
                                 iv_per_ep=f"{np.mean(self.recent_interventions):.0f}",
                                 ep=row["episode"])

    def evaluation(self, row: dict, index: int, result: EvalResult) -> None:
        for episode in result.episode_rows():
            self.eval_episodes.write({"step": row["step"], "evaluation": index, **episode})
        self.evaluations.write(row)
        _tb_write(self.tb, "eval", row, row["step"])

    def close_bar(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def close(self) -> None:
        self.close_bar()
        for f in (self.episodes, self.evaluations, self.learner, self.interventions,
                  self.eval_episodes, self.steps):
            if f is not None:
                f.close()
        if self.tb is not None:
            self.tb.close()


def _paused(learner: Learner | None):
    return learner.paused() if learner is not None else contextlib.nullcontext()


class _Rate:
    """Env steps and learner updates per second since the last read."""

    def __init__(self) -> None:
        self.env_steps = self.updates = 0
        self._t = time.monotonic()

    def read(self) -> dict[str, float]:
        now = time.monotonic()
        dt = max(now - self._t, 1e-9)
        out = {"env_steps_per_s": round(self.env_steps / dt, 1),
               "updates_per_s": round(self.updates / dt, 1)}
        self.env_steps = self.updates = 0
        self._t = now
        return out


def _progress(cfg: TrainConfig, initial: int):
    if not cfg.progress:
        return None
    from tqdm import tqdm

    return tqdm(total=cfg.total_steps, initial=initial, unit="step", dynamic_ncols=True)


def _tb_write(tb, prefix: str, row: dict, step: int) -> None:
    if tb is None:
        return
    for key, value in row.items():
        if key not in ("step", "episode") and isinstance(value, (int, float)):
            tb.add_scalar(f"{prefix}/{key}", value, step)


class StopSignal:
    """The handler of Ctrl-C and SIGTERM during :meth:`Trainer.run`: the Ctrl-C path (stop the
    robot, save, return).

    It raises ``KeyboardInterrupt`` where the signal lands and remembers it, and the loop calls
    :meth:`check` every env step and after every evaluation episode: a signal whose handler runs
    inside a destructor (SAPIEN's ``Scene.__del__`` during a reset) raises there, where Python
    prints "Exception ignored" and goes on, so without the check the run never stopped."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    @classmethod
    def install(cls) -> "StopSignal":
        """A handler for SIGINT and SIGTERM, until :meth:`restore` (main thread only)."""
        stop = cls()
        stop._previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
        return stop

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def __call__(self, signum: int, frame: Any) -> None:
        self.signum = signum
        raise KeyboardInterrupt

    def check(self) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt


@contextlib.contextmanager
def interrupts_deferred():
    """Ctrl-C or SIGTERM during the block takes effect (``KeyboardInterrupt``) once it is over.

    A checkpoint write must not be cut: raised inside ``torch.save``'s zip writer, the
    interrupt left a broken archive behind and came out as a ``RuntimeError``, so an
    interrupted run ended as a fault. Signals can only be caught on the main thread; elsewhere
    the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, frame: caught.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if caught:
        raise KeyboardInterrupt


def env_method(env: Any, name: str) -> Callable[[], Any] | None:
    """The first ``name()`` along the wrapper chain (``env``, ``env.env``, ...), or ``None``:
    real envs have ``stop()`` and ``hold()``, simulated ones need neither."""
    target = env
    while target is not None:
        fn = getattr(target, name, None)
        if callable(fn):
            return fn
        target = getattr(target, "env", None)
    return None


def _stop_robot(env: Any) -> None:
    """Stop the robot before anything else."""
    stop = env_method(env, "stop")
    if stop is not None:
        try:
            stop()
        except Exception:  # stopping must never be what crashes the shutdown
            log.exception("stopping the robot failed")
