"""AutoIntervention: the paper's three mechanisms combined into one per-step decision.

Order of precedence at each step (DESIGN.md):

1. nothing once termination has fired;
2. a recovery in progress continues (move to ``rp0``, then replay ``actions[rp0:rp1]``);
3. stagnation inside ``[rp0, rp1]`` starts a recovery — even during a window move (with
   ``recover_off_path``, also stagnation past ``rp1`` farther than ``th2`` from the demo);
4. a window move in progress continues until within ``th1`` or blocked (that step the policy acts);
5. otherwise the sliding window may start a move toward ``pipoint``.

The window advances after every step without intervention.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from autoserl.demo import Demonstration
from autoserl.intervention.config import InterventionConfig
from autoserl.intervention.moves import Move
from autoserl.intervention.recovery import Recovery, StagnationDetector
from autoserl.intervention.reference import Reference
from autoserl.intervention.window import SlidingWindow
from autoserl.planning.base import Planner, StraightLinePlanner
from autoserl.pose import ActionScale

log = logging.getLogger(__name__)

KINDS = ("none", "window", "recovery")


@dataclass(frozen=True)
class Decision:
    """What to execute this step.

    ``kind`` is ``"none"`` (the policy acts; ``action`` is ``None``), ``"window"`` or
    ``"recovery"`` (execute ``action``, a ``(6,)`` float32 in ``[-1, 1]``). ``event`` names what
    happened this step (``"window-start"``, ``"window-reached"``, ``"window-blocked"``,
    ``"stagnation"``, ``"recovery-replay"``, ``"recovery-done"``, ``"recovery-aborted"``,
    ``"plan-failed"``, …) for logs and tests.
    """

    kind: str
    action: np.ndarray | None
    cpoint: int
    pipoint: int | None = None
    event: str = ""


@dataclass
class EpisodeStats:
    steps: int = 0
    window_steps: int = 0
    recovery_steps: int = 0
    recoveries: int = 0
    window_moves: int = 0
    plan_failures: int = 0

    @property
    def intervention_steps(self) -> int:
        return self.window_steps + self.recovery_steps


@dataclass
class TrainingStats:
    episodes: int = 0
    intervention_steps: int = 0
    terminated_at_episode: int | None = None
    history: list[dict] = field(default_factory=list)


class AutoIntervention:
    """The automatic intervention controller of AutoSERL (paper §3.3).

    Args:
        demo: the single demonstration with its recover points.
        config: thresholds and switches (paper defaults).
        planner: plans the moves to ``pipoint`` and ``rp0``; ``None`` follows the straight slerp
            path, each step within the action bounds.

    Example::

        ctl = AutoIntervention(demo, InterventionConfig())
        ctl.reset()
        d = ctl.step(tcp_pose)          # d.kind in {"none", "window", "recovery"}
        ctl.end_episode(success=True)   # applies the termination rule
    """

    def __init__(
        self,
        demo: Demonstration,
        config: InterventionConfig | None = None,
        planner: Planner | None = None,
    ):
        self.demo = demo
        self.config = config or InterventionConfig()
        self.scale = ActionScale.of(demo.action_scale)
        self.planner: Planner = planner if planner is not None else StraightLinePlanner(self.scale)
        self.active = True
        self.training = TrainingStats()
        self.reset()

    # --- episode lifecycle -------------------------------------------------------------------

    def reset(self, prefix: np.ndarray | None = None) -> None:
        """Start an episode. ``prefix`` poses are prepended to the reference trajectory (the
        planned connector from a randomized start to the demo's start, §4.3)."""
        self.reference = Reference(self.demo, prefix)
        self.window = SlidingWindow(self.reference, self.reference.rp1 - self.reference.rp0)
        cfg = self.config
        self.stagnation = StagnationDetector(
            self.reference, cfg.l_stag, cfg.th1, off_path=cfg.th2 if cfg.recover_off_path else None)
        self.move: Move | None = None
        self.recovery: Recovery | None = None
        self.episode = EpisodeStats()
        self._window_plan_after = 0  # episode step before which no window move is planned

    def end_episode(self, success: bool) -> bool:
        """Close the episode; returns True when this episode fired the termination rule."""
        stats = self.episode
        self.training.episodes += 1
        self.training.intervention_steps += stats.intervention_steps
        self.training.history.append({
            "episode": self.training.episodes, "success": bool(success),
            "steps": stats.steps, "intervention_steps": stats.intervention_steps,
            "recoveries": stats.recoveries, "window_moves": stats.window_moves,
        })
        fired = (
            self.active and success and self.config.termination and not self.config.keep_active
            and stats.intervention_steps < self.config.l_term
        )
        if fired:
            self.active = False
            self.training.terminated_at_episode = self.training.episodes
            log.info("intervention termination: episode %d succeeded with %d intervention steps",
                     self.training.episodes, stats.intervention_steps)
        return fired

    # --- the per-step decision ---------------------------------------------------------------

    def step(self, tcp_pose: np.ndarray) -> Decision:
        """Decide this step's intervention from the current TCP pose ``(7,)``."""
        pose = np.asarray(tcp_pose, dtype=np.float64)
        if pose.shape != (7,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"tcp_pose must be 7 finite numbers (xyz + xyzw), got {tcp_pose!r}")
        position = pose[:3]
        cpoint = self.reference.nearest(position)
        self.episode.steps += 1
        if not self.active:
            return Decision("none", None, cpoint)

        decision = self._decide(pose, cpoint)
        if decision.kind == "none":
            self.window.advance()
        elif decision.kind == "window":
            self.episode.window_steps += 1
        else:
            self.episode.recovery_steps += 1
        return decision

    def _decide(self, pose: np.ndarray, cpoint: int) -> Decision:
        cfg = self.config
        if self.recovery is not None:
            return self._continue_recovery(pose, cpoint, event="recovery")

        distance = float(np.linalg.norm(pose[:3] - self.reference.positions[cpoint]))
        if cfg.recovery and self.stagnation.update(cpoint, distance):
            self.move = None  # a jam stops a window move in progress too
            return self._start_recovery(pose, cpoint)

        event = ""
        if self.move is not None:
            action = self.move.next_action(pose)
            if action is not None:
                return Decision("window", action, cpoint, event="window")
            event = f"window-{self.move.outcome}"
            self.move = None
            if event == "window-blocked":
                return Decision("none", None, cpoint, event=event)  # this step the policy acts

        if cfg.window and self.episode.steps >= self._window_plan_after:
            go, pipoint, _ = self.window.should_intervene(pose[:3], cpoint, cfg.th2)
            if go:
                return self._start_window_move(pose, cpoint, pipoint)
        return Decision("none", None, cpoint, event=event)

    def _plan(self, pose: np.ndarray, goal: np.ndarray, settle_tolerance: float | None = None
              ) -> tuple[Move | None, str]:
        result = self.planner.plan(pose, goal)
        if not result.ok:
            self.episode.plan_failures += 1
            log.warning("intervention skipped: planning failed (%s)", result.reason)
            return None, result.reason
        cfg = self.config
        return Move(result.poses, self.scale, cfg.th1, cfg.blocked_translation,
                    cfg.blocked_rotation, settle_tolerance=settle_tolerance,
                    max_settle_steps=cfg.max_settle_steps), ""

    def _start_window_move(self, pose: np.ndarray, cpoint: int, pipoint: int) -> Decision:
        move, _ = self._plan(pose, self.reference.poses[pipoint])
        if move is None:
            self._window_plan_after = self.episode.steps + self.config.plan_retry_steps
            return Decision("none", None, cpoint, pipoint, event="plan-failed")
        action = move.next_action(pose)
        if action is None:  # already within th1 of the target
            return Decision("none", None, cpoint, pipoint, event="window-reached")
        self.move = move
        self.episode.window_moves += 1
        return Decision("window", action, cpoint, pipoint, event="window-start")

    def _start_recovery(self, pose: np.ndarray, cpoint: int) -> Decision:
        self.stagnation.clear()
        move, _ = self._plan(pose, self.reference.poses[self.reference.rp0],
                             settle_tolerance=self.config.recovery_settle)
        if move is None:
            return Decision("none", None, cpoint, event="plan-failed")
        self.recovery = Recovery(move, self.reference.replay_actions)
        self.episode.recoveries += 1
        return self._continue_recovery(pose, cpoint, event="stagnation")

    def _continue_recovery(self, pose: np.ndarray, cpoint: int, event: str) -> Decision:
        recovery = self.recovery
        assert recovery is not None
        phase_before = recovery.phase
        action = recovery.next_action(pose)
        if recovery.finished:
            self.recovery = None
            self.stagnation.clear()
        if action is None:
            return Decision("none", None, cpoint, event=f"recovery-{recovery.outcome}")
        if event == "recovery" and recovery.phase == "replay":
            event = "recovery-replay" if phase_before == "replay" else "recovery-replay-start"
        return Decision("recovery", action, cpoint, event=event)

    # --- checkpoints -------------------------------------------------------------------------

    def state_dict(self) -> dict:
        """Everything needed to continue training exactly: termination and the episode state."""
        rec = self.recovery
        return {
            "active": self.active,
            "training": {
                "episodes": self.training.episodes,
                "intervention_steps": self.training.intervention_steps,
                "terminated_at_episode": self.training.terminated_at_episode,
                "history": list(self.training.history),
            },
            "config": self.config.to_dict(),
            "episode": {
                "prefix": self.reference.poses[: self.reference.offset].tolist(),
                "window_start": self.window.start,
                "stagnation_history": list(self.stagnation.history),
                "move": None if self.move is None else self.move.state_dict(),
                "recovery": None if rec is None else {
                    "move": rec.move.state_dict(), "phase": rec.phase, "replayed": rec.replayed,
                },
                "stats": vars(self.episode).copy(),
                "window_plan_after": self._window_plan_after,
            },
        }

    def load_state_dict(self, state: dict) -> None:
        self.active = bool(state["active"])
        tr = state["training"]
        self.training = TrainingStats(
            episodes=int(tr["episodes"]), intervention_steps=int(tr["intervention_steps"]),
            terminated_at_episode=tr["terminated_at_episode"], history=list(tr["history"]))
        ep = state["episode"]
        prefix = np.asarray(ep["prefix"], dtype=np.float64).reshape(-1, 7)
        self.reset(prefix if len(prefix) else None)
        self.window.start = int(ep["window_start"])
        self.stagnation.history.extend(int(c) for c in ep["stagnation_history"])
        cfg = self.config
        move_args = (self.scale, cfg.th1, cfg.blocked_translation, cfg.blocked_rotation)
        if ep["move"] is not None:
            self.move = Move.from_state_dict(ep["move"], *move_args)
        if ep["recovery"] is not None:
            rec = ep["recovery"]
            self.recovery = Recovery(Move.from_state_dict(rec["move"], *move_args),
                                     self.reference.replay_actions)
            self.recovery.phase = rec["phase"]
            self.recovery.replayed = int(rec["replayed"])
        self.episode = EpisodeStats(**ep["stats"])
        self._window_plan_after = int(ep.get("window_plan_after", 0))
