"""``SequentialEnv``: the sequential transformation (the paper's Algorithm 1) as a Gymnasium env."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded
from pettingzoo.utils.conversions import aec_to_parallel
from pettingzoo.utils.env import AECEnv, ParallelEnv

from seqmarl.sequential.encoding import ObservationMode, SequentialEncoder
from seqmarl.sequential.round import (
    Order,
    Round,
    TeamReward,
    checked_team_reward,
    draw_order,
    ended_by_termination,
    final_observation,
    live_agents,
    resolve_order,
    resolve_team_reward,
)


class EpisodeOverError(ResetNeeded, ValueError):
    """``step()`` was called before ``reset()`` or after the episode ended."""


def transformed_gamma(gamma: float, n_agents: int) -> float:
    """Discount factor of the transformed MDP: ``gamma ** (1 / n_agents)``.

    A real env step takes ``n_agents`` sub-steps, so one real step is discounted by ``gamma``
    as in the original problem (Definition A.1 of the paper).

    :param gamma: discount factor of the multi-agent problem, in (0, 1].
    :param n_agents: number of agents (sub-steps per real step).
    :return: the per-sub-step discount factor.
    """
    if not 0.0 < gamma <= 1.0:
        raise ValueError(f"gamma must be in (0, 1], got {gamma}.")
    if int(n_agents) != n_agents or n_agents < 1:
        raise ValueError(f"n_agents must be a positive integer, got {n_agents}.")
    return float(gamma ** (1.0 / n_agents))


def as_parallel_env(env: Any) -> ParallelEnv:
    """Accept a PettingZoo ``ParallelEnv`` (returned as is) or ``AECEnv`` (converted).

    :raises TypeError: for anything else, saying what to pass instead.
    """
    if isinstance(env, ParallelEnv):
        return env
    if isinstance(env, AECEnv):
        return aec_to_parallel(env)
    if isinstance(env, gym.Env):
        raise TypeError(
            f"{type(env).__name__} is a single-agent Gymnasium env; SequentialEnv wraps PettingZoo "
            "multi-agent envs. Pass a pettingzoo ParallelEnv or AECEnv (e.g. `module.parallel_env()`)."
        )
    raise TypeError(
        f"Expected a PettingZoo ParallelEnv or AECEnv, got {type(env).__name__}. "
        "Most PettingZoo packages build one with `module.parallel_env(...)`."
    )


def new_parallel_env(env_fn: Any, seen: set[int]) -> ParallelEnv:
    """Call a factory for one env copy; refuse an instance already built for another copy.

    :param env_fn: factory returning a PettingZoo env.
    :param seen: ids of the instances built so far for this vec env (updated).
    """
    env = as_parallel_env(env_fn())
    if id(env) in seen:
        raise ValueError(
            "env_fn returned the same PettingZoo env instance twice; every copy needs its own "
            "env. Pass a factory that builds a new one, e.g. `lambda: module.parallel_env()`."
        )
    seen.add(id(env))
    return env


class SequentialEnv(gym.Env):
    """A PettingZoo env seen by one learner that picks the agents' actions one after another.

    Each real env step becomes a round of sub-steps, one per live agent: at every sub-step the
    learner sees the acting agent's own observation, which agent acts, and the actions already
    chosen this round (see :mod:`seqmarl.sequential.encoding`). Intermediate sub-steps give
    reward 0; the last one steps the PettingZoo env with the joint action and returns the team
    reward. Discount with :func:`transformed_gamma`; SB3's ``n_steps``, ``buffer_size``,
    ``learning_starts``, ``train_freq``... count sub-steps.

    .. code-block:: python

        env = SequentialEnv(my_pettingzoo_parallel_env)
        model = PPO("MlpPolicy", env, gamma=transformed_gamma(0.99, env.n_agents))
        model.learn(20_000)

    :param env: a PettingZoo ``ParallelEnv`` (or ``AECEnv``, converted with ``aec_to_parallel``).
    :param order: acting order of a round: ``"fixed"`` (``possible_agents`` order), ``"random"``
        (a new seeded permutation every round) or ``callable(live_agents, rng) -> order``.
    :param team_reward: ``"mean"`` over the agents in the step's reward dict, ``"sum"``, or
        ``callable(rewards) -> float``.
    :param include_state: append the env's global ``state()`` to every observation.
    :param observation_mode: ``"flat"`` Box (``"MlpPolicy"``) or ``"dict"`` (``"MultiInputPolicy"``).
    :param share_actions: show the previous agents' actions (the transformation). ``False`` hides
        them: the independent-learners baseline with one shared policy.
    """

    def __init__(
        self,
        env: Any,
        order: Order = "fixed",
        team_reward: TeamReward = "mean",
        include_state: bool = False,
        observation_mode: ObservationMode = "flat",
        share_actions: bool = True,
    ) -> None:
        super().__init__()
        self.parallel_env = as_parallel_env(env)
        self.encoder = SequentialEncoder.from_parallel_env(
            self.parallel_env,
            include_state=include_state,
            share_actions=share_actions,
            observation_mode=observation_mode,
        )
        self.order = order
        self._order_fn = resolve_order(order)
        self.team_reward = team_reward
        self._team_reward_fn = resolve_team_reward(team_reward)
        self.observation_space = self.encoder.observation_space
        self.action_space = self.encoder.action_space
        self.metadata = dict(getattr(self.parallel_env, "metadata", {}) or {})
        self.render_mode = getattr(self.parallel_env, "render_mode", None)
        #: Real env steps taken over this wrapper's lifetime (sub-steps are ``n`` times more).
        self.real_steps = 0
        self._round: Round | None = None

    @property
    def n_agents(self) -> int:
        """Number of possible agents (sub-steps in a full round)."""
        return self.encoder.n_agents

    @property
    def acting_agent(self) -> str | None:
        """The agent whose action the next ``step()`` sets (``None`` once the episode is over)."""
        return None if self._round is None else self._round.acting_agent

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)  # seeds self.np_random, which draws random orders
        observations, infos = self.parallel_env.reset(seed=seed, options=options)
        live = live_agents(self.encoder.agents, self.parallel_env.agents)
        if not live:
            raise ValueError("The PettingZoo env has no live agents right after reset().")
        self._round = self._new_round(live, observations, infos)
        return self._round.observation(), {
            "acting_agent": self._round.acting_agent,
            "pettingzoo_infos": infos,
        }

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._round is None:
            raise EpisodeOverError(
                "step() was called before reset() or after the episode ended: call env.reset() first "
                "(SB3's VecEnvs do this automatically)."
            )
        current = self._round
        current.act(action)
        if not current.complete:
            return current.observation(), 0.0, False, False, {"acting_agent": current.acting_agent}

        observations, rewards, terminations, truncations, infos = self.parallel_env.step(current.joint_action)
        self.real_steps += 1
        reward = checked_team_reward(self._team_reward_fn, rewards, self.real_steps)
        info: dict[str, Any] = {
            "round_end": True,
            "joint_action": current.joint_action,
            "agent_rewards": dict(rewards),
            "pettingzoo_infos": infos,
        }
        live = live_agents(self.encoder.agents, self.parallel_env.agents, terminations, truncations)
        if live:
            self._round = self._new_round(live, observations, infos)
            info["acting_agent"] = self._round.acting_agent
            return self._round.observation(), reward, False, False, info

        # Episode over. "terminated" only if every agent that ended now was terminated; an
        # episode cut short by a time limit is "truncated", so SB3 bootstraps its value.
        ended = current.order
        terminated = ended_by_termination(ended, terminations)
        self._round = None
        info["acting_agent"] = None
        state = self.parallel_env.state() if self.encoder.includes_state else None
        final = final_observation(self.encoder, ended[0], observations, state)
        return final, reward, terminated, not terminated, info

    def action_masks(self) -> np.ndarray:
        """Valid actions of the acting agent (the method sb3-contrib's MaskablePPO looks for).

        Merges the agent's own action count with any env mask (an ``"action_mask"`` in a dict
        observation or in the agent's infos). Once the episode is over, every action is valid.
        """
        if self._round is None:
            return np.ones(self.encoder.action_encoding_dim, dtype=bool)
        return self._round.action_mask().copy()

    def render(self) -> Any:
        return self.parallel_env.render()

    def close(self) -> None:
        self.parallel_env.close()

    # ------------------------------------------------------------------ helpers
    def _new_round(self, live: list[str], observations: dict, infos: dict) -> Round:
        state = self.parallel_env.state() if self.encoder.includes_state else None
        return Round(self.encoder, draw_order(self._order_fn, live, self.np_random), observations, infos, state)
