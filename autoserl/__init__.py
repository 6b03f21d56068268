"""AutoSERL: real-world robot reinforcement learning from a single demonstration.

SERL-style SAC with a demo and a replay buffer, plus three automatic interventions derived from
one demonstration (sliding window, safety recovery, intervention termination) that replace the
human of HIL-SERL. See ``autoserl.demo``, ``autoserl.intervention`` and ``autoserl.pose``.
"""

__version__ = "0.1.0"
