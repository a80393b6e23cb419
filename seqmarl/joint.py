"""Acting and evaluating a sequentially trained model in the original PettingZoo env."""

from __future__ import annotations

import inspect
import itertools
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm

from seqmarl.sequential.env import SequentialEnv, as_parallel_env
from seqmarl.sequential.round import (
    Round,
    checked_team_reward,
    draw_order,
    live_agents,
    resolve_order,
    resolve_team_reward,
)


def _same_space(a: spaces.Space, b: spaces.Space) -> bool:
    if type(a) is not type(b):
        return False
    if isinstance(a, spaces.Dict):
        assert isinstance(b, spaces.Dict)
        return a.spaces.keys() == b.spaces.keys() and all(_same_space(a[k], b[k]) for k in a.spaces)
    return a.shape == b.shape and (not isinstance(a, spaces.Discrete) or a == b)


class JointPolicy:
    """The joint policy of a model trained on a :class:`~seqmarl.SequentialEnv`.

    Given the PettingZoo observation dict of one real step, the agents choose their actions one
    after another, exactly as in training (same encoder, same acting order, same masks).

    .. code-block:: python

        policy = JointPolicy(model, SequentialEnv(par_env))
        observations, infos = par_env.reset(seed=0)
        actions = policy.predict(observations, infos=infos)  # {agent: action}

    :param model: an SB3 / sb3-contrib model trained on a ``SequentialEnv``.
    :param env: the ``SequentialEnv`` it was trained on (or one built the same way), or the
        PettingZoo env, then wrapped with ``wrapper_kwargs``.
    :param seed: seed of the generator that draws ``order="random"`` permutations.
    :param wrapper_kwargs: ``SequentialEnv`` options when ``env`` is a PettingZoo env.
    """

    def __init__(self, model: BaseAlgorithm, env: Any, seed: int | None = None, **wrapper_kwargs: Any) -> None:
        if isinstance(env, SequentialEnv):
            if wrapper_kwargs:
                raise ValueError(
                    f"Options {sorted(wrapper_kwargs)} were given with an already built SequentialEnv: "
                    "pass them to SequentialEnv instead."
                )
            sequential = env
        else:
            sequential = SequentialEnv(env, **wrapper_kwargs)
        if not isinstance(model, BaseAlgorithm):
            raise TypeError(f"model must be a Stable-Baselines3 algorithm, got {type(model).__name__}.")
        self.encoder = sequential.encoder
        self.order = sequential.order
        self.team_reward = sequential.team_reward
        self._order_fn = resolve_order(sequential.order)
        self._team_reward_fn = resolve_team_reward(sequential.team_reward)
        if not _same_space(model.observation_space, self.encoder.observation_space) or not _same_space(
            model.action_space, self.encoder.action_space
        ):
            raise ValueError(
                f"The model's spaces (observation {model.observation_space}, action {model.action_space}) "
                f"do not match this SequentialEnv's (observation {self.encoder.observation_space}, action "
                f"{self.encoder.action_space}). Use the env and wrapper options the model was trained with."
            )
        self.model = model
        self._uses_masks = "action_masks" in inspect.signature(model.predict).parameters
        self._rng = np.random.default_rng(seed)

    @property
    def possible_agents(self) -> tuple[str, ...]:
        return self.encoder.agents

    @property
    def team_reward_fn(self) -> Any:
        """The team-reward aggregation of a step's reward dict (``SequentialEnv``'s ``team_reward``)."""
        return self._team_reward_fn

    def new_round(
        self,
        observations: Mapping[str, Any],
        infos: Mapping[str, Any] | None = None,
        state: Any = None,
        agents: Sequence[str] | None = None,
        order: Sequence[str] | None = None,
    ) -> Round:
        """Start a round for the given raw observations (the live agents, in acting order)."""
        if self.encoder.includes_state and state is None:
            raise ValueError("This policy observes the global state: pass state=env.state().")
        live = live_agents(self.encoder.agents, list(observations) if agents is None else agents)
        acting_order = draw_order(self._order_fn, live, self._rng) if order is None else list(order)
        return Round(self.encoder, acting_order, observations, infos, state)

    def predict(
        self,
        observations: Mapping[str, Any],
        deterministic: bool = True,
        infos: Mapping[str, Any] | None = None,
        state: Any = None,
        agents: Sequence[str] | None = None,
    ) -> dict[str, Any]:
        """Actions of the live agents for one real env step.

        :param observations: the PettingZoo observation dict.
        :param deterministic: greedy actions (``True``) or samples of the policy.
        :param infos: the PettingZoo info dict (action masks in infos are honoured).
        :param state: the env's ``state()``, needed when the model observes it.
        :param agents: the live agents (default: the keys of ``observations``).
        :return: ``{agent: action}`` in each agent's own action space.
        """
        current = self.new_round(observations, infos, state, agents)
        self.play_rounds([current], deterministic)
        return current.joint_action

    def play_rounds(self, rounds: Sequence[Round], deterministic: bool = True) -> None:
        """Complete several rounds at once, querying the model once per sub-step for all of them.

        Each round is walked by its own :meth:`Round.observation`, :meth:`Round.action_mask` and
        :meth:`Round.act`; only the model calls are shared: at every sub-step, the acting agents of
        all unfinished rounds are one batch (:meth:`predict` is one round of it).

        :param rounds: rounds from :meth:`new_round` (e.g. of several env copies); completed in place.
        :param deterministic: greedy actions (``True``) or samples of the policy.
        """
        while True:
            pending = [current for current in rounds if not current.complete]
            if not pending:
                return
            observations = [current.observation() for current in pending]
            if isinstance(observations[0], Mapping):
                batch: Any = {key: np.stack([o[key] for o in observations]) for key in observations[0]}
            else:
                batch = np.stack(observations)
            kwargs: dict[str, Any] = {}
            if self._uses_masks:
                kwargs["action_masks"] = np.stack([current.action_mask() for current in pending])
            actions, _ = self.model.predict(batch, deterministic=deterministic, **kwargs)
            for current, action in zip(pending, actions, strict=True):
                current.act(action)

    def predict_batch(
        self,
        observations: Sequence[Mapping[str, Any]],
        deterministic: bool = True,
        infos: Sequence[Mapping[str, Any] | None] | None = None,
        states: Sequence[Any] | None = None,
        agents: Sequence[Sequence[str] | None] | None = None,
    ) -> list[dict[str, Any]]:
        """:meth:`predict` for several real steps at once (e.g. one per env copy).

        Rounds are drawn in the given order (so ``order="random"`` permutations come from the
        generator as ``len(observations)`` calls of :meth:`predict` would draw them) and played
        with :meth:`play_rounds`: one model query per sub-step for all of them. Greedy actions
        are those of :meth:`predict`, row by row.

        :param observations: one PettingZoo observation dict per real step.
        :param deterministic: greedy actions (``True``) or samples of the policy.
        :param infos: one info dict per real step (or ``None``).
        :param states: one ``state()`` per real step, when the model observes it.
        :param agents: the live agents of each real step (default: the keys of its observations).
        :return: one ``{agent: action}`` per real step.
        """
        n = len(observations)
        for name, values in (("infos", infos), ("states", states), ("agents", agents)):
            if values is not None and len(values) != n:
                raise ValueError(f"{name} has {len(values)} entries for {n} observation dicts.")
        rounds = [
            self.new_round(
                observations[i],
                None if infos is None else infos[i],
                None if states is None else states[i],
                None if agents is None else agents[i],
            )
            for i in range(n)
        ]
        self.play_rounds(rounds, deterministic)
        return [current.joint_action for current in rounds]

    def action_probabilities(self, current: Round) -> np.ndarray:
        """The policy's distribution over the common (discrete) action space at a sub-step.

        Value-based models (DQN, QR-DQN) are greedy: their distribution is one-hot.
        """
        if not isinstance(self.encoder.action_space, spaces.Discrete):
            raise TypeError("action_probabilities() needs a Discrete common action space.")
        policy = self.model.policy
        observation = current.observation()
        if hasattr(policy, "get_distribution"):
            obs_tensor, _ = policy.obs_to_tensor(observation)
            kwargs = {"action_masks": current.action_mask()} if self._uses_masks else {}
            with th.no_grad():
                dist = policy.get_distribution(obs_tensor, **kwargs)  # type: ignore[operator]
            return dist.distribution.probs.cpu().numpy().reshape(-1)
        action, _ = self.model.predict(observation, deterministic=True)
        probs = np.zeros(self.encoder.action_space.n)
        probs[int(action)] = 1.0
        return probs

    def joint_action_probabilities(
        self, observations: Mapping[str, Any], infos: Mapping[str, Any] | None = None, state: Any = None
    ) -> np.ndarray:
        """Exact joint action distribution of one real step, by enumerating the rounds.

        Defined for Discrete agents that are all live. Axis ``i`` is ``possible_agents[i]``'s own
        action; common actions outside an agent's range count for the action they execute.
        With ``order="random"`` the result averages over all acting orders (uniform).

        :return: array of shape ``(k_1, ..., k_n)`` summing to 1.
        """
        live = live_agents(self.encoder.agents, list(observations))
        if live != list(self.encoder.agents):
            raise ValueError("joint_action_probabilities() needs every possible agent to be live.")
        space_sizes = [self.encoder.agent_action_spaces[a] for a in live]
        if not all(isinstance(s, spaces.Discrete) for s in space_sizes):
            raise TypeError("joint_action_probabilities() needs Discrete agents.")
        shape = tuple(int(s.n) for s in space_sizes)  # type: ignore[attr-defined]
        orders = (
            [list(p) for p in itertools.permutations(live)]
            if self.order == "random"
            else [draw_order(self._order_fn, live, self._rng)]
        )
        total = np.zeros(shape)
        for order in orders:
            total += self._enumerate(observations, infos, state, order, prefix=[], prob=1.0, shape=shape)
        return total / len(orders)

    def _enumerate(
        self,
        observations: Mapping[str, Any],
        infos: Mapping[str, Any] | None,
        state: Any,
        order: list[str],
        prefix: list[int],
        prob: float,
        shape: tuple[int, ...],
    ) -> np.ndarray:
        current = self.new_round(observations, infos, state, order=order)
        for choice in prefix:
            current.act(choice)
        result = np.zeros(shape)
        if current.complete:
            index = tuple(
                int(current.joint_action[a]) - int(self.encoder.agent_action_spaces[a].start)  # type: ignore[attr-defined]
                for a in self.encoder.agents
            )
            result[index] = prob
            return result
        for choice, p in enumerate(self.action_probabilities(current)):
            if p > 0.0:
                result += self._enumerate(observations, infos, state, order, [*prefix, choice], prob * p, shape)
        return result


