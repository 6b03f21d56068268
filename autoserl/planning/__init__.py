"""Motion planning for the intervention moves (to ``pipoint`` and to ``rp0``).

The intervention controller only knows the :class:`Planner` interface below. With no planner it
follows a straight slerp path (:class:`StraightLinePlanner`); the OMPL + PyBullet planner of the
planning issue implements the same interface.
"""

from autoserl.planning.base import Planner, PlanResult, StraightLinePlanner

__all__ = ["PlanResult", "Planner", "StraightLinePlanner"]
