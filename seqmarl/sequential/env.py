"""``SequentialEnv``: the sequential transformation (the paper's Algorithm 1) as a Gymnasium env."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded
from pettingzoo.utils.env import ParallelEnv
from typing_extensions import Unpack

from seqmarl.sequential.backends import LocalEnvBatch
from seqmarl.sequential.contract import ContractLevel
from seqmarl.sequential.encoding import SequentialEncoder
from seqmarl.sequential.engine import RoundEngine, TransformationAttributes
from seqmarl.sequential.options import OptionKeywords, SequentialOptions


class EpisodeOverError(ResetNeeded, ValueError):
    """``step()`` was called before ``reset()`` or after the episode ended."""


def transformed_gamma(gamma: float, n_agents: int) -> float:
    """Discount factor of the transformed MDP: ``gamma ** (1 / n_agents)``.

    A real env step of all agents takes ``n_agents`` sub-steps, so it is discounted by ``gamma``
    as in the original problem (Definition A.1 of the paper). With departures, a round of
    ``k < n_agents`` live agents takes ``k`` sub-steps: that real step is discounted by
    ``gamma ** (k / n_agents)``.

    :param gamma: discount factor of the multi-agent problem, in (0, 1].
    :param n_agents: number of agents (sub-steps per real step).
    :return: the per-sub-step discount factor.
    """
    if not 0.0 < gamma <= 1.0:
        raise ValueError(f"gamma must be in (0, 1], got {gamma}.")
    if int(n_agents) != n_agents or n_agents < 1:
        raise ValueError(f"n_agents must be a positive integer, got {n_agents}.")
    return float(gamma ** (1.0 / n_agents))


def _row(observations: Any) -> Any:
    """Row 0 of a batch of observations (flat array or dict of arrays)."""
    if isinstance(observations, dict):
        return {name: part[0] for name, part in observations.items()}
    return observations[0]


class SequentialEnv(TransformationAttributes, gym.Env):
    """A PettingZoo env seen by one learner that picks the agents' actions one after another.

    Each real env step becomes a round of sub-steps, one per live agent: at every sub-step the
    learner sees the acting agent's own observation, which agent acts, and the actions already
    chosen this round (see :mod:`seqmarl.sequential.encoding`). Intermediate sub-steps give
    reward 0; the last one steps the PettingZoo env with the joint action and returns the team
    reward. Discount with :func:`transformed_gamma`; SB3's ``n_steps``, ``buffer_size``,
    ``learning_starts``, ``train_freq``... count sub-steps.

    .. code-block:: python

        env = SequentialEnv(my_pettingzoo_parallel_env)          # or SequentialEnv(env, order="random")
        model = PPO("MlpPolicy", env, gamma=transformed_gamma(0.99, env.n_agents))
        model.learn(20_000)

    :param env: a PettingZoo ``ParallelEnv`` (or ``AECEnv``, converted with ``aec_to_parallel``).
    :param options: the transformation's :class:`~seqmarl.SequentialOptions`, all eight of them:
        ``order`` (acting order), ``team_reward``, ``include_state`` (global state),
        ``observation_mode`` (flat or dict), ``share_actions``, ``learners`` (a team),
        ``others`` (what the other agents do) and ``agent_id`` (the acting agent's one-hot id);
        see the guide page "Options and observations".
    :param check_env_contract: how strictly the env's results are checked against its declared
        agents and spaces: ``"cheap"`` (default: agents, observation shapes, dtype kinds, Discrete
        ranges), ``"full"`` (also gymnasium's ``space.contains``) or ``"off"``
        (see :mod:`seqmarl.sequential.contract`).
    :param keywords: or the same options as keywords (``order="random"``...), not both.
    """

    def __init__(
        self,
        env: Any,
        options: SequentialOptions | None = None,
        check_env_contract: ContractLevel = "cheap",
        **keywords: Unpack[OptionKeywords],
    ) -> None:
        super().__init__()
        self.options = SequentialOptions.build(options, **keywords)
        batch = LocalEnvBatch.of(env)
        self.parallel_env: ParallelEnv = batch.envs[0]
        self._engine = RoundEngine(batch, self.options, check_env_contract=check_env_contract)
        self.encoder: SequentialEncoder = self._engine.encoder
        self.observation_space = self.encoder.observation_space
        self.action_space = self.encoder.action_space
        self.metadata = dict(getattr(self.parallel_env, "metadata", {}) or {})
        self.render_mode = getattr(self.parallel_env, "render_mode", None)
        self._running = False

    @property
    def real_steps(self) -> int:
        """Real env steps taken over this wrapper's lifetime (sub-steps are ``n`` times more)."""
        return int(self._engine.real_steps[0])

    @property
    def acting_agent(self) -> str | None:
        """The agent whose action the next ``step()`` sets (``None`` once the episode is over)."""
        return self._engine.acting_agents()[0] if self._running else None

    @property
    def np_random(self) -> np.random.Generator:
        """The generator of the random acting orders (``order="random"``): the env's randomness,
        seeded by ``reset(seed=...)`` as gymnasium seeds ``np_random``."""
        return self._engine.order_rng(0)

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        self._engine.set_order_rng(0, value)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)  # gymnasium's bookkeeping (np_random_seed); the engine seeds the orders
        self._running = False
        info = self._engine.reset([0], [seed], [options])[0]
        self._running = True
        return _row(self._engine.observe()), info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if not self._running:
            raise EpisodeOverError(
                "step() was called before reset() or after the episode ended: call env.reset() first "
                "(SB3's VecEnvs do this automatically)."
            )
        outcome = self._engine.step(np.asarray(action)[None])
        reward, info = float(outcome.rewards[0]), outcome.infos[0]
        if outcome.ended:
            self._running = False
            terminated = outcome.terminated[0]
            return outcome.final_observations[0], reward, terminated, not terminated, info
        return _row(self._engine.observe()), reward, False, False, info

    def action_masks(self) -> np.ndarray:
        """Valid actions of the acting agent (the method sb3-contrib's MaskablePPO looks for).

        Merges the agent's own action count with any env mask (an ``"action_mask"`` in a dict
        observation or in the agent's infos). Once the episode is over, every action is valid.
        """
        if not self._running:
            return np.ones(self.encoder.action_encoding_dim, dtype=bool)
        return self._engine.action_masks()[0]

    def render(self) -> Any:
        return self.parallel_env.render()

    def close(self) -> None:
        self.parallel_env.close()