def play_episodes(
    par_env: Any,
    possible_agents: Sequence[str],
    act: Callable[[Mapping[str, Any], Mapping[str, Any], list[str]], dict[str, Any]],
    team_reward_fn: Callable[[Mapping[str, float]], float],
    n_episodes: int,
    seed: int | None = None,
) -> tuple[list[float], list[int]]:
    """Play episodes in a PettingZoo env; the one evaluation loop of joint and decentralized policies.

    :param par_env: the PettingZoo parallel env.
    :param possible_agents: the policy's agents (live agents are taken in this order).
    :param act: ``act(observations, infos, live_agents) -> actions`` for one real step.
    :param team_reward_fn: aggregates a step's reward dict (see ``SequentialEnv``'s ``team_reward``).
    :param n_episodes: number of episodes; episode ``i`` is reset with ``seed + i``.
    :param seed: base seed (``None``: unseeded).
    :return: per-episode team returns and lengths in real steps.
    """
    returns: list[float] = []
    lengths: list[int] = []
    for episode in range(n_episodes):
        observations, infos = par_env.reset(seed=None if seed is None else seed + episode)
        live = live_agents(possible_agents, par_env.agents)
        total, length = 0.0, 0
        while live:
            actions = act(observations, infos, live)
            observations, rewards, terminations, truncations, infos = par_env.step(actions)
            length += 1
            total += checked_team_reward(team_reward_fn, rewards, length)
            live = live_agents(possible_agents, par_env.agents, terminations, truncations)
        returns.append(total)
        lengths.append(length)
    return returns, lengths


