"""Is the critic telling the truth? Its values against the returns the run actually got.

With a sparse success reward every Q-value is a discounted probability of success, so two checks
need no model of the task:

* **calibration** — on the replay buffer's finished episodes that *ended in success or failure*
  (not truncated), the mean of ``Q(s, a)`` against the mean discounted return-to-go of the same
  transitions. The behaviour policy (the policy plus any interventions) got that return; a
  critic far above it is extrapolating, not learning a better policy, once the evaluation shows
  the policy does not succeed;
* **reachability bound** — at every episode's first state, the success reward is at least
  ``k`` steps away, ``k = floor(max(0, d − slack) / step)`` for the TCP's distance ``d`` to the
  demo's final pose and the action's translation scale ``step``, so no policy can be worth more
  than ``γ^(k−1)`` there. A critic above that bound is provably overestimating.

Also reported: how much the actor's action is preferred over the stored one, ``Q(s, π(s)) −
Q(s, a)`` — the margin an actor exploits when it climbs the critic's extrapolation rather than
its data.

A third check, :func:`check_demo_actions`, asks the critic about the one trajectory known to
succeed: at the demonstration's own states, is the demo's action worth more than its reverse and
than random actions, and how far does the policy's action depart from it (in size and
direction)? A critic that cannot tell the demo's action from its reverse gives the actor nothing
to follow.

``autoserl critic RUN`` prints these for a run's checkpoint.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from autoserl.learner.buffers import ReplayBuffer, to_batch
from autoserl.learner.sac import SACAgent
from autoserl.pose import ActionScale


def chronological_indices(buffer: ReplayBuffer) -> np.ndarray:
    """The buffer's slots from the oldest transition to the newest (a ring that has wrapped
    starts at ``pos``; a :class:`~autoserl.learner.buffers.DemoBuffer`'s kept demos first)."""
    if not buffer.full:
        return np.arange(buffer.size)
    return np.concatenate([np.arange(buffer.wrap_to), np.arange(buffer.pos, buffer.capacity),
                           np.arange(buffer.wrap_to, buffer.pos)])


def discounted_returns(rewards: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
                       discount: float) -> tuple[np.ndarray, np.ndarray]:
    """Discounted return-to-go of each transition of a chronological stream of episodes, and a
    mask of the transitions whose episode *terminated* (their return is exact; a truncated or
    unfinished episode's is only a lower bound, so it is masked out)."""
    rewards = np.asarray(rewards, dtype=np.float64)
    n = len(rewards)
    returns = np.zeros(n)
    exact = np.zeros(n, dtype=bool)
    running, ends_terminal = 0.0, False
    for i in range(n - 1, -1, -1):
        if terminated[i] > 0.5 or truncated[i] > 0.5:
            running, ends_terminal = 0.0, terminated[i] > 0.5
        running = rewards[i] + discount * running
        returns[i] = running
        exact[i] = ends_terminal
    return returns, exact


def _json_numbers(check: Any) -> dict:
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
            for k, v in asdict(check).items()}


@dataclass(frozen=True)
class CriticCheck:
    """What :func:`check_critic` measured (``nan`` where a part had no data).

    Attributes:
        transitions: replay transitions of terminated episodes used for the calibration.
        q_mean: their mean ``Q(s, a)`` (the mean over the critic ensemble).
        return_mean: their mean discounted return-to-go.
        policy_margin: mean ``Q(s, π(s)) − Q(s, a)`` over the same transitions (``π`` the
            deterministic policy).
        start_states: episode first states (checked against the reachability bound when a
            goal and a step are given).
        start_q_mean: mean ``Q(s₀, π(s₀))`` there.
        start_return_mean: the discounted return those episodes got (terminated ones only).
        start_bound_mean: mean bound ``γ^(k−1)`` there.
        start_over_bound: fraction of first states whose ``Q(s₀, π(s₀))`` exceeds its bound.
    """

    transitions: int
    q_mean: float
    return_mean: float
    policy_margin: float
    start_states: int
    start_q_mean: float
    start_return_mean: float
    start_bound_mean: float
    start_over_bound: float

    def to_dict(self) -> dict:
        """The numbers, ``None`` for ``nan`` (valid JSON)."""
        return _json_numbers(self)

    def __str__(self) -> str:
        return (f"calibration on {self.transitions} transitions of finished episodes: "
                f"mean Q {self.q_mean:.3f} vs discounted return {self.return_mean:.3f}; "
                f"actor's action preferred by {self.policy_margin:+.3f}\n"
                f"at {self.start_states} episode starts: mean Q(s0, pi) {self.start_q_mean:.3f} "
                f"vs return {self.start_return_mean:.3f}; reachability bound "
                f"{self.start_bound_mean:.3f}, "
                f"{100 * self.start_over_bound:.0f}% above the bound")


