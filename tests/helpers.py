"""The test suite's helpers, in one module that test modules import (they never import each other).

- :class:`ToyEnv`, a configurable PettingZoo env for testing the wrapper's semantics one by one (it
  records every joint action it receives, so tests can check exactly what the wrapper sent), and
  :data:`TOYS`, small envs that exercise one rule each;
- callbacks, acting orders, team rewards and scripted teams given to the CLI by import path
  (``tests.helpers:...``);
- :func:`assert_same` / :func:`without_time`, comparisons of observations and infos across the
  vectorised and the per-copy routes; :func:`is_png`;
- the interrupt tests' signal senders (:func:`send`, :class:`SignalAtStep`, :class:`InterruptingToy`).
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from pettingzoo import ParallelEnv
from stable_baselines3.common.callbacks import BaseCallback


class ToyEnv(ParallelEnv):
    """Agents ``a0..a{n-1}``; observations are seeded samples of each agent's space.

    :param n_agents: number of agents.
    :param action_spaces: per-agent action spaces (default ``Discrete(3)`` each).
    :param observation_spaces: per-agent observation spaces (default ``Box(-1, 1, (2,))`` each).
    :param episode_length: real steps until every remaining agent ends.
    :param truncate: end the episode by truncation (time limit) instead of termination.
    :param departures: ``{agent: real step}`` at which that agent terminates early.
    :param reward_fn: ``(t, actions) -> {agent: reward}``; default: every agent gets ``t``.
    :param mask_fn: ``(agent, t) -> mask`` of valid actions, put in infos (``mask_in="info"``) or in
        a ``Dict(observation, action_mask)`` observation (``mask_in="obs"``).
    :param with_state: provide ``state()`` / ``state_space``.
    """

    metadata = {"name": "toy_v0", "render_modes": ["ansi"]}

    def __init__(
        self,
        n_agents: int = 3,
        action_spaces: dict[str, spaces.Space] | None = None,
        observation_spaces: dict[str, spaces.Space] | None = None,
        episode_length: int = 4,
        truncate: bool = False,
        departures: dict[str, int] | None = None,
        reward_fn: Callable[[int, dict[str, Any]], dict[str, float]] | None = None,
        mask_fn: Callable[[str, int], np.ndarray] | None = None,
        mask_in: str = "info",
        with_state: bool = False,
        render_mode: str | None = None,
    ) -> None:
        self.possible_agents = [f"a{i}" for i in range(n_agents)]
        self._action_spaces = action_spaces or {a: spaces.Discrete(3) for a in self.possible_agents}
        own = observation_spaces or {a: spaces.Box(-1.0, 1.0, (2,), dtype=np.float32) for a in self.possible_agents}
        self._own_spaces = own
        self.mask_fn, self.mask_in = mask_fn, mask_in
        if mask_fn is not None and mask_in == "obs":
            self._observation_spaces: dict[str, spaces.Space] = {
                a: spaces.Dict(
                    {
                        "observation": own[a],
                        "action_mask": spaces.MultiBinary(int(self._action_spaces[a].n)),  # type: ignore[attr-defined]
                    }
                )
                for a in self.possible_agents
            }
        else:
            self._observation_spaces = dict(own)
        self.episode_length = episode_length
        self.truncate = truncate
        self.departures = departures or {}
        self.reward_fn = reward_fn
        self.render_mode = render_mode
        if with_state:
            self.state_space = spaces.Box(0.0, float(episode_length), (1,), dtype=np.float32)
        self.received: list[dict[str, Any]] = []
        self.reset_calls: list[tuple[int | None, dict | None]] = []
        self.closed = False
        self.t = 0
        self.agents: list[str] = []

    def observation_space(self, agent: str) -> spaces.Space:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._action_spaces[agent]

    def state(self) -> np.ndarray:
        if not hasattr(self, "state_space"):
            raise AttributeError("no state")
        return np.array([self.t], dtype=np.float32)

    def _observe(self) -> tuple[dict[str, Any], dict[str, Any]]:
        observations: dict[str, Any] = {}
        infos: dict[str, Any] = {}
        for agent in self.agents:
            own = self._own_spaces[agent].sample()
            infos[agent] = {"t": self.t}
            if self.mask_fn is not None:
                mask = np.asarray(self.mask_fn(agent, self.t), dtype=np.int8)
                if self.mask_in == "obs":
                    observations[agent] = {"observation": own, "action_mask": mask}
                    continue
                infos[agent]["action_mask"] = mask
            observations[agent] = own
        return observations, infos

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self.reset_calls.append((seed, options))
        if seed is not None:
            for i, agent in enumerate(self.possible_agents):
                self._own_spaces[agent].seed(seed + i)
        self.t = 0
        self.agents = list(self.possible_agents)
        return self._observe()

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if set(actions) != set(self.agents):
            raise AssertionError(f"expected actions for {self.agents}, got {sorted(actions)}")
        for agent, action in actions.items():
            if not self._action_spaces[agent].contains(action):
                raise AssertionError(f"{agent} got {action!r} outside {self._action_spaces[agent]}")
        self.received.append(dict(actions))
        self.t += 1
        if self.reward_fn is not None:
            rewards = self.reward_fn(self.t, actions)
        else:
            rewards = {agent: float(self.t) for agent in self.agents}
        done = self.t >= self.episode_length
        terminations = {a: (not self.truncate and done) or self.departures.get(a) == self.t for a in self.agents}
        truncations = {a: self.truncate and done and not terminations[a] for a in self.agents}
        self.agents = [a for a in self.agents if not (terminations[a] or truncations[a])]
        observations, infos = self._observe()
        # Final observations of the agents that just left, as PettingZoo envs usually return them.
        for agent in terminations:
            if agent not in observations:
                own = self._own_spaces[agent].sample()
                if self.mask_fn is not None and self.mask_in == "obs":
                    n = int(self._action_spaces[agent].n)  # type: ignore[attr-defined]
                    own = {"observation": own, "action_mask": np.ones(n, dtype=np.int8)}
                observations[agent] = own
                infos[agent] = {"t": self.t}
        return observations, rewards, terminations, truncations, infos

    def render(self) -> str:
        return f"t={self.t}"

    def close(self) -> None:
        self.closed = True


class PoisonWeightsCallback(BaseCallback):
    """Sets every policy weight to NaN after ``after`` steps: a run that diverges, on purpose."""

    def __init__(self, after: int = 1, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.after = after

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.after:
            with th.no_grad():
                for parameter in self.model.policy.parameters():
                    parameter.fill_(float("nan"))
        return True


class RecordBufferCallback(BaseCallback):
    """Records the class of the rollout buffer each training used (in :attr:`seen`, shared by all)."""

    seen: ClassVar[list[type]] = []

    def _on_training_start(self) -> None:
        RecordBufferCallback.seen.append(type(self.model.rollout_buffer))

    def _on_step(self) -> bool:
        return True


def random_actions(space, n, rng):
    if isinstance(space, spaces.Discrete):
        return rng.integers(0, space.n, n)
    if isinstance(space, spaces.MultiDiscrete):
        return rng.integers(0, space.nvec, (n, len(space.nvec)))
    return rng.uniform(-1, 1, (n, *space.shape)).astype(np.float32)


#: small envs that exercise one rule each (departures, time limits, masks, action and observation kinds)
TOYS = {
    "departures": lambda: ToyEnv(departures={"a1": 1, "a2": 3}, episode_length=5),
    "staggered_departures": lambda: ToyEnv(n_agents=4, departures={"a0": 2, "a3": 1}, episode_length=4),
    "truncation": lambda: ToyEnv(truncate=True, episode_length=3),
    "masks_in_infos": lambda: ToyEnv(
        action_spaces={"a0": spaces.Discrete(2), "a1": spaces.Discrete(4), "a2": spaces.Discrete(4)},
        mask_fn=lambda agent, t: [1, t % 2, 1, 0] if agent != "a0" else [t % 2, 1],
    ),
    "masks_in_obs": lambda: ToyEnv(mask_fn=lambda agent, t: [1, agent != "a1", t % 2], mask_in="obs"),
    "box": lambda: ToyEnv(
        action_spaces={
            "a0": spaces.Box(0, 5, (2,), np.float32),
            "a1": spaces.Box(-1, 1, (3,), np.float32),
            "a2": spaces.Box(-2, 2, (1,), np.float64),
        }
    ),
    "multidiscrete": lambda: ToyEnv(
        action_spaces={f"a{i}": spaces.MultiDiscrete([2, 3 + i], start=[i, 0]) for i in range(3)}
    ),
    "hetero_obs": lambda: ToyEnv(
        observation_spaces={
            "a0": spaces.Box(-1, 1, (2,), np.float32),
            "a1": spaces.Discrete(5),
            "a2": spaces.Box(0, 3, (4,), np.float32),
        }
    ),
}


def reverse_order(live: list[str], rng: np.random.Generator) -> list[str]:
    """An acting order by import path (``tests.helpers:reverse_order``): the live agents reversed."""
    return list(reversed(live))


def max_reward(rewards: dict[str, float]) -> float:
    """A team reward by import path (``tests.helpers:max_reward``)."""
    return max(rewards.values())


def first_actions(observations: dict[str, Any], infos: dict[str, Any]) -> dict[str, Any]:
    """A scripted team by import path (``tests.helpers:first_actions``): every agent plays action 0."""
    return dict.fromkeys(observations, 0)


def assert_same(a, b, where=""):
    """Recursive equality for observations, infos (dicts, arrays, numbers)."""
    if isinstance(a, Mapping):
        assert isinstance(b, Mapping) and set(a) == set(b), f"{where}: keys {sorted(a)} != {sorted(b)}"
        for key in a:
            assert_same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, np.ndarray | np.generic) or isinstance(b, np.ndarray | np.generic):
        np.testing.assert_array_equal(a, b, err_msg=where)
        assert np.asarray(a).dtype == np.asarray(b).dtype, (
            f"{where}: dtype {np.asarray(a).dtype} != {np.asarray(b).dtype}"
        )
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{k}]")
    elif where.endswith(".episode.r"):  # see without_time; SB3's Monitor rounds to 6 decimals, VecMonitor does not
        assert a == pytest.approx(b, rel=1e-5, abs=1e-6), f"{where}: {a!r} != {b!r}"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def without_time(infos):
    """Infos with the episode statistics made comparable across SB3's monitors.

    ``Monitor`` sums a copy's rewards in float64, ``VecMonitor`` in float32: the team return is
    compared with a relative tolerance of 1e-5, the length exactly; the wall time not at all.
    """
    out = []
    for info in infos:
        info = dict(info)
        if "episode" in info:
            episode = info["episode"]
            info["episode"] = {"r": float(episode["r"]), "l": int(episode["l"])}
        out.append(info)
    return out


PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def is_png(path: Path) -> bool:
    return path.is_file() and path.stat().st_size > 1000 and path.read_bytes()[:8] == PNG_MAGIC


def send(signals: int, signum: int = signal.SIGINT) -> None:
    for _ in range(signals):
        os.kill(os.getpid(), signum)


class SignalAtStep(BaseCallback):
    """Sends ``signals`` signals to this process at SB3 timestep ``timestep`` (during training)."""

    def __init__(self, timestep: int, signals: int = 1, signum: int = int(signal.SIGINT), verbose: int = 0) -> None:
        super().__init__(verbose)
        self.timestep, self.signals, self.signum, self.sent = timestep, signals, signum, False

    def _on_step(self) -> bool:
        if not self.sent and self.num_timesteps >= self.timestep:
            self.sent = True
            send(self.signals, self.signum)
        return True


class InterruptingToy(ToyEnv):
    """A toy env that signals this process during its second evaluation.

    The evaluation env resets with seeds ``seed, seed + 1, ...`` at every evaluation; a training
    copy resets with ``seed + rank`` once. So an instance that sees ``trigger`` twice is the
    evaluation env, in its second evaluation.
    """

    def __init__(self, trigger: int = -1, signals: int = 1, **kwargs: Any) -> None:
        super().__init__(n_agents=2, episode_length=2, **kwargs)
        self.trigger, self.signals, self.seen = trigger, signals, 0

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed == self.trigger:
            self.seen += 1
            if self.seen == 2:
                send(self.signals)
        return super().reset(seed=seed, options=options)
