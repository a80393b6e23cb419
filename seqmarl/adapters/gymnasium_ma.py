"""Gymnasium multi-agent envs (LBF, RWARE, ...) as PettingZoo ``ParallelEnv`` s.

Many MARL benchmarks (level-based foraging ``lbforaging``, the robotic warehouse ``rware``) are
single Gymnasium envs that speak for all agents at once: ``Tuple`` observation and action spaces
(one entry per agent), a list of rewards, and one ``terminated`` / ``truncated`` flag (or one per
agent). :class:`GymnasiumMultiAgentEnv` turns such an env into a plain PettingZoo parallel env, so
``SequentialEnv``, ``JointPolicy``, the SuperSuit route and PettingZoo's tests all take it.

Conventions, as in the EPyMARL benchmark suite (Papoudakis et al.) that reports these envs:

- the **team reward** is the sum of the agents' rewards: wrap with ``team_reward="sum"`` (the zoo
  configs of the ``lbf/...`` and ``rware/...`` ids do);
- an episode that reaches the **time limit** (``max_episode_steps``; default the env's own: 50
  real steps for LBF, 500 for RWARE) is *truncated*, not terminated, even where the env itself
  reports ``terminated`` then (both LBF and RWARE do), so SB3 bootstraps its value;
- the global **state** is the concatenation of the agents' observations (``state()`` /
  ``state_space``), for ``include_state=True``.

.. code-block:: python

    from seqmarl.adapters.gymnasium_ma import GymnasiumMultiAgentEnv
    env = SequentialEnv(GymnasiumMultiAgentEnv("Foraging-8x8-2p-3f-v3"), team_reward="sum")

Needs the family's package: ``pip install "seqmarl[lbf]"`` (lbforaging) or ``"seqmarl[rware]"``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

#: the package that registers each family's Gymnasium ids, and the extra that installs it
FAMILIES = {"Foraging": ("lbforaging", "lbf"), "rware": ("rware", "rware")}

MaskFn = Callable[[gym.Env], Sequence[np.ndarray]]
"""``masks(env) -> one boolean mask per agent`` of the actions valid now."""


def make_gymnasium_env(env_id: str, **kwargs: Any) -> gym.Env:
    """``gymnasium.make(env_id)``, importing the family's package first (it registers the ids).

    :raises ImportError: naming the extra to install, when the family's package is missing.
    """
    for prefix, (package, extra) in FAMILIES.items():
        if env_id.startswith(prefix):
            try:
                importlib.import_module(package)
            except ImportError as exc:
                raise ImportError(
                    f'{env_id!r} needs the {package} package: pip install "seqmarl[{extra}]" ({exc}).'
                ) from exc
    return gym.make(env_id, disable_env_checker=True, **kwargs)


def lbf_action_masks(env: gym.Env) -> list[np.ndarray]:
    """LBF's valid actions of each agent now (moves into walls, food or agents; loading next to food)."""
    foraging: Any = env.unwrapped
    actions = np.arange(foraging.action_space[0].n)
    valid = [[getattr(a, "value", a) for a in foraging._valid_actions[player]] for player in foraging.players]
    return [np.isin(actions, agent_valid) for agent_valid in valid]


def _time_limit(env: gym.Env) -> int | None:
    spec = getattr(env, "spec", None)
    if spec is not None and spec.max_episode_steps:
        return int(spec.max_episode_steps)
    for name in ("_max_episode_steps", "max_steps"):  # LBF, RWARE
        value = getattr(env.unwrapped, name, None)
        if isinstance(value, int | np.integer) and value > 0:
            return int(value)
    return None


def _per_agent(value: Any, n: int, what: str) -> list[bool]:
    if isinstance(value, list | tuple | np.ndarray):
        if len(value) != n:
            raise ValueError(f"The env returned {len(value)} {what} flags for {n} agents.")
        return [bool(v) for v in value]
    return [bool(value)] * n


