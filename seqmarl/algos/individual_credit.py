"""Individual credit for T-PPO: each agent's advantages from its own reward (issue 12).

Why: on tasks whose agents earn rewards of their own (LBF's food shares, RWARE's deliveries),
the SB3 user's shared-policy PPO trains every agent on *its own* reward. Trained on the team
reward instead, that route falls from 0.753 to 0.351 on LBF 2p (benchmarks/suite.py, sampled
actions, 3 seeds), below T-PPO on the same team reward (0.456): the team reward adds the other
agents' rewards to every agent's return, and their noise to its advantage.

How: SB3's GAE runs along the sub-step chain (agent 1, agent 2, ... of a round, then the next
round) on the team reward of the last sub-step. :class:`IndividualCreditRolloutBuffer` runs it
along each agent's own chain instead (its sub-step of one round, then its sub-step of the
next), on that agent's reward of the real step, discounted by ``gamma ** k`` and ``gae_lambda
** k`` for the ``k`` sub-steps between two turns (one real step's discount and lambda); the
critic learns each agent's own return from that agent's sub-step observation. The agents still
see the previous actions; only the credit changes. :class:`IndividualCreditCallback` gives the
buffer what SB3 does not pass it: which agent acted at each sample (the env's ``acting_agent``)
and the agents' rewards at the end of each round (``info["agent_rewards"]`` of the sequential
env). The policy loss, clipping and everything else are SB3's PPO, unmodified;
``credit="team"`` gives back SB3's GAE exactly (plain PPO).

.. code-block:: python

    model = PPO("MlpPolicy", env, rollout_buffer_class=IndividualCreditRolloutBuffer)
    model.learn(100_000, callback=IndividualCreditCallback())

This is not the sequential transformation's objective any more: an agent's advantage leaves out
what its action earns the others (the independent learners' credit, with the previous actions
still visible). Use it where the agents' own rewards are aligned with the team's, as on LBF
(T-PPO, sampled actions, 3 seeds: 0.705 instead of 0.476 on 2 players, 0.594 instead of 0.315 on
3; ``benchmarks/results/suite_lbf_credit_attempts.jsonl``); keep the team credit where they are
not. Approximations, both at the edges of what an episode or a rollout holds: at a time limit
(an episode truncated, not terminated) and for an agent whose next turn falls after the
rollout's end, the value of the agent's last turn stands in for the value of its next one (the
agent that acts next after the rollout gets SB3's ``last_values``).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any, Literal

import numpy as np
import torch as th
from sb3_contrib.common.maskable.buffers import MaskableDictRolloutBuffer, MaskableRolloutBuffer
from stable_baselines3.common.buffers import DictRolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback

from seqmarl.algos.buffer_variants import VariantRolloutBuffer
from seqmarl.sequential.vec_env import sequential_parts

Credit = Literal["individual", "team"]

#: ``agents[t, env]`` of a sample nobody recorded
UNRECORDED = -1


class IndividualCreditRolloutBuffer(VariantRolloutBuffer):
    """SB3 ``RolloutBuffer`` whose GAE follows each agent's own turns on its own reward.

    Pass it to PPO, A2C or MaskablePPO as ``rollout_buffer_class`` and
    :class:`IndividualCreditCallback` to ``learn`` (``seqmarl train`` and the zoo add it); the buffer
    built is the one the algorithm needs (dict observations, sb3-contrib's maskable buffers for
    discrete actions), as for :class:`~seqmarl.algos.ExpectileRolloutBuffer`.

    :param credit: ``"individual"`` (each agent's own reward) or ``"team"`` (SB3's GAE on the team
        reward: plain PPO).
    :param args: forwarded to the buffer (SB3's ``buffer_size, observation_space, action_space``...).
    :param kwargs: forwarded to the buffer.
    """

    def __init__(self, *args: Any, credit: Credit = "individual", **kwargs: Any) -> None:
        if credit not in ("individual", "team"):
            raise ValueError(f"credit must be 'individual' (own rewards) or 'team' (plain PPO), not {credit!r}.")
        self.credit: Credit = credit
        super().__init__(*args, **kwargs)

    def reset(self) -> None:
        super().reset()
        #: which agent (index in ``possible_agents``) acted at each sample
        self.agents = np.full((self.buffer_size, self.n_envs), UNRECORDED, dtype=np.int64)
        #: the acting agent's reward of the real step that ended the sample's round
        self.own_rewards = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        #: the agent that acts at the observation after the rollout (SB3's ``last_values``)
        self.next_agents = np.full(self.n_envs, UNRECORDED, dtype=np.int64)
        #: whether the episode ended at the sample's step by a time limit (truncated, not terminated)
        self.time_limit_ends = np.zeros((self.buffer_size, self.n_envs), dtype=bool)
        #: sub-steps per round, for the bootstrap of an agent whose next turn is after the rollout
        self.round_length = 1

    def compute_returns_and_advantage(self, last_values: th.Tensor, dones: np.ndarray) -> None:
        if self.credit == "team":
            super().compute_returns_and_advantage(last_values, dones)
            return
        if np.any(self.agents == UNRECORDED):
            raise RuntimeError(
                "IndividualCreditRolloutBuffer does not know which agent acted at each sample: pass "
                "`callback=IndividualCreditCallback()` to learn() (seqmarl train and the zoo's configs add it)."
            )
        last = last_values.clone().cpu().numpy().flatten()
        size = self.buffer_size
        for env in range(self.n_envs):
            starts = self.episode_starts[:, env]
            # an episode start between two samples ends the chain: starts_after[t] counts starts in [t, size)
            starts_after = np.cumsum(starts[::-1])[::-1]
            # the sample at whose step the episode in progress at t ends (size: after the rollout)
            ends = np.append(starts[1:] > 0, bool(dones[env]))
            next_end = np.minimum.accumulate(np.where(ends, np.arange(size), size)[::-1])[::-1]
            following: dict[int, tuple[int, float]] = {}  # agent -> (its next sample, its advantage)
            for t in range(size - 1, -1, -1):
                agent = int(self.agents[t, env])
                ahead = starts_after[t + 1] if t + 1 < size else 0.0
                if agent in following:
                    t_next, advantage_next = following[agent]
                    ended = ahead - (starts_after[t_next + 1] if t_next + 1 < size else 0.0) > 0
                    value_next, k = float(self.values[t_next, env]), t_next - t
                elif agent == self.next_agents[env]:  # its next turn is the observation after the rollout
                    advantage_next, k = 0.0, size - t
                    ended = ahead > 0 or bool(dones[env])
                    value_next = float(last[env])
                else:  # its next turn is in the next rollout: the value of this turn stands in
                    advantage_next, k = 0.0, self.round_length
                    ended = ahead > 0 or bool(dones[env])
                    value_next = float(self.values[t, env])
                bootstrap = not ended
                if ended and self.time_limit_ends[next_end[t], env]:
                    # cut by a time limit, not over: the value of this turn stands in for the next
                    bootstrap, value_next, k = True, float(self.values[t, env]), self.round_length
                discount, trace = self.gamma**k, self.gae_lambda**k
                delta = self.own_rewards[t, env] + discount * value_next * bootstrap - self.values[t, env]
                advantage = delta + discount * trace * (not ended) * advantage_next
                self.advantages[t, env] = advantage
                following[agent] = (t, advantage)
        self.returns = self.advantages + self.values


class IndividualCreditDictRolloutBuffer(IndividualCreditRolloutBuffer, DictRolloutBuffer):
    """:class:`IndividualCreditRolloutBuffer` for dict observations."""


class MaskableIndividualCreditRolloutBuffer(IndividualCreditRolloutBuffer, MaskableRolloutBuffer):
    """:class:`IndividualCreditRolloutBuffer` that also stores action masks (MaskablePPO; discrete actions)."""


class MaskableIndividualCreditDictRolloutBuffer(IndividualCreditRolloutBuffer, MaskableDictRolloutBuffer):
    """:class:`IndividualCreditRolloutBuffer` for dict observations that also stores action masks."""


class IndividualCreditCallback(BaseCallback):
    """Records, for :class:`IndividualCreditRolloutBuffer`, who acted and what each agent earned.

    At every step (SB3 calls callbacks after ``env.step`` and before the buffer stores the
    sample) it records the agent that acted (the env's ``acting_agent`` before the step) and, for
    the copies whose round ended, gives each sample of that round its agent's reward
    (``info["agent_rewards"]``). The samples of a round that ends only in the next rollout are
    trained without their rewards; with ``n_steps`` a multiple of the number of agents and no
    departures, rollouts hold whole rounds (a warning says how many samples lost their reward
    otherwise).

    :param verbose: SB3's verbosity.
    """

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose)
        self._warned = False

    def _buffer(self) -> IndividualCreditRolloutBuffer:
        buffer = getattr(self.model, "rollout_buffer", None)
        if not isinstance(buffer, IndividualCreditRolloutBuffer):
            raise TypeError(
                f"IndividualCreditCallback needs an on-policy algorithm built with "
                f"`rollout_buffer_class=IndividualCreditRolloutBuffer`, got {type(buffer).__name__}."
            )
        return buffer

    def _on_training_start(self) -> None:
        parts = sequential_parts(self.training_env)
        if parts is None:
            raise TypeError(
                "IndividualCreditCallback trains on a sequential env (SequentialEnv, make_sequential_vec_env "
                f"or seqmarl train), got {type(self.training_env).__name__}."
            )
        encoder = parts[0]
        self._agents = encoder.agents
        self._index = encoder.agent_index
        self._buffer().round_length = encoder.n_agents
        self._round_start = np.zeros(self.training_env.num_envs, dtype=np.int64)
        self._next = self._acting()

    def _acting(self) -> np.ndarray:
        # asked of the env, not read from the observation: the id is in it only with agent_id=True
        assert self.training_env is not None
        return np.array([self._index[a] for a in self.training_env.get_attr("acting_agent")], dtype=np.int64)

    def _on_rollout_start(self) -> None:
        self._round_start[:] = 0

    def _on_step(self) -> bool:
        buffer = self._buffer()
        position = buffer.pos
        buffer.agents[position] = self._next  # who acted at the observation SB3 is about to store
        dones = self.locals["dones"]
        for env, info in enumerate(self.locals["infos"]):
            buffer.time_limit_ends[position, env] = bool(dones[env]) and bool(info.get("TimeLimit.truncated", False))
            if info.get("round_end"):
                rewards: Mapping[str, float] = info["agent_rewards"]
                for t in range(int(self._round_start[env]), position + 1):
                    buffer.own_rewards[t, env] = float(rewards.get(self._agents[buffer.agents[t, env]], 0.0))
                self._round_start[env] = position + 1
        self._next = buffer.next_agents[:] = self._acting()  # who acts at the next observation
        return True

    def _on_rollout_end(self) -> None:
        open_rounds = int(np.sum(self._buffer().buffer_size - self._round_start))
        if open_rounds and not self._warned:
            self._warned = True
            warnings.warn(
                f"{open_rounds} samples of this rollout belong to rounds that end in the next one and were "
                "trained without their agents' rewards: make n_steps a multiple of the number of agents "
                "(rounds with departures can still straddle rollouts).",
                stacklevel=2,
            )


IndividualCreditRolloutBuffer.variants = {
    (True, False): IndividualCreditDictRolloutBuffer,
    (False, True): MaskableIndividualCreditRolloutBuffer,
    (True, True): MaskableIndividualCreditDictRolloutBuffer,
}
IndividualCreditRolloutBuffer.required_callbacks = (IndividualCreditCallback,)
