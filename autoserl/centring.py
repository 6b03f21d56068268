"""Does the policy steer back to the demonstration's path, and where would it settle?

An insertion needs the part on the hole's axis to within the clearance (0.5 mm for the USB
plug), and a policy that sees the pose only faintly, or has learned a sideways push, ends beside
the hole pressing on its face. :func:`check_centring` measures that directly: at chosen demo
states it moves the observed TCP position by a few millimetres along each base-frame axis,
everything else in the observation kept, and reads the policy's deterministic action along the
same axis. Per state and axis it reports

* the action at the demo's own pose (a bias: the demo's action there is usually near 0 across
  the insertion axis);
* the **gain**, the least-squares slope of that action over the offsets, per millimetre —
  negative steers back, positive drives further away;
* where it **settles**: the offset at which the fitted line crosses zero, ``−bias / gain``, for a
  steering-back gain only. With the task's action scale (``0.01`` m per unit on the insertion
  tasks) a gain ``g`` per mm is a correction of ``−10·g`` of each millimetre per 10 Hz step, if
  the arm moved as commanded.

The numbers describe the policy at the demo's states, not along its own path: the velocity and
the wrench there are the demo's. ``autoserl centring RUN`` prints them for a run's checkpoint.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np
import torch

from autoserl.learner.spec import unflatten_obs

__all__ = ["DEFAULT_OFFSETS_MM", "AxisResponse", "CentringCheck", "check_centring",
           "default_indices"]

AXES = "xyz"
DEFAULT_OFFSETS_MM: tuple[float, ...] = (-4.0, -2.0, -1.0, 0.0, 1.0, 2.0, 4.0)
POSE_KEY = "obs/state/tcp_pose"


@dataclass(frozen=True)
class AxisResponse:
    """The policy's action along one axis as the observed position moves along it, at one demo
    state.

    Attributes:
        index: the demo state (``tcp_poses[index]``).
        axis: ``"x"``, ``"y"`` or ``"z"`` of the base frame.
        actions: the action along ``axis`` at each offset (normalized, ``[-1, 1]``).
        bias: the action at the demo's own pose (offset 0).
        gain: least-squares slope of ``actions`` over the offsets, per millimetre.
        settles_mm: ``−bias / gain`` where ``gain < 0``, else ``None`` (no point it steers to).
    """

    index: int
    axis: str
    actions: tuple[float, ...]
    bias: float
    gain: float
    settles_mm: float | None


@dataclass(frozen=True)
class CentringCheck:
    """What :func:`check_centring` measured: one :class:`AxisResponse` per state and axis."""

    offsets_mm: tuple[float, ...]
    responses: tuple[AxisResponse, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"offsets_mm": list(self.offsets_mm),
                "responses": [asdict(r) for r in self.responses]}

    def __str__(self) -> str:
        offsets = " ".join(f"{o:+g}" for o in self.offsets_mm)
        lines = [f"the policy's action along an axis when the observed position is moved along "
                 f"it by [{offsets}] mm (gain per mm; < 0 steers back):"]
        reach = max(abs(o) for o in self.offsets_mm)
        for r in self.responses:
            if r.settles_mm is None:
                settles = "drives away"
            elif abs(r.settles_mm) > reach:  # the line extrapolated past what was probed
                settles = f"settles beyond the offsets (line at {r.settles_mm:+.1f} mm)"
            else:
                settles = f"settles at {r.settles_mm:+.1f} mm"
            actions = " ".join(f"{a:+.2f}" for a in r.actions)
            lines.append(f"  demo state {r.index:3d} {r.axis}: bias {r.bias:+.2f}, gain "
                         f"{r.gain:+.3f}/mm, {settles}   [{actions}]")
        return "\n".join(lines)


def default_indices(recover_points: Sequence[int]) -> list[int]:
    """``rp0``, the state midway to ``rp1``, and ``rp1``: above the target, entering, engaged."""
    rp0, rp1 = int(recover_points[0]), int(recover_points[1])
    return sorted({rp0, (rp0 + rp1) // 2, rp1})


@torch.no_grad()
def check_centring(agent: Any, demo_arrays: dict, indices: Sequence[int],
                   axes: str = "xy", offsets_mm: Sequence[float] = DEFAULT_OFFSETS_MM
                   ) -> CentringCheck:
    """Measure ``agent``'s steering back toward the demo's path (see the module docstring).

    Args:
        agent: anything with ``act_batch(observations, deterministic=True)`` (a
            :class:`~autoserl.learner.sac.SACAgent`).
        demo_arrays: a demonstration's transitions as :meth:`ReplayBuffer.gather` returns them
            (:func:`autoserl.diagnostics.first_demo_arrays`).
        indices: the demo states to probe.
        axes: which of ``"xyz"`` to move along.
        offsets_mm: the offsets, millimetres; at least two distinct values, 0 among them.

    Raises:
        ValueError: an index outside the demo, an unknown axis, offsets without 0 or fewer than
            two distinct values, or a demo without ``state/tcp_pose``.
    """
    if POSE_KEY not in demo_arrays:
        raise ValueError("check_centring needs the demo's observed TCP poses (state/tcp_pose); "
                         "this demo's observations have none")
    n = len(demo_arrays["actions"])
    bad = [i for i in indices if not 0 <= int(i) < n]
    if bad or not len(indices):
        raise ValueError(f"demo state indices must lie in [0, {n - 1}] (the demo has {n} "
                         f"states); got {list(indices)}")
    unknown = sorted(set(axes) - set(AXES))
    if unknown or not axes:
        raise ValueError(f"axes must be letters of 'xyz', got {axes!r}")
    offsets = np.asarray(offsets_mm, dtype=np.float64)
    if 0.0 not in offsets or len(np.unique(offsets)) < 2:
        raise ValueError(f"offsets must include 0 and another value, got {list(offsets_mm)}")

    obs_keys = [k for k in demo_arrays if k.startswith("obs/")]
    rows = [(int(i), AXES.index(a), off) for i in indices for a in axes for off in offsets]
    take = np.array([i for i, _, _ in rows])
    probe = {k: np.array(demo_arrays[k][take]) for k in obs_keys}
    for row, (_, axis, off) in enumerate(rows):
        probe[POSE_KEY][row, axis] += off * 1e-3
    device = getattr(agent, "device", "cpu")
    observations = unflatten_obs({k[len("obs/"):]: torch.as_tensor(v, device=device)
                                  for k, v in probe.items()})
    actions = agent.act_batch(observations, deterministic=True).cpu().numpy()

    responses, k = [], len(offsets)
    zero = int(np.flatnonzero(offsets == 0.0)[0])
    for start in range(0, len(rows), k):
        index, axis, _ = rows[start]
        along = actions[start:start + k, axis].astype(np.float64)
        gain = float(np.polyfit(offsets, along, 1)[0])
        bias = float(along[zero])
        responses.append(AxisResponse(
            index=index, axis=AXES[axis], actions=tuple(float(a) for a in along), bias=bias,
            gain=gain, settles_mm=(-bias / gain) if gain < 0 else None))
    return CentringCheck(offsets_mm=tuple(float(o) for o in offsets),
                         responses=tuple(responses))
