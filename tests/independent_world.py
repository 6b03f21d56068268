"""An independent check of planned paths: minimum distances between a scene's tool and its
fixtures in a PyBullet world built another way than the planner's
(:class:`autoserl.planning.collision.CollisionWorld`): one body per convex part, straight from
the vertices, with PyBullet's default collision margins, which read every distance about 2 mm
short (a conservative check)."""

from __future__ import annotations

import numpy as np
import pybullet

from autoserl.pose import slerp_path
from autoserl.scene import SceneDescription


class IndependentWorld:
    """Minimum distance (m) between the scene's tool at a TCP pose and its fixtures."""

    def __init__(self, scene: SceneDescription):
        self.client = pybullet.connect(pybullet.DIRECT)

        def body(verts):
            shape = pybullet.createCollisionShape(pybullet.GEOM_MESH, vertices=verts.tolist(),
                                                  physicsClientId=self.client)
            return pybullet.createMultiBody(0, shape, physicsClientId=self.client)

        self.fixtures = [body(v) for f in scene.fixtures for v in f.parts_in_parent()]
        self.tool = [body(v) for v in scene.tool_parts()]

    def distance(self, pose: np.ndarray) -> float:
        best = np.inf
        for t in self.tool:
            pybullet.resetBasePositionAndOrientation(t, pose[:3].tolist(), pose[3:].tolist(),
                                                     physicsClientId=self.client)
            for f in self.fixtures:
                for pt in pybullet.getClosestPoints(t, f, 0.05, physicsClientId=self.client):
                    best = min(best, pt[8])
        return best

    def dense(self, start: np.ndarray, poses: np.ndarray, per_step: int = 8) -> np.ndarray:
        """Distances at ``per_step`` points along every step of ``start`` → ``poses``."""
        out, prev = [], start
        for pose in poses:
            out += [self.distance(p) for p in slerp_path(prev, pose, per_step)]
            prev = pose
        return np.asarray(out)

    def close(self):
        pybullet.disconnect(physicsClientId=self.client)
