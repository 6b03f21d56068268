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
        recover_off_path: also count stagnation past ``rp1`` as stuck when the TCP is farther
            than ``th2`` from ``cpoint``: the hand-held part is beside the target rather than in
            it (pushed down next to a port, say), where the paper's rule (``rp0 <= cpoint <=
            rp1`` only) never recovers and its window's direction check never pulls, since every
            window point lies behind. Off: the paper's rule. Not in the paper; an option to
            measure, see docs/results/recover_off_path.
        keep_active: keep the interventions on for good whatever the episodes do (the
            positional-variation experiment, §4.3); termination never fires.
        blocked_translation: a move also ends when its last step moved the TCP less than this (m)
            ...
        blocked_rotation: ... and less than this (rad): the robot is blocked (DESIGN.md).
        recovery_settle: the move to ``rp0`` goes on past ``th1`` until within this (m), or for
            at most ``max_settle_steps`` more steps: the replay that follows is open-loop, and a
            compliant arm that reached ``th1`` at full speed is still moving and ~1 mm off —
            more than an insertion's clearance (measured on the simulated Franka tasks).
        max_settle_steps: see ``recovery_settle``.
        plan_retry_steps: after a failed plan for a window move, steps before the window may
            plan again (a planner that finds no path spends its whole time budget each try).
        demo_buffer: store intervention steps in the demo buffer as well as the replay buffer
            (DESIGN.md; HIL-SERL does so with a human's corrections). Off: the replay buffer
            only, an ablation the paper does not run. The automatic interventions lead the
            robot toward the demo and never earn the reward themselves, so their steps thin out
            the demonstration's rewarded transition in the demo half of every batch.
    """

    th1: float = 0.005
    th2: float = 0.02
    l_stag: int = 20
    l_term: int = 10
    window: bool = True
    recovery: bool = True
    termination: bool = True
    recover_off_path: bool = False
    keep_active: bool = False
    blocked_translation: float = 0.001
    blocked_rotation: float = 0.01
    recovery_settle: float = 0.0005
    max_settle_steps: int = 10
    plan_retry_steps: int = 10
    demo_buffer: bool = True

    def __post_init__(self) -> None:
        for name in ("th1", "th2", "blocked_translation", "blocked_rotation", "recovery_settle"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise ValueError(f"InterventionConfig.{name} must be a positive number, got "
                                 f"{value!r}")
        for name in ("plan_retry_steps", "max_settle_steps"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 0):
                raise ValueError(f"InterventionConfig.{name} must be an integer >= 0, got "
                                 f"{value!r}")
        for name in ("l_stag", "l_term"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"InterventionConfig.{name} must be an integer >= 1, got "
                                 f"{value!r}")

    def to_dict(self) -> dict:
        return asdict(self)
