"""Actor and learner in separate processes on Ray (SERL's split across machines).

The **actor** is the training process beside the robot (or the simulator): it runs the env loop,
the interventions and the policy, keeps the authoritative copy of both buffers, the counters and
the checkpoints. The **learner** is a Ray actor (:class:`LearnerServer`) — on the GPU machine of
a cluster (``num_gpus``) or another local process — holding a replica of the buffers and the
agent, updating it in a background thread paced by the env steps it has received (the
update-to-data ratio of the single-process loop).

* Transitions go to the learner after every env step (fire and forget, in order).
* Policy weights come back every ``sync_every`` env steps; so does the learner's progress, and
  an actor that runs ahead of the allowed update-to-data ratio waits for it.
* For a checkpoint or an evaluation the learner pauses and the full agent state (critic,
  optimizer, temperature) comes back into the actor's agent: checkpoints are written by the
  robot's side, so a fault there always leaves a loadable checkpoint even when the learner
  cannot be reached (with the agent as of the last successful sync).
* **An unreachable learner** (a call unanswered for ``learner_timeout`` s) makes the actor hold
  the robot (``env.hold()``: stop moving, not a fault) and wait, retrying; when the learner
  answers the run resumes where it was. After ``learner_wait`` s it gives up with
  :class:`LearnerUnreachable`, which the trainer handles like any fault (stop, save, raise).

Ray is an optional dependency (``pip install 'autoserl[ray]'``), imported only here. Every
machine of the cluster needs the same AutoSERL installed.
"""

from __future__ import annotations

import contextlib
import logging
import os
import pickle
import threading
import time
from typing import Any, Iterator

import numpy as np
import torch

from autoserl.actor_learner import UpdateLoop, allowed_learner_steps
from autoserl.learner import MixedSampler, SACAgent
from autoserl.trainer import env_method

__all__ = ["LearnerServer", "LearnerUnreachable", "RayLearner", "init_ray"]

log = logging.getLogger(__name__)


class LearnerUnreachable(RuntimeError):
    """The learner did not answer within ``learner_wait`` seconds, or its process died."""


def _import_ray():
    try:
        import ray
    except ImportError as exc:
        raise ImportError("the actor/learner split runs on Ray: pip install 'autoserl[ray]' "
                          "(ray==2.61.0)") from exc
    return ray


def init_ray(address: str) -> bool:
    """Connect to the Ray cluster at ``address`` (``"local"`` starts a local instance).
    Returns whether this call started Ray (and so should shut it down)."""
    ray = _import_ray()
    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": True,
                              "configure_logging": False}
    if address == "local":
        ray.init(**kwargs)
    else:
        ray.init(address=address, **kwargs)
    return True


