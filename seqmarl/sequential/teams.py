"""Teams: the learner controls some agents (``learners``), the others act by a given policy.

With ``SequentialOptions(learners=[...], others=...)`` only the learners take part in the rounds
(their observations, slots and actions are the sequential env's); at each real step the other
agents' actions come from ``others``, given their own observations and infos, and the team
reward is taken over the learners' rewards. ``others="random"`` draws uniform *valid* actions
(an agent's ``action_mask``, in its observation or its info, is honoured as it is for the learners)
from the copy's seeded generator (a random opponent or partner); a callable can be a scripted or a
fixed, trained team.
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


def env_action_mask(observation: Any, info: Any) -> np.ndarray | None:
    """An agent's valid actions as its env gives them, by PettingZoo's two conventions.

    The mask of a ``Dict(observation, action_mask)`` observation and ``info["action_mask"]`` are
    combined with AND (as :meth:`~seqmarl.sequential.encoding.SequentialEncoder.agent_input` does
    for the learners); ``None`` when the env gives neither.
    """
    masks = []
    if isinstance(observation, Mapping) and observation.get("action_mask") is not None:
        masks.append(np.asarray(observation["action_mask"], dtype=bool))
    if isinstance(info, Mapping) and info.get("action_mask") is not None:
        masks.append(np.asarray(info["action_mask"], dtype=bool))
    if not masks:
        return None
    return masks[0] if len(masks) == 1 else masks[0] & masks[1]


def _valid_choice(n: int, mask: np.ndarray, rng: np.random.Generator, what: str) -> int:
    valid = np.flatnonzero(mask)
    if mask.shape != (n,):
        raise ValueError(f"{what}: the action mask has shape {mask.shape}, expected ({n},).")
    if not valid.size:
        raise ValueError(f"{what}: the action mask allows no action.")
    return int(valid[rng.integers(valid.size)])


def sample_action(
    space: spaces.Space, rng: np.random.Generator, mask: np.ndarray | None = None, agent: str = "agent"
) -> Any:
    """A uniform valid action of ``space`` drawn from ``rng`` (reproducible, unlike ``space.sample()``).

    :param space: the agent's action space.
    :param rng: the generator to draw from.
    :param mask: the agent's valid actions (:func:`env_action_mask`): for ``Discrete`` one flag per
        action, for ``MultiDiscrete`` the components' flags one after another (sb3-contrib's
        convention); ``None``: every action.
    :param agent: the agent's name, for the error messages.
    :raises ValueError: if the mask has the wrong size or allows no action.
    :raises TypeError: for a mask on another kind of space.
    """
    if isinstance(space, spaces.Discrete):
        if mask is None:
            return np.int64(space.start + rng.integers(space.n))
        return np.int64(space.start + _valid_choice(int(space.n), mask, rng, agent))
    if isinstance(space, spaces.MultiDiscrete):
        if mask is None:
            return (space.start + rng.integers(space.nvec)).astype(space.dtype)
        sizes = [int(n) for n in np.ravel(space.nvec)]
        if mask.size != sum(sizes):
            raise ValueError(
                f"{agent}: the action mask has {mask.size} flags, expected {sum(sizes)} (one per "
                f"choice of each component of {space})."
            )
        parts = np.split(mask.ravel(), np.cumsum(sizes)[:-1])
        choice = [
            _valid_choice(n, part, rng, f"{agent} (component {k})")
            for k, (n, part) in enumerate(zip(sizes, parts, strict=True))
        ]
        return (np.ravel(space.start) + np.array(choice)).reshape(space.shape).astype(space.dtype)
    if mask is not None:
        raise TypeError(f"{agent}: action masks are supported on Discrete and MultiDiscrete actions, not {space}.")
    if isinstance(space, spaces.MultiBinary):
        return rng.integers(0, 2, space.shape).astype(space.dtype)
    if isinstance(space, spaces.Box):
        low = np.where(np.isfinite(space.low), space.low, -1.0)
        high = np.where(np.isfinite(space.high), space.high, 1.0)
        return rng.uniform(low, high).astype(space.dtype)
    space.seed(int(rng.integers(2**31)))
    return space.sample()


#: the spawn key of the others' stream: apart from the env's own generator, seeded with the same integer
_OTHERS_STREAM = (1,)


def others_generator(seed: int | None) -> np.random.Generator:
    """The generator of ``others="random"`` for an episode reset with ``seed``: the one seeding rule.

    Its stream is derived from ``seed`` apart from the env's: PettingZoo envs seed their own
    generator with ``seeding.np_random(seed)``, and drawing the others' actions from that same
    stream would correlate them with the env's randomness (e.g. LBF's food positions). Training,
    evaluation and distillation all draw an episode's others from ``others_generator(its reset
    seed)``, so an episode's others act alike whichever path or copy of a batch plays it.
    ``None``: unseeded.
    """
    if seed is None:
        return np.random.default_rng()
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=_OTHERS_STREAM))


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
    :param rng: the generator of ``others="random"`` (the env copy's, or the episode's in evaluation).
    :raises ValueError: if a callable ``others`` leaves out an agent.
    """
    if options.learners is None:
        return {}
    learners = set(options.learners)
    others = [a for a in agents if a not in learners]
    if not others:
        return {}
    if options.others == "random":  # valid actions only, as the learners are held to
        return {
            a: sample_action(action_space(a), rng, env_action_mask(observations.get(a), infos.get(a)), a)
            for a in others
        }
    given = options.others(
        {a: observations[a] for a in others if a in observations}, {a: infos.get(a, {}) for a in others}
    )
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
