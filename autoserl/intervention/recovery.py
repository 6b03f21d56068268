"""Safety recovery (paper §3.3): detect stagnation near the target, back off to ``rp0`` and
replay the demo up to ``rp1``."""

from __future__ import annotations

from collections import deque

import numpy as np

from autoserl.intervention.moves import Move
from autoserl.intervention.reference import Reference


class StagnationDetector:
    """Keeps the last ``l_stag + 1`` cpoints; stuck when the demo poses at ``cpoint_t`` and
    ``cpoint_{t-l_stag}`` are closer than ``th1`` and ``rp0 <= cpoint_t <= rp1``.

    With ``off_path`` set (a distance, m), a ``cpoint_t`` past ``rp1`` counts too while the TCP
    is farther than ``off_path`` from it (``InterventionConfig.recover_off_path``).
    """

    def __init__(self, reference: Reference, l_stag: int, th1: float,
                 off_path: float | None = None):
        self.reference = reference
        self.l_stag = l_stag
        self.th1 = th1
        self.off_path = off_path
        self.history: deque[int] = deque(maxlen=l_stag + 1)

    def clear(self) -> None:
        self.history.clear()

    def update(self, cpoint: int, distance: float) -> bool:
        """Record this step's ``cpoint`` and the TCP's ``distance`` (m) from it; True: stuck."""
        self.history.append(cpoint)
        if len(self.history) <= self.l_stag:
            return False
        now, then = self.history[-1], self.history[0]
        if not self._in_recover_region(now, distance):
            return False
        pos = self.reference.positions
        return float(np.linalg.norm(pos[now] - pos[then])) < self.th1

    def _in_recover_region(self, cpoint: int, distance: float) -> bool:
        if self.reference.rp0 <= cpoint <= self.reference.rp1:
            return True
        past_rp1 = cpoint > self.reference.rp1
        return self.off_path is not None and past_rp1 and distance > self.off_path


class Recovery:
    """One recovery: the move to ``rp0`` (phase ``"move"``), then the open-loop replay of
    ``actions[rp0:rp1]`` (phase ``"replay"``). A move that ends blocked aborts the recovery —
    replaying the demo from somewhere else than ``rp0`` would not retrace it."""

    def __init__(self, move: Move, replay_actions: np.ndarray):
        self.move = move
        self.replay_actions = replay_actions
        self.phase = "move"
        self.replayed = 0
        self.outcome = ""  # "replayed" | "aborted" once finished

    @property
    def finished(self) -> bool:
        return bool(self.outcome)

    def next_action(self, pose: np.ndarray) -> np.ndarray | None:
        if self.phase == "move":
            action = self.move.next_action(pose)
            if action is not None:
                return action
            if self.move.outcome != "reached":
                self.outcome = "aborted"
                return None
            self.phase = "replay"
        if self.replayed >= len(self.replay_actions):
            self.outcome = "replayed"
            return None
        action = self.replay_actions[self.replayed].astype(np.float32)
        self.replayed += 1
        if self.replayed == len(self.replay_actions):
            self.outcome = "replayed"
        return action