class GymnasiumMultiAgentEnv(ParallelEnv):
    """A Gymnasium env with ``Tuple`` spaces for ``n`` agents, as a PettingZoo ``ParallelEnv``.

    :param env: the Gymnasium env, or its id (its package is imported to register it).
    :param agent_names: names of the agents (default ``agent_0 ... agent_{n-1}``).
    :param max_episode_steps: time limit in real steps (episodes that reach it are truncated);
        default: the env's own; ``0``: none.
    :param action_masks: ``masks(env) -> one boolean mask per agent``, put in each agent's
        ``infos[agent]["action_mask"]`` (e.g. :func:`lbf_action_masks`); ``None``: no masks.
    :param make_kwargs: keyword arguments of ``gymnasium.make`` when ``env`` is an id.
    """

    metadata = {"name": "gymnasium_multi_agent", "render_modes": ["human", "rgb_array"]}

    def __init__(
        self,
        env: gym.Env | str,
        agent_names: Sequence[str] | None = None,
        max_episode_steps: int | None = None,
        action_masks: MaskFn | None = None,
        **make_kwargs: Any,
    ) -> None:
        self.env = make_gymnasium_env(env, **make_kwargs) if isinstance(env, str) else env
        observation_space, action_space = self.env.observation_space, self.env.action_space
        if not isinstance(observation_space, spaces.Tuple) or not isinstance(action_space, spaces.Tuple):
            raise TypeError(
                f"{type(self.env.unwrapped).__name__} is not a Gymnasium multi-agent env: its observation and "
                f"action spaces must be Tuples with one entry per agent (got {observation_space} and {action_space})."
            )
        n = len(observation_space.spaces)
        if len(action_space.spaces) != n:
            raise ValueError(f"The env has {n} observation spaces but {len(action_space.spaces)} action spaces.")
        names = list(agent_names) if agent_names is not None else [f"agent_{i}" for i in range(n)]
        if len(names) != n:
            raise ValueError(f"agent_names has {len(names)} names for the env's {n} agents.")
        self.possible_agents = names
        self.agents: list[str] = []
        self._observation_spaces = dict(zip(names, observation_space.spaces, strict=True))
        self._action_spaces = dict(zip(names, action_space.spaces, strict=True))
        self.max_episode_steps = _time_limit(self.env) if max_episode_steps is None else (max_episode_steps or None)
        self.action_mask_fn = action_masks
        self.state_space = spaces.flatten_space(observation_space)
        self.render_mode = getattr(self.env, "render_mode", None)
        self.metadata = {**self.metadata, "name": getattr(getattr(self.env, "spec", None), "id", None) or "gymnasium"}
        self._steps = 0
        self._observations: tuple[Any, ...] = ()

    def observation_space(self, agent: str) -> spaces.Space:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._action_spaces[agent]

    def state(self) -> np.ndarray:
        """The agents' observations, concatenated (EPyMARL's state for envs that have none)."""
        return np.asarray(spaces.flatten(self.env.observation_space, self._observations), dtype=np.float32)

    def _infos(self, info: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
        infos = {agent: dict(info) for agent in self.agents}  # a copy per agent: nothing shared
        if self.action_mask_fn is not None and self.agents:
            masks = self.action_mask_fn(self.env)
            for agent, mask in zip(self.possible_agents, masks, strict=True):
                if agent in infos:
                    infos[agent]["action_mask"] = np.asarray(mask, dtype=np.int8)
        return infos

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        observations, info = self.env.reset(seed=seed, options=options)
        self._observations, self._steps = tuple(observations), 0
        self.agents = list(self.possible_agents)
        return dict(zip(self.agents, self._observations, strict=True)), self._infos(info)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        acting = list(self.agents)
        missing = [agent for agent in acting if agent not in actions]
        if missing:
            raise ValueError(f"No action for the agents {missing}: pass one action per agent in env.agents.")
        observations, reward, terminated, truncated, info = self.env.step(tuple(actions[a] for a in acting))
        self._observations, self._steps = tuple(observations), self._steps + 1
        n = len(self.possible_agents)
        given: Any = reward  # the convention: a list of rewards, one per agent (or one shared number)
        rewards = list(given) if isinstance(given, list | tuple | np.ndarray) else [given] * n
        terminations = _per_agent(terminated, n, "terminated")
        truncations = _per_agent(truncated, n, "truncated")
        if self.max_episode_steps is not None and self._steps >= self.max_episode_steps:
            # the time limit: truncated (SB3 bootstraps), whatever flag the env set for it
            truncations, terminations = [True] * n, [False] * n
        index = {a: k for k, a in enumerate(self.possible_agents)}
        result = (
            {a: self._observations[index[a]] for a in acting},
            {a: float(rewards[index[a]]) for a in acting},
            {a: terminations[index[a]] for a in acting},
            {a: truncations[index[a]] for a in acting},
        )
        self.agents = [a for a in acting if not (terminations[index[a]] or truncations[index[a]])]
        return (*result, self._infos(info) | {a: dict(info) for a in acting if a not in self.agents})

    def render(self) -> Any:
        return self.env.render()

    def close(self) -> None:
        self.env.close()
