"""The reference trajectory the interventions measure against: the demo's TCP poses."""

from __future__ import annotations

import numpy as np

from autoserl.demo import Demonstration

_STILL = 1e-6  # m: demo steps shorter than this (pauses) carry no direction


class Reference:
    """Demo poses, optionally preceded by a connector segment (positional variation, §4.3).

    Indices of a reference with a ``prefix`` of ``P`` poses are shifted by ``P``: the recover
    points become ``rp0 + P`` and ``rp1 + P``, and the replayed actions stay the demo's.
    """

    def __init__(self, demo: Demonstration, prefix: np.ndarray | None = None):
        prefix = np.zeros((0, 7)) if prefix is None else np.asarray(prefix, dtype=np.float64)
        if prefix.ndim != 2 or prefix.shape[1] != 7:
            raise ValueError(f"prefix poses must have shape (P, 7), got {prefix.shape}")
        self.offset = len(prefix)
        self.poses = np.concatenate([prefix, demo.tcp_poses], axis=0)
        self.positions = np.ascontiguousarray(self.poses[:, :3])
        self.rp0 = demo.rp0 + self.offset
        self.rp1 = demo.rp1 + self.offset
        self.replay_actions = demo.actions[demo.rp0:demo.rp1].copy()
        self.tangents = self._tangents(self.positions)

    def __len__(self) -> int:
        return len(self.poses)

    @staticmethod
    def _tangents(positions: np.ndarray) -> np.ndarray:
        """Forward direction at each point; a pause borrows the next movement's direction."""
        n = len(positions)
        steps = np.diff(positions, axis=0)
        tangents = np.zeros_like(positions)
        nxt = np.zeros(3)
        for i in range(n - 2, -1, -1):
            if np.linalg.norm(steps[i]) > _STILL:
                nxt = steps[i]
            tangents[i] = nxt
        tangents[n - 1] = tangents[n - 2]
        # A demo that ends in a pause: fall back to the last movement before it.
        last = np.zeros(3)
        for i in range(n):
            if np.linalg.norm(tangents[i]) > _STILL:
                last = tangents[i]
            elif np.linalg.norm(last) > _STILL:
                tangents[i] = last
        return tangents

    def distances(self, position: np.ndarray) -> np.ndarray:
        d = self.positions - position
        return np.sqrt(np.einsum("ij,ij->i", d, d))

    def nearest(self, position: np.ndarray) -> int:
        """``cpoint``: index of the reference pose nearest to ``position`` over the whole demo."""
        return int(np.argmin(self.distances(position)))
