"""Individual credit for T-PPO: each agent's advantages from its own reward (issue 12).

Why: on tasks whose agents earn rewards of their own (LBF's food shares, RWARE's deliveries),
the SB3 user's shared-policy PPO trains every agent on *its own* reward. Trained on the team
reward instead, that route falls on LBF 2p, below T-PPO on the same team reward (the figures:
docs/guide/concepts.rst, "Individual credit"; ``benchmarks/results/suite_lbf-2p_team_credit.md``):
the team reward adds the other agents' rewards to every agent's return, and their noise to its
advantage.

How: SB3's GAE runs along the sub-step chain (agent 1, agent 2, ... of a round, then the next
round) on the team reward of the last sub-step. :class:`IndividualCreditRolloutBuffer` runs it
along each agent's own chain instead (its sub-step of one round, then its sub-step of the
next), on that agent's reward of the real step; the critic learns each agent's own return from
that agent's sub-step observation. Between two turns of an agent the discount and the trace are
one real step's, ``(gamma ** n) ** d`` and ``(gae_lambda ** n) ** d`` for the ``d`` real steps
between them (``gamma`` and ``gae_lambda`` are SB3's, per sub-step; ``n`` is the number of agents
that take turns in a full round, the learners with teams), whatever the acting order (a random
order puts two turns of an agent 1 to ``2n - 1`` sub-steps apart) and however many agents are
left. The agents still see the previous actions; only the credit changes.
:class:`IndividualCreditCallback` gives the buffer what SB3 does not pass it: which agent acted
at each sample (the env's ``acting_agent``), the copy's round count at each sample, and at the
end of each round the agents' rewards and terminations (``info["agent_rewards"]`` and
``info["agent_terminations"]`` of the sequential env). The policy loss, clipping and everything
else are SB3's PPO, unmodified; ``credit="team"`` gives back SB3's GAE exactly (plain PPO).

.. code-block:: python

    model = PPO("MlpPolicy", env, rollout_buffer_class=IndividualCreditRolloutBuffer)
    model.learn(100_000, callback=IndividualCreditCallback())

This is not the sequential transformation's objective any more: an agent's advantage leaves out
what its action earns the others (the independent learners' credit, with the previous actions
still visible). Use it where the agents' own rewards are aligned with the team's, as on LBF (the suite's
figures, with and without it: ``benchmarks/results/suite.md``); keep the team credit where they
are not.

Where an agent's chain ends:

- an agent that terminates (leaves the episode) ends its chain at its last turn: that turn's
  advantage is its own reward minus its value, with no bootstrap, whatever happens to the
  episode later (a time limit, or an episode that outlives the rollout);
- the agent that acts at the observation after the rollout is bootstrapped on SB3's
  ``last_values``, discounted by the real steps between its last turn and that observation;
- approximations, at the edges of what an episode or a rollout holds: at a time limit (an
  episode truncated, not terminated; also an agent truncated on its own) and for an agent whose
  next turn falls in the next rollout, the value of the agent's last turn stands in for the value
  of its next one, with one real step's discount (``gamma ** n``); the trace stops there.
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

    The rules (module docstring): between two turns of an agent, one real step's discount and
    trace, ``gamma ** round_length`` and ``gae_lambda ** round_length``, per real step between
    them (``rounds``), whatever the acting order; an agent's termination (``terminated``) ends its
    chain without a bootstrap; a time limit, an agent's own truncation and a next turn in the next
    rollout bootstrap on the agent's own value with one real step's discount; the agent that acts
    at the observation after the rollout (``next_agents``) bootstraps on SB3's ``last_values``.

    :param credit: ``"individual"`` (each agent's own reward) or ``"team"`` (SB3's GAE on the team
        reward: plain PPO).
    :param args: forwarded to the buffer (SB3's ``buffer_size, observation_space, action_space``...).
    :param kwargs: forwarded to the buffer.
    """

    def __init__(self, *args: Any, credit: Credit = "individual", **kwargs: Any) -> None:
        if credit not in ("individual", "team"):
            raise ValueError(f"credit must be 'individual' (own rewards) or 'team' (plain PPO), not {credit!r}.")
        self.credit: Credit = credit
        #: sub-steps of a full round (the sequential env's ``n_agents``, set by the callback): one
        #: real step's discount is ``gamma ** round_length``; kept by :meth:`reset`, which SB3 calls
        #: at every rollout's start
        self.round_length = 1
        super().__init__(*args, **kwargs)

    def reset(self) -> None:
        super().reset()
        #: which agent (index in ``possible_agents``) acted at each sample
        self.agents = np.full((self.buffer_size, self.n_envs), UNRECORDED, dtype=np.int64)
        #: the acting agent's reward of the real step that ended the sample's round
        self.own_rewards = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        #: whether the acting agent terminated at the real step that ended the sample's round
        self.terminated = np.zeros((self.buffer_size, self.n_envs), dtype=bool)
        #: the copy's round (real-step) count at each sample's observation
        self.rounds = np.zeros((self.buffer_size, self.n_envs), dtype=np.int64)
        #: the agent that acts at the observation after the rollout (SB3's ``last_values``)
        self.next_agents = np.full(self.n_envs, UNRECORDED, dtype=np.int64)
        #: the copy's round count at the observation after the rollout
        self.next_rounds = np.zeros(self.n_envs, dtype=np.int64)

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
        # one real step's discount and trace, whatever the acting order and however many agents are left
        discount, trace = self.gamma**self.round_length, self.gae_lambda**self.round_length
        for env in range(self.n_envs):
            starts = self.episode_starts[:, env]
            # an episode start between two samples ends the chain: starts_after[t] counts starts in [t, size)
            starts_after = np.append(np.cumsum(starts[::-1])[::-1], 0.0)
            following: dict[int, int] = {}  # agent -> its next sample
            for t in range(size - 1, -1, -1):
                agent, value = int(self.agents[t, env]), float(self.values[t, env])
                reward = float(self.own_rewards[t, env])
                t_next = following.get(agent)
                following[agent] = t
                if self.terminated[t, env]:  # the agent left the episode: its chain ends, no bootstrap
                    self.advantages[t, env] = reward - value
                    continue
                if t_next is not None and starts_after[t + 1] == starts_after[t_next + 1]:
                    # its next turn, in the same episode: discounted by the real steps between the two
                    steps = int(self.rounds[t_next, env] - self.rounds[t, env])
                    delta = reward + discount**steps * float(self.values[t_next, env]) - value
                    self.advantages[t, env] = delta + (discount * trace) ** steps * float(self.advantages[t_next, env])
                    continue
                if t_next is None and agent == self.next_agents[env] and starts_after[t + 1] == 0 and not dones[env]:
                    # its next turn is the observation after the rollout, in the same episode
                    steps = int(self.next_rounds[env] - self.rounds[t, env])
                    self.advantages[t, env] = reward + discount**steps * float(last[env]) - value
                    continue
                # cut, not over: its episode ended by a time limit (or the agent was truncated on its own),
                # or its next turn is in the next rollout; the value of this turn stands in for the next
                self.advantages[t, env] = reward + discount * value - value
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
    sample) it records the agent that acted (the env's ``acting_agent`` before the step) and the
    copy's round count (the real steps it has seen end, ``info["round_end"]``), and, for the
    copies whose round ended, gives each sample of that round its agent's reward
    (``info["agent_rewards"]``) and whether that agent terminated (``info["agent_terminations"]``).
    It also sets the buffer's ``round_length`` to the env's ``n_agents`` (the learners with
    teams). The samples of a round that ends only in the next rollout are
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
        # the agents that take turns in a round: with teams (``learners=``) the learners only
        self._buffer().round_length = encoder.n_agents
        self._round_start = np.zeros(self.training_env.num_envs, dtype=np.int64)
        self._rounds = np.zeros(self.training_env.num_envs, dtype=np.int64)  # each copy's real steps so far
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
        buffer.rounds[position] = self._rounds
        for env, info in enumerate(self.locals["infos"]):
            if info.get("round_end"):
                rewards: Mapping[str, float] = info["agent_rewards"]
                terminations: Mapping[str, bool] = info["agent_terminations"]
                for t in range(int(self._round_start[env]), position + 1):
                    agent = self._agents[buffer.agents[t, env]]
                    buffer.own_rewards[t, env] = float(rewards.get(agent, 0.0))
                    buffer.terminated[t, env] = bool(terminations.get(agent, False))
                self._round_start[env] = position + 1
                self._rounds[env] += 1
        self._next = buffer.next_agents[:] = self._acting()  # who acts at the next observation
        buffer.next_rounds[:] = self._rounds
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