class LearnerServer:
    """The learner process (instantiated by Ray as ``ray.remote(LearnerServer)``).

    Args:
        agent_state: :meth:`SACAgent.state_dict` of the actor's agent (normalizer included).
        buffers: ``pickle.dumps((demo_buffer, replay_buffer))`` of the actor's buffers at
            start (the replica begins equal).
        learning_starts / updates_per_step / free: pacing, as in the single-process loop.
        env_steps: env steps collected before this learner started (a resumed run).
        threads: torch threads (0 keeps torch's default).
    """

    def __init__(self, agent_state: dict, buffers: bytes, learning_starts: int,
                 updates_per_step: int, env_steps: int = 0, threads: int = 0,
                 free: bool = False):
        if threads:
            torch.set_num_threads(threads)
        self.agent = SACAgent.from_state_dict(agent_state)
        # Pickled by the actor: Ray's zero-copy arrays would arrive read-only.
        demo_buffer, replay_buffer = pickle.loads(buffers)
        device = self.agent.device
        demo_buffer.device = replay_buffer.device = device
        self.demo_buffer, self.replay_buffer = demo_buffer, replay_buffer
        config = self.agent.config
        sampler = MixedSampler(demo_buffer, replay_buffer, config.batch_size,
                               config.demo_fraction)
        self.buffer_lock = threading.Lock()
        self._snapshot_lock = threading.Lock()
        self._snapshot: dict[str, Any] = {}
        self._take_snapshot()
        self.loop = UpdateLoop(self.agent, sampler, self.buffer_lock, learning_starts,
                               updates_per_step, on_update=self._take_snapshot, free=free)
        self.loop.env_steps = int(env_steps)
        self.loop.start()
        self.received = 0

    def pid(self) -> int:
        return os.getpid()

    def device(self) -> str:
        return str(self.agent.device)

    def add(self, transitions: list[tuple], env_steps: int) -> int:
        """Append transitions ``(obs, action, reward, next_obs, terminated, truncated,
        to_demo_buffer)``: all to the replay buffer, those flagged (intervention steps) to the
        demo buffer too."""
        with self.buffer_lock:
            for obs, action, reward, next_obs, terminated, truncated, to_demo in transitions:
                self.replay_buffer.add(obs, action, reward, next_obs, terminated, truncated)
                if to_demo:
                    self.demo_buffer.add(obs, action, reward, next_obs, terminated, truncated)
        self.received += len(transitions)
        self.loop.advance(env_steps)
        return self.received

    def _check(self) -> None:
        if self.loop.error is not None:
            raise RuntimeError("the learner's update loop failed") from self.loop.error

    def progress(self) -> dict[str, int]:
        self._check()
        return {"learner_steps": self.loop.learner_steps, "received": self.received,
                "num_updates": self.agent.num_updates,
                "buffer": len(self.replay_buffer), "demo_buffer": len(self.demo_buffer)}

    def _take_snapshot(self) -> None:
        # After every learner step (on the update thread): the weights a sync hands out, so a
        # sync never waits for an update in flight (the first one compiles for seconds).
        weights = {k: v.detach().cpu().clone() for k, v in self.agent.actor.state_dict().items()}
        loop = getattr(self, "loop", None)  # None for the first snapshot, before the loop
        metrics = {k: v.detach().cpu() for k, v in loop.metrics.items()} if loop else {}
        with self._snapshot_lock:
            self._snapshot = {"weights": weights, "metrics": metrics}

    def policy_weights(self) -> dict[str, Any]:
        """The actor network's weights after the last finished update (on the CPU), with the
        progress and that update's metrics."""
        self._check()
        with self._snapshot_lock:
            snapshot = dict(self._snapshot)
        return {**snapshot, **self.progress()}

    def pause(self) -> None:
        self.loop.pause()

    def resume(self) -> None:
        self.loop.resume()

    def agent_state(self) -> dict[str, Any]:
        """The full agent state (call between :meth:`pause` and :meth:`resume`)."""
        self._check()
        return _to_cpu(self.agent.state_dict())

    def hold_for(self, seconds: float) -> None:
        """Answer nothing for ``seconds``: a drill of the actor's unreachable-learner path
        (calls queue behind this one, as behind a network partition)."""
        time.sleep(float(seconds))

    def shutdown(self) -> None:
        self.loop.stop()


