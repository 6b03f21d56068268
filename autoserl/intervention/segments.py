"""Where in an episode the interventions acted: one record per unbroken run of intervention steps.

The trainer keeps one :class:`SegmentRecorder` per episode and writes its segments to the run's
``interventions.csv``, so a run on a robot, which cannot be replayed, still shows which stretch
of the task the policy did itself and which the window or a recovery did for it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Mapping


@dataclass
class Segment:
    """Consecutive steps of one intervention kind.

    Attributes:
        kind: the intervention (``"window"``, ``"recovery"``, or another wrapper's kind such as
            the simulated human's ``"human"``).
        start: the episode step (0-based) of its first step.
        steps: how many steps it lasted.
        started_by: the ``info["intervention_event"]`` of its first step (``"window-start"``,
            ``"stagnation"``, …; empty where the wrapper names none).
        ended_by: the event of the step after it (``"window-reached"``, ``"window-blocked"``,
            ``"stagnation"`` when a recovery cut a window move short, ``"recovery-aborted"``, …),
            ``"handed-back"`` when that step names no event (a recovery that replayed to
            ``rp1``), or ``"episode-end"``.
        demo_start, demo_end: ``info["demo_index"]`` (``cpoint``) at its first and last step;
            ``None`` where the wrapper does not report one.
    """

    kind: str
    start: int
    steps: int
    started_by: str
    ended_by: str
    demo_start: int | None
    demo_end: int | None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class SegmentRecorder:
    """Collects an episode's :class:`Segment` s from the ``info`` of each step, in order."""

    def __init__(self) -> None:
        self.segments: list[Segment] = []
        self._open: Segment | None = None
        self._steps = 0

    def observe(self, info: Mapping[str, Any]) -> None:
        """Record one env step's ``info`` (``"intervention"`` absent or ``"none"``: the policy
        acted)."""
        kind = str(info.get("intervention", "none"))
        event = str(info.get("intervention_event", "") or "")
        index = info.get("demo_index")
        index = None if index is None else int(index)
        if self._open is not None and self._open.kind != kind:
            self._close(event or "handed-back")
        if kind != "none":
            if self._open is None:
                self._open = Segment(kind, self._steps, 0, event, "", index, index)
            self._open.steps += 1
            self._open.demo_end = index
        self._steps += 1

    def finish(self) -> list[Segment]:
        """The episode's segments, closing one still open at the episode's end."""
        if self._open is not None:
            self._close("episode-end")
        return list(self.segments)

    def _close(self, ended_by: str) -> None:
        assert self._open is not None
        self._open.ended_by = ended_by
        self.segments.append(self._open)
        self._open = None
