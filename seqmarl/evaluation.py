"""Evaluation in the original PettingZoo env: the one episode loop, team returns, exact scores."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from seqmarl import checks
from seqmarl.joint import JointPolicy
from seqmarl.sequential.backends import EnvBatch
from seqmarl.sequential.env import SequentialEnv
from seqmarl.sequential.options import SequentialOptions
from seqmarl.sequential.parallel import as_parallel_env
from seqmarl.sequential.round import live_agents
from seqmarl.sequential.teams import learner_agents, learner_rewards, other_actions, others_generator
from seqmarl.sequential.vec_env import SequentialVecEnv

#: ``act(observations) -> {agent: action}``: a deterministic joint policy, as an exact scorer takes it
ActFn = Callable[[dict[str, Any]], Mapping[str, Any]]


@runtime_checkable
class ExactlyScorable(Protocol):
    """An env that scores a deterministic joint policy exactly (e.g. :class:`~seqmarl.envs.MatrixGame`).

    Evaluation callbacks, the command line and plots use these two methods, never the env's type.
    """

    def exact_score(self, act_fn: ActFn) -> float:
        """The exact return of the joint policy ``act_fn``."""
        ...

    def exact_optimum(self) -> float:
        """The best score any joint policy reaches."""
        ...


def exact_score(policy: JointPolicy, env: Any) -> float | None:
    """The exact score of ``policy``'s greedy joint actions, if ``env`` can score it (else ``None``).

    With teams the other agents' actions come from the ``others`` callable, so the score stays
    exact; with ``others="random"`` no deterministic joint policy exists and the score is ``None``.
    """
    if not isinstance(env, ExactlyScorable):
        return None
    options = policy.options
    if options.learners is None:
        return float(env.exact_score(lambda observations: policy.predict(observations, deterministic=True)))
    others = options.others
    if isinstance(others, str):  # "random": a sample, not an exact score
        return None
    learners = set(options.learners)

    def joint(observations: dict[str, Any]) -> dict[str, Any]:
        acting = policy.predict(observations, deterministic=True)
        rest = {a: o for a, o in observations.items() if a not in learners}
        return {**acting, **(others(rest, {a: {} for a in rest}) if rest else {})}

    return float(env.exact_score(joint))


#: the default guard of the evaluation loop: an episode still running after this many real
#: steps is taken for one that never ends (an env without a time limit)
MAX_EPISODE_STEPS = 100_000


class EpisodeLimitError(RuntimeError):
    """An evaluation episode ran past ``max_episode_steps`` real steps (the env never ends it)."""


#: ``callback(infos)`` with the PettingZoo info dict of each episode's last step
EpisodeEndCallback = Callable[[Mapping[str, Any]], None]


class WinRate:
    """An episode-end callback that counts the won episodes: a family's ``battle_won`` info (SMAX).

    .. code-block:: python

        wins = WinRate()
        evaluate_joint(policy, SmaxParallelEnv("3m"), n_eval_episodes=32, episode_end_callback=wins)
        wins.rate  # the win rate SMAX papers report (None: the env reports no outcome)

    :param key: the info key that is true on the last step of a won episode (in any agent's info).
    """

    def __init__(self, key: str = "battle_won") -> None:
        self.key = key
        self.episodes = 0
        self.won = 0

    def __call__(self, infos: Mapping[str, Any]) -> None:
        outcomes = [info[self.key] for info in infos.values() if isinstance(info, Mapping) and self.key in info]
        if outcomes:
            self.episodes += 1
            self.won += bool(any(outcomes))

    @property
    def rate(self) -> float | None:
        """Won episodes / episodes with an outcome (``None`` when none had one)."""
        return self.won / self.episodes if self.episodes else None


def play_episodes(
    par_env: Any,
    possible_agents: Sequence[str],
    act: Callable[[Mapping[str, Any], Mapping[str, Any], list[str]], dict[str, Any]],
    options: SequentialOptions,
    n_episodes: int,
    seed: int | None = None,
    max_episode_steps: int | None = MAX_EPISODE_STEPS,
    episode_end_callback: EpisodeEndCallback | None = None,
) -> tuple[list[float], list[int]]:
    """Play episodes in a PettingZoo env; the one evaluation loop of joint and decentralized policies.

    :param par_env: the PettingZoo parallel env.
    :param possible_agents: the policy's agents (live agents are taken in this order).
    :param act: ``act(observations, infos, live_agents) -> actions`` for one real step.
    :param options: the sequential options whose team reward aggregates a step's rewards.
    :param n_episodes: number of episodes; episode ``i`` is reset with ``seed + i``.
    :param seed: base seed (``None``: unseeded).
    :param max_episode_steps: the guard against an episode that never ends (``None``: none).
    :param episode_end_callback: called with each episode's last info dict (e.g. :class:`WinRate`).
    :return: per-episode team returns and lengths in real steps.
    :raises EpisodeLimitError: when an episode runs past ``max_episode_steps``.
    """
    returns: list[float] = []
    lengths: list[int] = []
    for episode in range(n_episodes):
        episode_seed = None if seed is None else seed + episode
        observations, infos = par_env.reset(seed=episode_seed)
        rng = others_generator(episode_seed)  # the other team's random actions (options.learners)
        live = live_agents(possible_agents, par_env.agents)
        total, length = 0.0, 0
        while live:
            actions = act(observations, infos, live)
            actions.update(other_actions(options, par_env.action_space, par_env.agents, observations, infos, rng))
            observations, rewards, terminations, truncations, infos = par_env.step(actions)
            length += 1
            total += options.checked_team_reward(learner_rewards(options, rewards), length)
            live = live_agents(possible_agents, par_env.agents, terminations, truncations)
            if max_episode_steps is not None and live and length >= max_episode_steps:
                raise EpisodeLimitError(
                    f"An evaluation episode of {type(par_env).__name__} did not end after {length} real steps: the "
                    "env has no time limit. Give it one (e.g. max_steps= or max_cycles=, or a PettingZoo wrapper) "
                    "or raise max_episode_steps (seqmarl enjoy --max-episode-steps)."
                )
        returns.append(total)
        lengths.append(length)
        if episode_end_callback is not None:
            episode_end_callback(infos)
    return returns, lengths


def evaluate_joint(
    model: BaseAlgorithm | JointPolicy,
    env: Any,
    n_eval_episodes: int = 10,
    deterministic: bool = True,
    seed: int | None = None,
    return_episode_rewards: bool = False,
    options: SequentialOptions | Mapping[str, Any] | None = None,
    max_episode_steps: int | None = MAX_EPISODE_STEPS,
    episode_end_callback: EpisodeEndCallback | None = None,
    **option_keywords: Any,
) -> tuple[float, float] | tuple[list[float], list[int]]:
    """Team return of a sequentially trained model in the original PettingZoo env.

    The counterpart of SB3's ``evaluate_policy``: episodes are played in the PettingZoo env (not
    the wrapper), and the return sums the team reward (the ``team_reward`` option) of each real
    step.

    :param model: the model (or a :class:`~seqmarl.JointPolicy` of it, which knows its options).
    :param env: a PettingZoo env, a ``SequentialEnv`` (its PettingZoo env is used), or a
        ``SequentialVecEnv`` (possibly in SB3 wrappers): its envs play the episodes side by side
        (a VMAS batch too), and it is reset at the end.
    :param n_eval_episodes: number of episodes.
    :param deterministic: greedy or stochastic actions.
    :param seed: episode ``i`` is reset with ``seed + i`` (``None``: unseeded).
    :param return_episode_rewards: return the per-episode returns and lengths (in real steps).
    :param options: the options the model was trained with, when ``env`` is a PettingZoo env
        and ``model`` is not a ``JointPolicy`` (or give them as keywords).
    :param max_episode_steps: the guard against an episode that never ends (``None``: none).
    :param episode_end_callback: called with each episode's last PettingZoo info dict, in episode
        order (e.g. :class:`WinRate` for SMAX's win rate).
    :return: ``(mean, std)`` of the team return, or ``(returns, lengths)``.
    :raises EpisodeLimitError: when an episode runs past ``max_episode_steps``.
    """
    checks.count("n_eval_episodes", n_eval_episodes)
    checks.seed("seed", seed)
    if isinstance(model, JointPolicy):
        if options is not None or option_keywords:
            raise ValueError("A JointPolicy knows its options: do not pass them to evaluate_joint as well.")
        policy = model
    else:
        policy = JointPolicy(model, env, options, **option_keywords)
    vec_env = getattr(env, "unwrapped", None)
    if isinstance(env, VecEnv) and isinstance(vec_env, SequentialVecEnv):
        returns, lengths = _batch_episodes(vec_env.batch, policy, n_eval_episodes, deterministic, seed,
                                           max_episode_steps, episode_end_callback)  # fmt: skip
        env.reset()  # the envs were played: back to the start of a fresh episode, as the vec env expects
    else:
        returns, lengths = _episodes(env, policy, n_eval_episodes, deterministic, seed, max_episode_steps,
                                     episode_end_callback)  # fmt: skip
    if return_episode_rewards:
        return returns, lengths
    return float(np.mean(returns)), float(np.std(returns))


def _episodes(
    env: Any,
    policy: JointPolicy,
    n: int,
    deterministic: bool,
    seed: int | None,
    max_episode_steps: int | None,
    episode_end_callback: EpisodeEndCallback | None,
) -> tuple[list[float], list[int]]:
    par_env = env.parallel_env if isinstance(env, SequentialEnv) else as_parallel_env(env)
    if tuple(learner_agents(par_env.possible_agents, policy.options)) != policy.possible_agents:
        raise ValueError(
            f"The env's agents {list(par_env.possible_agents)} differ from the policy's "
            f"{list(policy.possible_agents)}: evaluate in the env the model was trained on."
        )

    def act(observations: Mapping[str, Any], infos: Mapping[str, Any], live: list[str]) -> dict[str, Any]:
        state = par_env.state() if policy.encoder.includes_state else None
        return policy.predict(observations, deterministic, infos=infos, state=state, agents=live)

    return play_episodes(par_env, policy.possible_agents, act, policy.options, n, seed, max_episode_steps,
                         episode_end_callback)  # fmt: skip


def _batch_episodes(
    batch: EnvBatch,
    policy: JointPolicy,
    n: int,
    deterministic: bool,
    seed: int | None,
    max_episode_steps: int | None,
    episode_end_callback: EpisodeEndCallback | None = None,
) -> tuple[list[float], list[int]]:
    """The episodes of :func:`play_episodes`, played by the envs of a batch side by side.

    Every copy resets and steps together (a VMAS batch steps all at once); episode ``k`` is the
    ``k % num_envs``-th copy's of wave ``k // num_envs``, reset with ``seed + k``.
    """
    agents, options, with_state = policy.possible_agents, policy.options, policy.encoder.includes_state
    if tuple(learner_agents(batch.spec.possible_agents, options)) != agents:
        raise ValueError(f"The vec env's agents {batch.spec.possible_agents} differ from the policy's {list(agents)}.")
    copies = list(range(batch.num_envs))
    spaces = batch.spec.action_spaces
    returns: list[float] = []
    lengths: list[int] = []
    while len(returns) < n:
        first = len(returns)
        seeds = [None if seed is None else seed + first + i for i in copies]
        results: list[Any] = batch.reset(copies, seeds, [None] * len(copies), with_state)
        rngs = [others_generator(s) for s in seeds]  # the other team's random actions, episode by episode
        live = [live_agents(agents, r.agents) for r in results]
        totals, steps = [0.0] * len(copies), [0] * len(copies)
        while any(live):
            active = [i for i in copies if live[i]]
            joints = policy.predict_batch(
                [results[i].observations for i in active], deterministic, [results[i].infos for i in active],
                [results[i].state for i in active] if with_state else None, [live[i] for i in active],
            )  # fmt: skip
            for i, joint in zip(active, joints, strict=True):
                joint.update(other_actions(options, spaces.__getitem__, results[i].agents, results[i].observations,
                                           results[i].infos, rngs[i]))  # fmt: skip
            for i, result in zip(active, batch.step(active, joints, with_state), strict=True):
                results[i] = result
                steps[i] += 1
                totals[i] += options.checked_team_reward(learner_rewards(options, result.rewards), steps[i])
                live[i] = live_agents(agents, result.agents, result.terminations, result.truncations)
                if max_episode_steps is not None and live[i] and steps[i] >= max_episode_steps:
                    raise EpisodeLimitError(
                        f"An evaluation episode did not end after {steps[i]} real steps: the env has no time limit."
                    )
        returns += totals[: n - first]
        lengths += steps[: n - first]
        if episode_end_callback is not None:
            for result in results[: n - first]:
                episode_end_callback(result.infos)
    return returns, lengths
