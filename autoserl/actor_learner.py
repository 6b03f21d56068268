"""The learner beside the env loop: the update loop both learner placements share, and the
in-process placement (a background thread).

:class:`UpdateLoop` runs SAC learner steps in a background thread, paced by the env steps
collected so far: never more than ``updates_per_step`` learner steps per env step past
``learning_starts``, the update-to-data ratio of the synchronous loop — or, ``free``, as fast as
it can once ``learning_starts`` transitions are in (SERL's learner). It serves two placements:

* :class:`ThreadLearner` — the same process as the env, sharing its buffers
  (``TrainConfig.async_learner``);
* :class:`autoserl.distributed.RayLearner` — another process, possibly another machine, on Ray
  (``TrainConfig.ray_address``).

Both present the trainer the same small interface (:class:`Learner`): ``act``, ``start``,
``on_transition``, ``after_env_step``, ``paused`` (the trainer's agent is current inside it),
``stop`` and ``metrics``.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from typing import Any, Callable, Iterator, Protocol

import numpy as np

from autoserl.learner import MixedSampler, SACAgent

__all__ = ["LEARNER_SWITCH_INTERVAL", "Learner", "ThreadLearner", "UpdateLoop",
           "allowed_learner_steps"]

#: Interpreter switch interval (s) while the learner thread runs: shorter GIL hand-offs, since
#: each torch op the learner issues needs the interpreter back.
LEARNER_SWITCH_INTERVAL = 0.0005


def allowed_learner_steps(env_steps: int, learning_starts: int, updates_per_step: int,
                          learner_steps: int, free: bool = False) -> int:
    """The learner steps ``env_steps`` collected transitions allow: ``updates_per_step`` per
    env step past ``learning_starts`` or, ``free``, one more than done once past it."""
    if free:
        return learner_steps + 1 if env_steps > learning_starts else 0
    return max(0, env_steps - learning_starts) * updates_per_step


class Learner(Protocol):
    """What the trainer needs of a learner that runs beside the env loop."""

    metrics: dict

    def act(self, obs: Any) -> np.ndarray: ...

    def start(self) -> None: ...

    def on_transition(self, obs, executed, reward, next_obs, terminated, truncated,
                      to_demo_buffer: bool) -> None: ...

    def after_env_step(self) -> None: ...

    def paused(self) -> contextlib.AbstractContextManager: ...

    def stop(self) -> None: ...


class UpdateLoop:
    """SAC learner steps in a background thread as fast as the data allows.

    Args:
        agent: the agent to update.
        sampler: draws the batches (half demo, half replay).
        buffer_lock: held while sampling, the lock the writer of the buffers also takes.
        learning_starts / updates_per_step: the pacing (:class:`~autoserl.trainer.TrainConfig`).
        on_update: called after every learner step (e.g. to count updates for the logs).
        free: no pacing past ``learning_starts`` (``TrainConfig.free_learner``).
    """

    def __init__(self, agent: SACAgent, sampler: MixedSampler, buffer_lock: threading.Lock,
                 learning_starts: int, updates_per_step: int,
                 on_update: Callable[[], None] | None = None, free: bool = False):
        self.agent, self.sampler, self.buffer_lock = agent, sampler, buffer_lock
        self.learning_starts, self.updates_per_step = learning_starts, updates_per_step
        self.free = free
        self.on_update = on_update
        self.metrics: dict = {}
        self.error: BaseException | None = None
        self.learner_steps = 0
        self.env_steps = 0
        self.update_lock = threading.Lock()  # held while an update is in flight
        self._wake = threading.Condition()
        self._running = threading.Event()
        self._running.set()
        self._stop = False
        self._thread = threading.Thread(target=self._loop, name="autoserl-learner", daemon=True)

    def allowed(self) -> int:
        """Learner steps the data collected so far allows (free: always one more)."""
        return allowed_learner_steps(self.env_steps, self.learning_starts,
                                     self.updates_per_step, self.learner_steps, self.free)

    def start(self) -> None:
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(min(self._switch_interval, LEARNER_SWITCH_INTERVAL))
        self._thread.start()

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def advance(self, env_steps: int) -> None:
        """The env has collected ``env_steps`` transitions in all: update up to the allowance."""
        self.env_steps = int(env_steps)
        with self._wake:
            self._wake.notify()

    def _loop(self) -> None:
        try:
            while True:
                with self._wake:
                    while not self._stop and (not self._running.is_set()
                                              or self.learner_steps >= self.allowed()):
                        self._wake.wait(timeout=0.1)
                    if self._stop:
                        return
                with self.update_lock:
                    if not self._running.is_set():
                        continue
                    with self.buffer_lock:
                        batches = [self.sampler.sample()
                                   for _ in range(self.agent.config.critic_actor_ratio)]
                    self.metrics = self.agent.train_step(iter(batches).__next__)
                    self.learner_steps += 1
                    if self.on_update is not None:
                        self.on_update()
        except BaseException as exc:  # surfaced to the env loop by the owner
            self.error = exc

    def pause(self) -> None:
        """Stop updating; returns once an update in flight has finished."""
        self._running.clear()
        self.update_lock.acquire()

    def resume(self) -> None:
        self.update_lock.release()
        self._running.set()
        with self._wake:
            self._wake.notify()

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        self.pause()
        try:
            yield
        finally:
            self.resume()

    def stop(self) -> None:
        with self._wake:
            self._stop = True
            self._wake.notify()
        if self._thread.is_alive():
            self._thread.join(timeout=60)
        if hasattr(self, "_switch_interval"):
            sys.setswitchinterval(self._switch_interval)


class ThreadLearner:
    """The learner in a background thread of the training process (SERL's actor/learner split
    inside one process): it shares the trainer's agent and buffers, and the actor acts with a
    policy copy refreshed every ``sync_every`` env steps."""

    def __init__(self, trainer: Any, sampler: MixedSampler, rate: Any):
        self.trainer = trainer
        cfg = trainer.config
        agent = trainer.agent
        self.policy = agent.make_policy(agent.device, seed=cfg.seed + 3)
        self.act = self.policy.act

        def count() -> None:
            rate.updates += 1

        self.loop = UpdateLoop(agent, sampler, trainer._buffer_lock, cfg.learning_starts,
                               cfg.updates_per_step, on_update=count, free=cfg.free_learner)

    @property
    def metrics(self) -> dict:
        return self.loop.metrics

    def start(self) -> None:
        self.loop.env_steps = self.trainer.step
        self.loop.start()

    def on_transition(self, *transition, to_demo_buffer: bool) -> None:
        pass  # the buffers are shared: the trainer has stored it already

    def after_env_step(self) -> None:
        loop, cfg, step = self.loop, self.trainer.config, self.trainer.step
        if loop.error is not None:
            raise RuntimeError("the learner thread failed") from loop.error
        if step % cfg.sync_every == 0:
            with loop.update_lock:  # never copy weights half-way through an Adam step
                self.policy.load_from(self.trainer.agent)
        loop.advance(step)
        # Keep the update-to-data ratio: an env faster than the learner waits for it (and
        # lets it have the interpreter) instead of running ahead on a stale policy.
        while (loop.allowed() - loop.learner_steps > cfg.sync_every and loop.error is None
               and loop.alive):
            time.sleep(0.001)

    def paused(self) -> contextlib.AbstractContextManager:
        return self.loop.paused()

    def stop(self) -> None:
        self.loop.stop()