@torch.no_grad()
def _q_values(agent: SACAgent, arrays: dict, chunk: int = 1024) -> tuple[np.ndarray, np.ndarray]:
    """``(Q(s, a), Q(s, π(s)))`` per transition, each the ensemble mean."""
    n = len(arrays["actions"])
    q_data, q_pi = np.zeros(n), np.zeros(n)
    for lo in range(0, n, chunk):
        part = {k: v[lo:lo + chunk] for k, v in arrays.items()}
        batch = to_batch(part, agent.device)
        features = agent.critic.encode(batch.observations)
        q_data[lo:lo + chunk] = agent.critic.head(features, batch.actions).mean(0).cpu().numpy()
        actions = agent.act_batch(batch.observations, deterministic=True)
        q_pi[lo:lo + chunk] = agent.critic.head(features, actions).mean(0).cpu().numpy()
    return q_data, q_pi


def check_critic(agent: SACAgent, replay: ReplayBuffer, goal_position: np.ndarray | None = None,
                 step: float | None = None, slack: float = 0.01,
                 pose_key: str = "state/tcp_pose") -> CriticCheck:
    """Measure the critic of ``agent`` on the ``replay`` buffer (see the module docstring).

    Args:
        goal_position: where success is (the demo's final TCP position, base frame); with
            ``step`` it enables the reachability bound.
        step: the largest TCP translation one action commands (the action scale's, m).
        slack: distance (m) granted for free before the bound counts steps: success regions
            and a compliant arm's overshoot make the exact distance a little shorter.
        pose_key: the observation field holding the TCP pose (xyz first).
    """
    gamma = agent.config.discount
    order = chronological_indices(replay)
    arrays = replay.gather(order)
    returns, exact = discounted_returns(arrays["rewards"], arrays["terminated"],
                                        arrays["truncated"], gamma)
    q_data, q_pi = _q_values(agent, arrays)
    nan = float("nan")
    calib = exact.sum()
    done = (arrays["terminated"] > 0.5) | (arrays["truncated"] > 0.5)
    starts = np.flatnonzero(np.concatenate([[False], done[:-1]]))  # after an episode's end
    if not replay.full and len(done):
        starts = np.concatenate([[0], starts])  # the oldest transition opened the first episode
    start_q = start_return = start_bound = over = nan
    if len(starts):
        start_q = float(q_pi[starts].mean())
        finished = starts[exact[starts]]
        start_return = float(returns[finished].mean()) if len(finished) else nan
    if goal_position is not None and step and len(starts):
        positions = arrays["obs/" + pose_key][starts, :3].astype(np.float64)
        dist = np.linalg.norm(positions - np.asarray(goal_position, dtype=np.float64)[:3], axis=1)
        k = np.floor(np.maximum(0.0, dist - slack) / float(step))
        bound = gamma ** np.maximum(k - 1.0, 0.0)
        start_bound = float(bound.mean())
        over = float((q_pi[starts] > bound).mean())
    return CriticCheck(
        transitions=int(calib),
        q_mean=float(q_data[exact].mean()) if calib else nan,
        return_mean=float(returns[exact].mean()) if calib else nan,
        policy_margin=float((q_pi - q_data)[exact].mean()) if calib else nan,
        start_states=int(len(starts)),
        start_q_mean=start_q, start_return_mean=start_return, start_bound_mean=start_bound,
        start_over_bound=over)


