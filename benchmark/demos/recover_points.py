"""Find a demo's recover points by replaying it: from the contact wrench and the insertion depth.

DESIGN.md: ``rp0`` is a safe pose before contact; ``rp1`` a pose of stable, *engaged* contact —
the inserts already in the openings, not the first touch — so that a plug jammed on the entry
face has its nearest demo point inside ``[rp0, rp1]`` and the safety recovery can fire.

Rules (all on the replay's per-pose readings, ``depth[i]`` / ``force[i]`` at ``tcp_poses[i]``):

* **first contact** ``c``: the first pose with a contact force above ``touch_force`` or the tips
  past the entry face (``depth > 0``);
* ``rp1``: the first pose from ``c`` on whose depth is at least ``engage_depth`` and stays so for
  the rest of the demo, with a contact force below ``max_force`` (not an impact spike);
* ``rp0``: a safe pose before ``c``: tips at least ``clearance`` above the entry face, no contact
  force (below ``touch_force``) — the last such pose where the TCP is nearly still (slower than
  ``still_speed``: the operator's pause above the socket), else the last such pose. A pause is
  the best place to resume a replay from: a move ends there nearly at rest too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RecoverPointError", "RecoverPointRules", "find_recover_points"]


class RecoverPointError(ValueError):
    """The replay does not show the contact sequence the rules need."""


@dataclass(frozen=True)
class RecoverPointRules:
    touch_force: float = 1.5  # N: above sensor noise, below any real contact
    engage_depth: float = 0.003  # m of the inserts inside the openings
    max_force: float = 25.0  # N
    clearance: float = 0.03  # m of the tips above the entry face
    still_speed: float = 0.005  # m/s


def find_recover_points(
    depth: np.ndarray, force: np.ndarray, speed: np.ndarray | None = None,
    rules: RecoverPointRules = RecoverPointRules(),
) -> tuple[int, int]:
    """``(rp0, rp1)`` from per-pose ``depth`` (m, tips past the entry face), contact ``force``
    magnitude (N) and TCP ``speed`` (m/s, optional), each of length N (one per demo pose)."""
    depth = np.asarray(depth, dtype=np.float64).reshape(-1)
    force = np.asarray(force, dtype=np.float64).reshape(-1)
    speed = (np.zeros_like(depth) if speed is None
             else np.asarray(speed, dtype=np.float64).reshape(-1))
    if not depth.shape == force.shape == speed.shape:
        raise ValueError(f"depth, force and speed need one value per pose, got {depth.shape}, "
                         f"{force.shape} and {speed.shape}")
    touching = (force > rules.touch_force) | (depth > 0.0)
    if not touching.any():
        raise RecoverPointError("the demo never touches the fixture")
    first = int(np.argmax(touching))
    engaged = depth >= rules.engage_depth
    # engaged from i to the end: a suffix of True
    stays = np.flip(np.logical_and.accumulate(np.flip(engaged)))
    after_touch = np.arange(len(depth)) >= first
    candidates = np.flatnonzero(stays & (force < rules.max_force) & after_touch)
    if len(candidates) == 0:
        raise RecoverPointError(
            f"the demo never stays engaged {rules.engage_depth * 1e3:.1f} mm deep")
    rp1 = int(candidates[0])
    safe = np.flatnonzero((depth[:first] <= -rules.clearance) & (force[:first] < rules.touch_force))
    if len(safe) == 0:
        raise RecoverPointError(
            f"no pose before the first contact has the tips {rules.clearance * 1e3:.0f} mm above "
            f"the entry face")
    still = safe[speed[safe] < rules.still_speed]
    rp0 = int(still[-1]) if len(still) else int(safe[-1])
    if not rp0 < rp1:
        raise RecoverPointError(f"recover points out of order (rp0={rp0}, rp1={rp1})")
    return rp0, rp1
