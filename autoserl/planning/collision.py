"""The planner's collision world: a PyBullet ``DIRECT`` world built from a scene description.

Fixtures are static compound bodies of convex hulls at their base-frame poses; the tool (the end
effector's collision geometry and the held object, both given in the TCP frame) is one compound
body placed at a TCP pose with ``resetBasePositionAndOrientation``. Nothing is simulated: the world
only answers "how close is the tool to the fixtures at this TCP pose".

Distances are exact for convex parts: PyBullet inflates every convex shape by a collision margin
(1 mm each for hulls made from vertices, so a pair reads 2 mm too close and a plug in a hole with
0.3 mm clearance reads as penetrating); this world sets those margins to ``shape_margin`` (0 by
default), measured to give the true distance between boxes to 1 µm. The clearance ``margin`` of
:meth:`CollisionWorld.is_valid` is therefore a real distance.

Each world has its own physics client, never the GUI; several can exist side by side.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from autoserl.scene import SceneDescription

__all__ = ["CollisionWorld", "Contact", "DEFAULT_MARGIN"]

DEFAULT_MARGIN = 0.003  # m of clearance a free state keeps from every fixture


@dataclass(frozen=True)
class Contact:
    """One close pair: ``distance`` (m, negative when penetrating) between the tool and
    ``fixture``; ``normal`` (unit, base frame) points from the fixture toward the tool, the way
    the tool moves to get free; ``point_on_tool`` / ``point_on_fixture`` in the base frame."""

    fixture: str
    distance: float
    normal: np.ndarray
    point_on_tool: np.ndarray
    point_on_fixture: np.ndarray


def _write_hull_obj(vertices: np.ndarray, path: Path) -> None:
    """Write the convex hull of ``vertices`` as an OBJ file PyBullet can load."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(np.asarray(vertices, dtype=np.float64))
    index = {int(v): i + 1 for i, v in enumerate(hull.vertices)}
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in hull.points[hull.vertices]]
    lines += ["f " + " ".join(str(index[int(v)]) for v in simplex) for simplex in hull.simplices]
    path.write_text("\n".join(lines) + "\n")