@dataclass(frozen=True)
class DemoActionCheck:
    """What :func:`check_demo_actions` measured at a demonstration's states.

    Attributes:
        states: demo transitions checked.
        q_demo: mean ``Q(s, a_demo)``.
        q_policy: mean ``Q(s, π(s))`` (``π`` deterministic).
        q_reversed: mean ``Q(s, −a_demo)``.
        q_random: mean ``Q(s, a)`` over uniform random actions in ``[-1, 1]``.
        demo_beats_reversed: fraction of states where ``Q(s, a_demo) > Q(s, −a_demo)``.
        demo_beats_random: fraction where ``Q(s, a_demo)`` exceeds the random actions' mean.
        translation_ratio: median ``‖π(s)[:3]‖ / ‖a_demo[:3]‖``, how much larger a move the
            policy commands than the demo made there.
        translation_cosine: mean cosine between ``π(s)[:3]`` and ``a_demo[:3]``.
    """

    states: int
    q_demo: float
    q_policy: float
    q_reversed: float
    q_random: float
    demo_beats_reversed: float
    demo_beats_random: float
    translation_ratio: float
    translation_cosine: float

    def to_dict(self) -> dict:
        """The numbers, ``None`` for ``nan`` (valid JSON)."""
        return _json_numbers(self)

    def __str__(self) -> str:
        return (f"at the demo's {self.states} states: Q(s, a_demo) {self.q_demo:.3f}, "
                f"Q(s, pi) {self.q_policy:.3f}, Q(s, -a_demo) {self.q_reversed:.3f}, "
                f"Q(s, random a) {self.q_random:.3f}; the demo's action beats its reverse at "
                f"{100 * self.demo_beats_reversed:.0f}% of them and random actions at "
                f"{100 * self.demo_beats_random:.0f}%; the policy moves "
                f"{self.translation_ratio:.1f}x as far as the demo (median), direction cosine "
                f"{self.translation_cosine:+.2f}")


@torch.no_grad()
def check_demo_actions(agent: SACAgent, demo_arrays: dict, random_actions: int = 16,
                       seed: int = 0) -> DemoActionCheck:
    """Ask ``agent``'s critic about a demonstration's own transitions (``demo_arrays``, as
    :meth:`ReplayBuffer.gather` returns them): see the module docstring. Q-values are the
    ensemble mean."""
    n = len(demo_arrays["actions"])
    if n == 0:
        raise ValueError("check_demo_actions needs at least one demo transition")
    batch = to_batch(demo_arrays, agent.device)
    features = agent.critic.encode(batch.observations)

    def q(actions: torch.Tensor) -> np.ndarray:
        return agent.critic.head(features, actions).mean(0).cpu().numpy().astype(np.float64)

    demo_a = batch.actions
    policy_a = agent.act_batch(batch.observations, deterministic=True)
    rng = np.random.default_rng(seed)
    q_random = np.mean([q(torch.as_tensor(rng.uniform(-1.0, 1.0, tuple(demo_a.shape)),
                                          dtype=demo_a.dtype, device=demo_a.device))
                        for _ in range(random_actions)], axis=0)
    q_demo, q_reversed = q(demo_a), q(-demo_a)
    d = demo_a[:, :3].cpu().numpy().astype(np.float64)
    p = policy_a[:, :3].cpu().numpy().astype(np.float64)
    d_norm, p_norm = np.linalg.norm(d, axis=1), np.linalg.norm(p, axis=1)
    moving = d_norm > 1e-6  # a demo step that stood still has no direction to compare
    ratio = float(np.median(p_norm[moving] / d_norm[moving])) if moving.any() else float("nan")
    cosine = (float(((p * d).sum(1)[moving] / np.maximum(p_norm[moving] * d_norm[moving], 1e-12))
                    .mean()) if moving.any() else float("nan"))
    return DemoActionCheck(
        states=n, q_demo=float(q_demo.mean()), q_policy=float(q(policy_a).mean()),
        q_reversed=float(q_reversed.mean()), q_random=float(q_random.mean()),
        demo_beats_reversed=float((q_demo > q_reversed).mean()),
        demo_beats_random=float((q_demo > q_random).mean()),
        translation_ratio=ratio, translation_cosine=cosine)


def first_demo_arrays(trainer: Any) -> dict:
    """The transitions of a trainer's first demonstration, read back from its demo buffer
    (which keeps its demos first)."""
    n = len(trainer.demos[0].actions)
    return trainer.demo_buffer.gather(chronological_indices(trainer.demo_buffer)[:n])


def check_trainer_critic(trainer: Any) -> CriticCheck:
    """:func:`check_critic` on a :class:`~autoserl.trainer.Trainer`'s agent and replay buffer,
    with its first demonstration's final pose as the goal."""
    demo = trainer.demos[0]
    return check_critic(trainer.agent, trainer.replay_buffer, demo.tcp_poses[-1, :3],
                        ActionScale.of(demo.action_scale).translation)