def evaluate_joint(
    model: BaseAlgorithm | JointPolicy,
    env: Any,
    n_eval_episodes: int = 10,
    deterministic: bool = True,
    seed: int | None = None,
    return_episode_rewards: bool = False,
    **wrapper_kwargs: Any,
) -> tuple[float, float] | tuple[list[float], list[int]]:
    """Team return of a sequentially trained model in the original PettingZoo env.

    The counterpart of SB3's ``evaluate_policy``: episodes are played in the PettingZoo env (not
    the wrapper), and the return sums the team reward (``SequentialEnv``'s ``team_reward``) of
    each real step.

    :param model: the model (or a :class:`JointPolicy` of it).
    :param env: a PettingZoo env, or a ``SequentialEnv`` (its PettingZoo env is used).
    :param n_eval_episodes: number of episodes.
    :param deterministic: greedy or stochastic actions.
    :param seed: episode ``i`` is reset with ``seed + i`` (``None``: unseeded).
    :param return_episode_rewards: return the per-episode returns and lengths (in real steps).
    :param wrapper_kwargs: ``SequentialEnv`` options when ``env`` is a PettingZoo env.
    :return: ``(mean, std)`` of the team return, or ``(returns, lengths)``.
    """
    if n_eval_episodes < 1:
        raise ValueError(f"n_eval_episodes must be at least 1, got {n_eval_episodes}.")
    policy = model if isinstance(model, JointPolicy) else JointPolicy(model, env, **wrapper_kwargs)
    par_env = env.parallel_env if isinstance(env, SequentialEnv) else as_parallel_env(env)
    if tuple(par_env.possible_agents) != policy.possible_agents:
        raise ValueError(
            f"The env's agents {list(par_env.possible_agents)} differ from the policy's "
            f"{list(policy.possible_agents)}: evaluate in the env the model was trained on."
        )

    def act(observations: Mapping[str, Any], infos: Mapping[str, Any], live: list[str]) -> dict[str, Any]:
        state = par_env.state() if policy.encoder.includes_state else None
        return policy.predict(observations, deterministic, infos=infos, state=state, agents=live)

    returns, lengths = play_episodes(
        par_env, policy.possible_agents, act, policy._team_reward_fn, n_eval_episodes, seed
    )
    if return_episode_rewards:
        return returns, lengths
    return float(np.mean(returns)), float(np.std(returns))
