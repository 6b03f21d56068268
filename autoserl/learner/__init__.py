"""The SERL-style learner: SAC with a batched critic ensemble, and its buffers.

Typical use (the trainer wires these together)::

    spec = ObsSpec.from_space(env.observation_space)
    agent = SACAgent(spec, action_dim=6, config=SACConfig(), seed=40)
    demo_buffer = DemoBuffer.from_demonstrations(demo, capacity=200_000)
    replay = ReplayBuffer(200_000, spec, 6)
    sampler = MixedSampler(demo_buffer, replay, batch_size=256)
    ...
    replay.add(obs, action, reward, next_obs, terminated, truncated)
    metrics = agent.train_step(sampler)          # dict of 0-d tensors
    log(metrics_to_floats(metrics))              # one host sync, only when logging
"""

from autoserl.learner.buffers import Batch, DemoBuffer, MixedSampler, ReplayBuffer, to_batch
from autoserl.learner.config import SACConfig
from autoserl.learner.networks import (
    EnsembleCritic,
    ObservationEncoder,
    TanhGaussianActor,
    flatten_state,
    random_shift,
)
from autoserl.learner.sac import Policy, SACAgent, metrics_to_floats, obs_to_tensors
from autoserl.learner.spec import ObsSpec, flatten_obs, unflatten_obs

__all__ = [
    "Batch", "DemoBuffer", "EnsembleCritic", "MixedSampler", "ObsSpec", "ObservationEncoder",
    "Policy", "ReplayBuffer", "SACAgent", "SACConfig", "TanhGaussianActor", "flatten_obs",
    "flatten_state", "metrics_to_floats", "obs_to_tensors", "random_shift", "to_batch",
    "unflatten_obs",
]
