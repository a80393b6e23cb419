"""The rules of one round of Algorithm 1: who acts when, what they see, and the team reward.

:class:`Round` is shared by the training wrapper (:class:`~seqmarl.SequentialEnv`) and by
execution in the original env (:class:`~seqmarl.JointPolicy`): both walk through a round the
same way, so a policy acts at execution exactly as it was trained.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import numpy as np

from seqmarl.sequential.encoding import SequentialEncoder

#: ``order(live_agents, rng) -> permutation of live_agents``
OrderFn = Callable[[list[str], np.random.Generator], Sequence[str]]
Order = Literal["fixed", "random"] | OrderFn
TeamRewardFn = Callable[[Mapping[str, float]], float]
TeamReward = Literal["mean", "sum"] | TeamRewardFn


def resolve_order(order: Order) -> OrderFn:
    """Turn the ``order`` option into a function ``(live_agents, rng) -> acting order``.

    :param order: ``"fixed"`` (the env's ``possible_agents`` order), ``"random"`` (a new
        permutation every round, drawn from the wrapper's seeded generator) or a callable.
    """
    if order == "fixed":
        return lambda live, rng: list(live)
    if order == "random":
        return lambda live, rng: [live[i] for i in rng.permutation(len(live))]
    if callable(order):
        return order
    raise ValueError(f"order must be 'fixed', 'random' or a callable(live_agents, rng), not {order!r}.")


def draw_order(order_fn: OrderFn, live: list[str], rng: np.random.Generator) -> list[str]:
    """Call ``order_fn`` for one round and check that it returns a permutation of ``live``."""
    order = list(order_fn(list(live), rng))
    if sorted(order) != sorted(live):
        raise ValueError(
            f"The order function returned {order}, which is not a permutation of the live agents "
            f"{live}: every live agent must act exactly once per round."
        )
    return order


def live_agents(
    possible_agents: Sequence[str],
    agents: Sequence[str],
    terminations: Mapping[str, Any] | None = None,
    truncations: Mapping[str, Any] | None = None,
) -> list[str]:
    """The agents that act in the next round, in ``possible_agents`` order.

    An agent is live when the env lists it in ``agents`` and did not just terminate or get
    truncated (some envs keep departed agents in ``agents`` for one more step). Departed agents
    are skipped: nothing is asked of them and their slots stay empty.
    """
    present = set(agents)
    terminations, truncations = terminations or {}, truncations or {}
    return [
        agent
        for agent in possible_agents
        if agent in present and not (terminations.get(agent, False) or truncations.get(agent, False))
    ]


def ended_by_termination(ended: Sequence[str], terminations: Mapping[str, Any]) -> bool:
    """The episode-end rule: ``terminated`` only if every agent of the last round was terminated.

    Otherwise (some were truncated, e.g. by a time limit) the episode is ``truncated``, so SB3
    bootstraps its value.
    """
    return all(bool(terminations.get(agent, False)) for agent in ended)


def final_observation(
    encoder: SequentialEncoder, agent: str, observations: Mapping[str, Any], state: Any = None
) -> Any:
    """Observation after the last round: ``agent`` (the first of that round) to act, nobody acted yet.

    PettingZoo envs may omit departed agents' observations; a zero stand-in, clipped into the
    observation bounds, is used then.

    :param state: the env's raw ``state()``, when the encoder includes it.
    """
    if agent in observations:
        own, _ = encoder.own_observation(agent, observations[agent])
    else:
        bounds, sl = encoder.flat_observation_space, encoder.layout["observation"]
        own = np.clip(np.zeros(encoder.own_obs_dim, dtype=np.float32), bounds.low[sl], bounds.high[sl])
    flat_state = encoder.flatten_state(state) if encoder.includes_state else None
    return encoder.encode(own, encoder.agent_index[agent], encoder.empty_slots(), flat_state)


def resolve_team_reward(team_reward: TeamReward) -> TeamRewardFn:
    """Turn the ``team_reward`` option into a function of the PettingZoo reward dict.

    :param team_reward: ``"mean"`` over the agents present in the reward dict (default),
        ``"sum"``, or a callable ``rewards -> float``.
    """
    if team_reward == "mean":
        return lambda rewards: float(np.mean(list(rewards.values()))) if rewards else 0.0
    if team_reward == "sum":
        return lambda rewards: float(sum(rewards.values()))
    if callable(team_reward):
        return team_reward
    raise ValueError(f"team_reward must be 'mean', 'sum' or a callable(rewards), not {team_reward!r}.")


def checked_team_reward(fn: TeamRewardFn, rewards: Mapping[str, Any], real_step: int) -> float:
    """Aggregate the agents' rewards, refusing NaN/inf instead of training on them silently.

    :raises ValueError: naming the agent and the real env step of a non-finite reward.
    """
    for agent, value in rewards.items():
        if not math.isfinite(float(value)):
            raise ValueError(
                f"Agent {agent!r} received a non-finite reward ({value}) at real env step {real_step}. "
                "Fix the env's reward (or clip it with a PettingZoo wrapper) before training."
            )
    team = float(fn({agent: float(value) for agent, value in rewards.items()}))
    if not math.isfinite(team):
        raise ValueError(
            f"The team reward function returned {team} at real env step {real_step} "
            f"from finite agent rewards {dict(rewards)}."
        )
    return team


class Round:
    """One round: the live agents choose their actions one after another.

    :param encoder: the env's encoder.
    :param order: the acting order of this round (the live agents, each once).
    :param observations: the PettingZoo observation dict (must hold every agent in ``order``).
    :param infos: the PettingZoo info dict (an ``"action_mask"`` entry is used if present).
    :param state: the env's global state, when the encoder includes it.
    """

    def __init__(
        self,
        encoder: SequentialEncoder,
        order: Sequence[str],
        observations: Mapping[str, Any],
        infos: Mapping[str, Any] | None = None,
        state: Any = None,
    ) -> None:
        self.encoder = encoder
        self.order = list(order)
        missing = [agent for agent in self.order if agent not in observations]
        if missing:
            raise ValueError(f"The env returned no observation for the live agents {missing}.")
        infos = infos or {}
        self._own: dict[str, np.ndarray] = {}
        self._masks: dict[str, np.ndarray] = {}
        for agent in self.order:
            self._own[agent], self._masks[agent] = encoder.agent_input(agent, observations[agent], infos.get(agent))
        self._state = encoder.flatten_state(state) if encoder.includes_state else None
        self.slots = encoder.empty_slots()
        self.joint_action: dict[str, Any] = {}

    @property
    def position(self) -> int:
        """How many agents have acted so far."""
        return len(self.joint_action)

    @property
    def complete(self) -> bool:
        """Whether every live agent has chosen its action."""
        return self.position == len(self.order)

    @property
    def acting_agent(self) -> str:
        """The agent whose turn it is."""
        return self.order[self.position]

    def observation(self) -> Any:
        """The sub-step observation of the acting agent."""
        agent = self.acting_agent
        return self.encoder.encode(self._own[agent], self.encoder.agent_index[agent], self.slots, self._state)

    def action_mask(self) -> np.ndarray:
        """The acting agent's valid actions in the common action space."""
        return self._masks[self.acting_agent]

    def act(self, action: Any) -> Any:
        """Record the acting agent's choice (an element of the common action space).

        :return: the action the agent executes, in its own action space.
        """
        agent = self.acting_agent
        executed = self.encoder.to_agent_action(agent, action, self._masks[agent])
        index = self.encoder.agent_index[agent]
        self.slots[index, 0] = 1.0
        self.slots[index, 1:] = self.encoder.encode_action(agent, executed)
        self.joint_action[agent] = executed
        return executed
