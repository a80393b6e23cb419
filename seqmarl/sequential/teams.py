"""Teams: the learner controls some agents (``learners``), the others act by a given policy.

With ``SequentialOptions(learners=[...], others=...)`` only the learners take part in the rounds
(their observations, slots and actions are the sequential env's); at each real step the other
agents' actions come from ``others``, given their own observations and infos, and the team
reward is taken over the learners' rewards. ``others="random"`` draws uniform actions from the
copy's seeded generator (a random opponent or partner); a callable can be a scripted or a fixed,
trained team.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from seqmarl.sequential.options import SequentialOptions


def learner_agents(possible_agents: Sequence[str], options: SequentialOptions) -> list[str]:
    """The agents in the rounds: ``options.learners`` in ``possible_agents`` order (all by default).

    :raises ValueError: naming learners that are not agents of the env.
    """
    if options.learners is None:
        return list(possible_agents)
    unknown = [a for a in options.learners if a not in possible_agents]
    if unknown:
        raise ValueError(
            f"learners {unknown} are not agents of the env; its possible_agents are {list(possible_agents)}."
        )
    chosen = set(options.learners)
    return [a for a in possible_agents if a in chosen]


def sample_action(space: spaces.Space, rng: np.random.Generator) -> Any:
    """A uniform action of ``space`` drawn from ``rng`` (reproducible, unlike ``space.sample()``)."""
    if isinstance(space, spaces.Discrete):
        return np.int64(space.start + rng.integers(space.n))
    if isinstance(space, spaces.MultiDiscrete):
        return (space.start + rng.integers(space.nvec)).astype(space.dtype)
    if isinstance(space, spaces.MultiBinary):
        return rng.integers(0, 2, space.shape).astype(space.dtype)
    if isinstance(space, spaces.Box):
        low = np.where(np.isfinite(space.low), space.low, -1.0)
        high = np.where(np.isfinite(space.high), space.high, 1.0)
        return rng.uniform(low, high).astype(space.dtype)
    space.seed(int(rng.integers(2**31)))
    return space.sample()


def other_actions(
    options: SequentialOptions,
    action_space: Callable[[str], spaces.Space],
    agents: Sequence[str],
    observations: Mapping[str, Any],
    infos: Mapping[str, Any],
    rng: np.random.Generator,
) -> dict[str, Any]:
    """The actions of the env's present agents that are not learners, for one real step.

    :param action_space: ``agent -> its action space``.
    :param agents: the env's ``agents`` now.
    :param observations: the env's observation dict (the others' are used).
    :param infos: the env's info dict.
    :param rng: the generator of ``others="random"``.
    :raises ValueError: if a callable ``others`` leaves out an agent.
    """
    if options.learners is None:
        return {}
    learners = set(options.learners)
    others = [a for a in agents if a not in learners]
    if not others:
        return {}
    if options.others == "random":
        return {a: sample_action(action_space(a), rng) for a in others}
    given = options.others({a: observations[a] for a in others if a in observations},
                           {a: infos.get(a, {}) for a in others})  # fmt: skip
    missing = [a for a in others if a not in given]
    if missing:
        raise ValueError(
            f"The others policy gave no action for {missing}: it must act for every agent that is not a learner."
        )
    return {a: given[a] for a in others}


def learner_rewards(options: SequentialOptions, rewards: Mapping[str, Any]) -> Mapping[str, Any]:
    """The rewards the team reward is taken over: the learners' (every agent's without teams)."""
    if options.learners is None:
        return rewards
    learners = set(options.learners)
    return {a: r for a, r in rewards.items() if a in learners}
