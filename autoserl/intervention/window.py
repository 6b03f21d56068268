"""Sliding-window intervention (paper §3.3): pull the robot back toward the demo's front."""

from __future__ import annotations

import numpy as np

from autoserl.intervention.reference import Reference


class SlidingWindow:
    """A window of ``L = rp1 - rp0`` consecutive demo indices that only ever moves forward.

    It holds ``min(s + k, N - 1)`` for ``k = 0 … L-1``: ``s`` starts at 0 at each reset and grows by
    one after every step without intervention, so the window's leading part stops at the demo's
    end while its trailing part keeps moving (the paper's "the portion that has reached the
    trajectory end will remain fixed"). It never moves back to where it has been.
    """

    def __init__(self, reference: Reference, length: int):
        if length < 1:
            raise ValueError(f"window length must be >= 1, got {length}")
        self.reference = reference
        self.length = int(length)
        self.start = 0

    @property
    def indices(self) -> np.ndarray:
        last = len(self.reference) - 1
        return np.minimum(self.start + np.arange(self.length), last)

    def advance(self) -> None:
        self.start = min(self.start + 1, len(self.reference) - 1)

    def pipoint(self, position: np.ndarray) -> tuple[int, float]:
        """Nearest window index to ``position`` and its distance (m)."""
        idx = self.indices
        d = self.reference.positions[idx] - position
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        k = int(np.argmin(dist))
        return int(idx[k]), float(dist[k])

    def points_forward(self, position: np.ndarray, cpoint: int, pipoint: int) -> bool:
        """Direction check: ``pipoint`` lies ahead if the angle between the demo tangent at
        ``cpoint`` and the vector to ``pipoint`` is at most 90°."""
        v1 = self.reference.tangents[cpoint]
        v2 = self.reference.positions[pipoint] - position
        return float(np.dot(v1, v2)) >= 0.0

    def should_intervene(
        self, position: np.ndarray, cpoint: int, th2: float
    ) -> tuple[bool, int, float]:
        pipoint, dist = self.pipoint(position)
        if dist <= th2:
            return False, pipoint, dist
        return self.points_forward(position, cpoint, pipoint), pipoint, dist
