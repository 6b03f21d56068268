"""Exact geometric measures on convex parts (manifold3d), used by the build and the tests.

All inputs are in metres; volumes come back in m³. Convex parts are given as vertex arrays: a
part is the convex hull of its vertices, which is what PhysX and PyBullet build from them too.
"""

from __future__ import annotations

from typing import Iterable, Sequence

import manifold3d
import numpy as np
import trimesh
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation

__all__ = [
    "cavity_intrusion",
    "coverage",
    "hull",
    "overlap_volumes",
    "transform_points",
]

# Manifold works in millimetres here: features are millimetres, so its relative tolerance and
# float noise stay far below the sizes measured.
_MM = 1000.0


def transform_points(points: np.ndarray, pose: Sequence[float]) -> np.ndarray:
    """Points given in a frame at ``pose`` (xyz + quaternion xyzw), in the parent frame."""
    pose = np.array(pose, dtype=np.float64)
    rotation = Rotation.from_quat(pose[3:]).as_matrix()
    return np.array(points, dtype=np.float64) @ rotation.T + pose[:3]


def hull(vertices: np.ndarray) -> manifold3d.Manifold:
    """The convex hull of ``vertices`` (metres) as a manifold in millimetres."""
    return manifold3d.Manifold.hull_points(np.asarray(vertices, dtype=np.float64) * _MM)


def _volume_m3(m: manifold3d.Manifold) -> float:
    return 0.0 if m.is_empty() else float(m.volume()) / _MM**3


def overlap_volumes(
    fixture_parts: Iterable[np.ndarray],
    held_parts: Iterable[np.ndarray],
    held_pose: Sequence[float],
) -> np.ndarray:
    """Intersection volume (m³) of the held object with each fixture part.

    ``held_pose`` places the held object's frame in the fixture's frame. Entry ``i`` is the
    volume the held parts (all of them, summed) share with fixture part ``i``.
    """
    held = [hull(transform_points(v, held_pose)) for v in held_parts]
    out = []
    for vertices in fixture_parts:
        part = hull(vertices)
        out.append(sum(_volume_m3(part ^ h) for h in held))
    return np.asarray(out, dtype=np.float64)


def coverage(source: trimesh.Trimesh, parts: Iterable[np.ndarray]) -> tuple[float, float]:
    """How well convex parts stand in for a solid.

    Returns ``(covered, excess)``: the fraction of the source's volume inside some part, and the
    volume (m³) the parts fill where the source has no material (a hole filled by a hull).
    """
    solid = manifold3d.Manifold(
        manifold3d.Mesh(
            vert_properties=np.asarray(source.vertices * _MM, dtype=np.float32),
            tri_verts=np.asarray(source.faces, dtype=np.uint32),
        )
    )
    union = manifold3d.Manifold.batch_boolean([hull(v) for v in parts], manifold3d.OpType.Add)
    covered = _volume_m3(solid ^ union) / _volume_m3(solid)
    excess = _volume_m3(union - solid)
    return covered, excess


def cavity_intrusion(parts: Iterable[np.ndarray], holes: Iterable[dict]) -> tuple[float, float]:
    """How far the convex parts reach into the fixture's openings.

    Each opening is the box ``center`` (on the entry face) × ``size`` (x, y) × ``depth`` below it.
    Returns ``(volume, depth)``: the parts' volume (m³) inside the openings, and the deepest
    point of any part inside an opening measured from the opening's walls (and its floor where the
    opening is blind), in metres. ``depth`` is what the clearance loses: a part reaching 0.1 mm
    into a slot leaves a 0.5 mm clearance at 0.4 mm on that side.
    """
    parts = [np.array(v, dtype=np.float64) for v in parts]
    holes = list(holes)
    volume, deepest = 0.0, 0.0
    for h in holes:
        (cx, cy, cz), (sx, sy), depth = h["center"], h["size"], h["depth"]
        corners = np.array(
            [
                [cx + i * sx / 2, cy + j * sy / 2, cz - k * depth]
                for i in (-1, 1)
                for j in (-1, 1)
                for k in (0, 1)
            ]
        )
        cavity = hull(corners)
        for vertices in parts:
            volume += _volume_m3(hull(vertices) ^ cavity)
            deepest = max(deepest, _penetration(vertices, h))
    return volume, deepest


def _penetration(vertices: np.ndarray, hole: dict) -> float:
    """Largest distance from the opening's walls (and blind floor) of a point in part ∩ opening.

    A linear programme over (x, y, z, t): maximise t with the point inside the part's hull and at
    least t inside each wall. 0 when the part does not enter the opening.
    """
    # in millimetres, so the solver's absolute tolerances (~1e-7) are far below what it measures
    (cx, cy, cz), (sx, sy), depth = (
        np.asarray(hole["center"]) * _MM,
        np.asarray(hole["size"]) * _MM,
        hole["depth"] * _MM,
    )
    points = np.asarray(vertices, dtype=np.float64) * _MM
    try:
        eq = ConvexHull(points).equations  # a·x + b <= 0 inside
    except QhullError:  # a flat sliver of a part
        eq = ConvexHull(points, qhull_options="QJ").equations
    rows = [np.append(eq[:, :3], np.zeros((len(eq), 1)), axis=1)]
    rhs = [-eq[:, 3]]
    # walls: x - (cx - sx/2) >= t, (cx + sx/2) - x >= t, same for y
    walls = [
        ([-1, 0, 0, 1], -(cx - sx / 2)),
        ([1, 0, 0, 1], cx + sx / 2),
        ([0, -1, 0, 1], -(cy - sy / 2)),
        ([0, 1, 0, 1], cy + sy / 2),
        ([0, 0, 1, 0], cz),
    ]  # below the entry face
    bottom = cz - depth
    if hole.get("through", False):
        walls.append(([0, 0, -1, 0], -bottom))
    else:
        walls.append(([0, 0, -1, 1], -bottom))
    rows.append(np.array([w for w, _ in walls], dtype=np.float64))
    rhs.append(np.array([b for _, b in walls], dtype=np.float64))
    res = linprog(
        c=[0, 0, 0, -1],
        A_ub=np.vstack(rows),
        b_ub=np.concatenate(rhs),
        bounds=[(None, None)] * 3 + [(0, None)],
        method="highs",
    )
    return float(res.x[3]) / _MM if res.status == 0 else 0.0