def _to_cpu(tree: Any) -> Any:
    if isinstance(tree, torch.Tensor):
        return tree.detach().cpu()
    if isinstance(tree, dict):
        return {k: _to_cpu(v) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        return type(tree)(_to_cpu(v) for v in tree)
    return tree


class RayLearner:
    """The actor's side of the split (see the module docstring); the trainer's learner when
    ``TrainConfig.ray_address`` is set."""

    def __init__(self, trainer: Any, rate: Any):
        self.trainer, self.rate = trainer, rate
        cfg = trainer.config
        self.ray = _import_ray()
        self._owns_ray = init_ray(cfg.ray_address)
        agent = trainer.agent
        self.policy = agent.make_policy("cpu", seed=cfg.seed + 3)
        self.metrics: dict = {}
        self.timeout, self.wait = float(cfg.learner_timeout), float(cfg.learner_wait)
        self.holds: list[float] = []  # seconds the robot was held for an unreachable learner
        self.hold_starts: list[float] = []  # when each unanswered call was made (monotonic)
        self._pending: list[tuple] = []
        self._last_add = None
        self._learner_steps = 0
        self.learner_pid: int | None = None
        server = self.ray.remote(LearnerServer).options(
            num_cpus=1, num_gpus=cfg.learner_gpus, max_concurrency=1)
        with trainer._buffer_lock:
            self.server = server.remote(
                _to_cpu(agent.state_dict()),
                pickle.dumps((trainer.demo_buffer, trainer.replay_buffer), protocol=5),
                cfg.learning_starts, cfg.updates_per_step, env_steps=trainer.step,
                threads=cfg.learner_threads, free=cfg.free_learner)

    def act(self, obs: Any) -> np.ndarray:
        return self.policy.act(obs)

    # --- calls with the unreachable-learner policy ----------------------------------------------

    def _get(self, ref: Any, what: str) -> Any:
        exceptions = self.ray.exceptions
        started = time.monotonic()
        held = False
        while True:
            try:
                out = self.ray.get(ref, timeout=self.timeout)
                break
            except exceptions.GetTimeoutError:
                waited = time.monotonic() - started
                if not held:
                    held = True
                    hold = env_method(self.trainer.base_env, "hold")
                    if hold is not None:
                        hold()
                    log.warning("the learner has not answered %s for %.1f s: robot held, "
                                "waiting up to %.0f s", what, waited, self.wait)
                if waited > self.wait:
                    raise LearnerUnreachable(
                        f"the learner did not answer {what} for {waited:.0f} s "
                        f"(learner_wait={self.wait:.0f} s)") from None
            except exceptions.RayActorError as exc:
                raise LearnerUnreachable(f"the learner process died ({what})") from exc
        if held:
            self.hold_starts.append(started)
            self.holds.append(time.monotonic() - started)
            log.warning("the learner answered after %.1f s: resuming", self.holds[-1])
        return out

    # --- the trainer's interface ------------------------------------------------------------

    def start(self) -> None:
        # Starting a process (imports, a GPU context) takes seconds: up to learner_wait here,
        # before the robot moves.
        try:
            info, self.learner_pid, device = self.ray.get(
                [self.server.progress.remote(), self.server.pid.remote(),
                 self.server.device.remote()], timeout=self.wait)
        except self.ray.exceptions.GetTimeoutError:
            raise LearnerUnreachable(f"the learner did not start within {self.wait:.0f} s "
                                     f"(learner_wait); is the cluster short of resources "
                                     f"(learner_gpus={self.trainer.config.learner_gpus})?"
                                     ) from None
        self._learner_steps = info["learner_steps"]
        log.info("learner process %d on %s", self.learner_pid, device)

    def on_transition(self, obs, executed, reward, next_obs, terminated, truncated,
                      to_demo_buffer: bool) -> None:
        self._pending.append((obs, np.asarray(executed, dtype=np.float32), float(reward),
                              next_obs, bool(terminated), bool(truncated), bool(to_demo_buffer)))

    def _flush(self) -> None:
        if self._pending:
            self._last_add = self.server.add.remote(self._pending, self.trainer.step)
            self._pending = []

    def after_env_step(self) -> None:
        self._flush()
        cfg, step = self.trainer.config, self.trainer.step
        if step % cfg.sync_every:
            return
        if self._last_add is not None:  # surfaces a failed add before it is forgotten
            self._get(self._last_add, "the transitions")
        reply = self._get(self.server.policy_weights.remote(), "a policy sync")
        self._load_policy(reply["weights"])
        self.metrics = reply["metrics"]
        self.rate.updates += reply["learner_steps"] - self._learner_steps
        self._learner_steps = reply["learner_steps"]
        self.trainer.agent.num_updates = reply["num_updates"]  # the logs count the learner's
        allowed = allowed_learner_steps(step, cfg.learning_starts, cfg.updates_per_step,
                                        self._learner_steps, cfg.free_learner)
        # As in one process: an env faster than the learner waits instead of running ahead.
        while allowed - self._learner_steps > cfg.sync_every:
            time.sleep(0.005)
            progress = self._get(self.server.progress.remote(), "a progress check")
            self.rate.updates += progress["learner_steps"] - self._learner_steps
            self._learner_steps = progress["learner_steps"]

    def _load_policy(self, weights: dict) -> None:
        self.policy.load_actor_state(weights)

    def _pull_agent(self) -> None:
        state = self._get(self.server.agent_state.remote(), "the agent state")
        self.trainer.agent.load_state_dict(state)

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        """The learner stops, and the actor's agent is the learner's inside the block."""
        self._flush()
        self._get(self.server.pause.remote(), "a pause")
        try:
            self._pull_agent()
            yield
        finally:
            self._get(self.server.resume.remote(), "a resume")

    def stop(self) -> None:
        """Bring the final agent back (if the learner answers) and end the learner process."""
        try:
            self._flush()
            self._get(self.server.pause.remote(), "the final pause")
            self._pull_agent()
        except LearnerUnreachable as exc:
            log.error("%s: the checkpoint keeps the agent of the last sync", exc)
        finally:
            with contextlib.suppress(Exception):
                self.ray.kill(self.server)
            if self._owns_ray:
                self.ray.shutdown()
