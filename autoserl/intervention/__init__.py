"""AutoSERL's three automatic interventions (paper §3.3): sliding window, safety recovery and
intervention termination, driven by one demonstration."""

from autoserl.intervention.config import InterventionConfig
from autoserl.intervention.controller import AutoIntervention, Decision, EpisodeStats
from autoserl.intervention.moves import limit_action
from autoserl.intervention.wrapper import InterventionWrapper, tcp_pose_from_obs

__all__ = [
    "AutoIntervention",
    "Decision",
    "EpisodeStats",
    "InterventionConfig",
    "InterventionWrapper",
    "limit_action",
    "tcp_pose_from_obs",
]
