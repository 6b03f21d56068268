"""Motion planning for the intervention moves (to ``pipoint`` and to ``rp0``).

The intervention controller only knows the :class:`Planner` interface. With no planner it follows
a straight slerp path (:class:`StraightLinePlanner`); :class:`OMPLPlanner` plans in SE(3) with
OMPL, checking states in a PyBullet collision world built from a
:class:`~autoserl.scene.SceneDescription`.
"""

from autoserl.planning.base import Planner, PlanResult, StraightLinePlanner

__all__ = ["CollisionWorld", "OMPLPlanner", "PlanResult", "Planner", "StraightLinePlanner",
           "plan_once"]


def __getattr__(name: str):
    # OMPL and PyBullet load only when a planner is asked for.
    if name in ("OMPLPlanner", "plan_once"):
        from autoserl.planning import ompl_planner

        return getattr(ompl_planner, name)
    if name == "CollisionWorld":
        from autoserl.planning.collision import CollisionWorld

        return CollisionWorld
    raise AttributeError(f"module 'autoserl.planning' has no attribute {name!r}")