class CollisionWorld:
    """Signed distances between the TCP-attached tool and a scene's fixtures.

    Args:
        scene: fixtures in the base frame, held object and end effector in the TCP frame.
        margin: default clearance (m) for :meth:`is_valid`.
        shape_margin: PyBullet's per-shape collision margin (m); 0 makes distances exact.

    Example::

        with CollisionWorld(scene) as world:
            world.is_valid(tcp_pose)        # True when every fixture is >= 3 mm away
            world.distance(tcp_pose)        # signed distance in metres (inf beyond 5 cm)
    """

    def __init__(self, scene: SceneDescription, margin: float = DEFAULT_MARGIN,
                 shape_margin: float = 0.0):
        import pybullet

        if not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f"margin must be a distance >= 0 m, got {margin!r}")
        self._pb = pybullet
        self.scene = scene
        self.margin = float(margin)
        self.checks = 0  # validity / distance queries answered, for statistics
        self._client: int | None = pybullet.connect(pybullet.DIRECT)
        if self._client < 0:
            raise RuntimeError("PyBullet could not open a DIRECT physics client")
        try:
            with tempfile.TemporaryDirectory(prefix="autoserl-collision-") as tmp:
                self._fixtures: list[tuple[str, int]] = []
                for k, fixture in enumerate(scene.fixtures):
                    body = self._compound(fixture.convex_parts(), Path(tmp), f"f{k}", shape_margin)
                    self._pb.resetBasePositionAndOrientation(
                        body, fixture.pose[:3].tolist(), fixture.pose[3:].tolist(),
                        physicsClientId=self._client)
                    self._fixtures.append((fixture.name, body))
                # All fixtures in one body too (parts baked into the base frame): one query per
                # check instead of one per fixture.
                every = [v for f in scene.fixtures for v in f.parts_in_parent()]
                self._all = (self._compound(every, Path(tmp), "all", shape_margin)
                             if every else None)
                tool_parts = scene.tool_parts()
                self._tool = self._compound(tool_parts, Path(tmp), "tool", shape_margin)
        except BaseException:
            self.close()
            raise
        #: largest distance (m) of a tool vertex from the TCP: how far a rotation moves the tool
        self.tool_radius = float(max(np.linalg.norm(p, axis=1).max() for p in tool_parts))

    def _compound(self, parts: Sequence[np.ndarray], folder: Path, tag: str,
                  shape_margin: float) -> int:
        pb, cid = self._pb, self._client
        files = []
        for i, verts in enumerate(parts):
            path = folder / f"{tag}_{i}.obj"
            _write_hull_obj(verts, path)
            files.append(str(path))
        shape = pb.createCollisionShapeArray(
            [pb.GEOM_MESH] * len(files), fileNames=files, meshScales=[[1.0, 1.0, 1.0]] * len(files),
            physicsClientId=cid)
        if shape < 0:
            raise RuntimeError(f"PyBullet could not build the collision shape of {tag!r}")
        body = pb.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape,
                                  physicsClientId=cid)
        # On a compound base this sets the margin of every child hull.
        pb.changeDynamics(body, -1, collisionMargin=float(shape_margin), physicsClientId=cid)
        return body

    # --- queries ------------------------------------------------------------------------------

    @property
    def fixture_names(self) -> list[str]:
        return [name for name, _ in self._fixtures]

    def _place(self, position: Sequence[float], quat: Sequence[float]) -> None:
        self._pb.resetBasePositionAndOrientation(self._tool, position, quat,
                                                 physicsClientId=self._client)

    def valid_at(self, position: Sequence[float], quat: Sequence[float], margin: float) -> bool:
        """:meth:`is_valid` without array conversions, for the planner's inner loop."""
        self.checks += 1
        if self._all is None:
            return True
        self._place(position, quat)
        return not self._pb.getClosestPoints(self._tool, self._all, margin,
                                             physicsClientId=self._client)

    def clearance_at(self, position: Sequence[float], quat: Sequence[float],
                     max_distance: float) -> float:
        """:meth:`distance` without array conversions: signed distance (m), ``inf`` when
        nothing is within ``max_distance``."""
        self.checks += 1
        if self._all is None:
            return math.inf
        self._place(position, quat)
        points = self._pb.getClosestPoints(self._tool, self._all, max_distance,
                                           physicsClientId=self._client)
        return min((pt[8] for pt in points), default=math.inf)

    def is_valid(self, pose: np.ndarray, margin: float | None = None) -> bool:
        """True when the tool at TCP ``pose`` (7,) keeps at least ``margin`` (m, default the
        world's) from every fixture."""
        pose = np.asarray(pose, dtype=np.float64)
        m = self.margin if margin is None else float(margin)
        return self.valid_at(pose[:3].tolist(), pose[3:].tolist(), m)

    def contacts(self, pose: np.ndarray, max_distance: float | None = None) -> list[Contact]:
        """Every tool–fixture pair closer than ``max_distance`` (default: the margin)."""
        pose = np.asarray(pose, dtype=np.float64)
        limit = self.margin if max_distance is None else float(max_distance)
        self.checks += 1
        self._place(pose[:3].tolist(), pose[3:].tolist())
        out = []
        for name, body in self._fixtures:
            for pt in self._pb.getClosestPoints(self._tool, body, limit,
                                                physicsClientId=self._client):
                out.append(Contact(name, float(pt[8]), np.asarray(pt[7], dtype=np.float64),
                                   np.asarray(pt[5]), np.asarray(pt[6])))
        return out

    def distance(self, pose: np.ndarray, max_distance: float = 0.05) -> float:
        """Signed distance (m) from the tool at TCP ``pose`` to the nearest fixture (negative:
        penetration depth); ``inf`` when nothing is within ``max_distance``."""
        pose = np.asarray(pose, dtype=np.float64)
        return self.clearance_at(pose[:3].tolist(), pose[3:].tolist(), float(max_distance))

    # --- lifetime -----------------------------------------------------------------------------

    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if self._client is not None:
            try:
                if self._pb.isConnected(physicsClientId=self._client):
                    self._pb.disconnect(physicsClientId=self._client)
            except Exception:  # interpreter shutdown: pybullet may already be gone
                pass
            self._client = None

    def __enter__(self) -> "CollisionWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()
