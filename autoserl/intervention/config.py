"""Hyperparameters of the three automatic interventions (paper §3.3)."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class InterventionConfig:
    """Thresholds and switches of AutoSERL's interventions; defaults are the paper's.

    Args:
        th1: intervention termination threshold (m): a move ends once the TCP is this close to its
            target; also the stagnation distance.
        th2: intervention start threshold (m): the sliding window intervenes when the nearest
            window point is farther than this.
        l_stag: stagnation window (steps) of the safety recovery.
        l_term: an episode that succeeds with fewer intervention steps than this turns every
            intervention off for the rest of training.
        window: enable the sliding-window intervention (off: the "no sliding window" ablation).
        recovery: enable the safety recovery (off: the "no recovery" ablation).
        termination: enable intervention termination (off: the "no termination" ablation).
        keep_active: keep the interventions on for good whatever the episodes do (the
            positional-variation experiment, §4.3); termination never fires.
        blocked_translation: a move also ends when its last step moved the TCP less than this (m)
            ...
        blocked_rotation: ... and less than this (rad): the robot is blocked (DESIGN.md).
    """

    th1: float = 0.005
    th2: float = 0.02
    l_stag: int = 20
    l_term: int = 10
    window: bool = True
    recovery: bool = True
    termination: bool = True
    keep_active: bool = False
    blocked_translation: float = 0.001
    blocked_rotation: float = 0.01

    def __post_init__(self) -> None:
        for name in ("th1", "th2", "blocked_translation", "blocked_rotation"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise ValueError(f"InterventionConfig.{name} must be a positive number, got "
                                 f"{value!r}")
        for name in ("l_stag", "l_term"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"InterventionConfig.{name} must be an integer >= 1, got "
                                 f"{value!r}")

    def to_dict(self) -> dict:
        return asdict(self)
