"""The PettingZoo contract, checked where the round engine meets the env: nothing wrong passes silently.

At every ``reset`` and real step the engine checks what the env returned:

- every agent it reports (in ``agents``, observations, rewards) is one of ``possible_agents``;
- every live agent has an observation;
- each observation fits its agent's declared space: shape and kind of dtype (``Box``,
  ``MultiDiscrete``, ``MultiBinary``), range (``Discrete``), keys (``Dict``) — cheap checks, on
  by default (``check_env_contract="cheap"``); ``"full"`` adds gymnasium's ``space.contains``
  (bounds included; for tests and ``seqmarl train --check-env``); ``"off"`` skips both.

A violation is a ``ValueError`` naming the agent, the real env step (and the env copy), what
the space expects and what came.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal

import numpy as np
from gymnasium import spaces

ContractLevel = Literal["cheap", "full", "off"]
_LEVELS = ("cheap", "full", "off")


def _kind_ok(array: np.ndarray, space: spaces.Space) -> bool:
    kind = array.dtype.kind
    if isinstance(space, spaces.Box):
        return kind in "biuf"
    return kind in "biu"  # MultiDiscrete / MultiBinary hold integers


def _cheap_problem(space: spaces.Space, value: Any) -> str | None:
    """What is wrong with ``value`` for ``space`` (shape, dtype kind, Discrete range), or ``None``."""
    if isinstance(space, spaces.Discrete):
        low, high = int(space.start), int(space.start + space.n)
        if isinstance(value, int | np.integer) and not isinstance(value, bool):
            index = int(value)
        else:
            array = np.asarray(value)
            if array.size != 1 or array.dtype.kind not in "iu":
                return f"expected one integer in [{low}, {high}), got {value!r}"
            index = int(array.reshape(()))
        if not low <= index < high:
            return f"expected an integer in [{low}, {high}), got {value!r}"
        return None
    if isinstance(space, spaces.Box | spaces.MultiDiscrete | spaces.MultiBinary):
        array = value if isinstance(value, np.ndarray) else np.asarray(value)
        if array.shape != space.shape:
            return f"expected shape {space.shape}, got shape {array.shape}"
        if not _kind_ok(array, space):
            return f"expected a numeric array ({space.dtype}), got dtype {array.dtype}"
        return None
    if isinstance(space, spaces.Dict | spaces.Tuple):
        return _container_problem(space, value)
    return None


def _container_problem(space: spaces.Dict | spaces.Tuple, value: Any) -> str | None:
    """:func:`_cheap_problem` of a ``Dict`` or ``Tuple`` space: its keys or length, then each part."""
    if isinstance(space, spaces.Dict):
        if not isinstance(value, Mapping) or set(value) != set(space.spaces):
            got = sorted(value) if isinstance(value, Mapping) else type(value).__name__
            return f"expected a dict with keys {sorted(space.spaces)}, got {got}"
        parts = [(repr(key), sub, value[key]) for key, sub in space.spaces.items()]
    else:
        if not isinstance(value, tuple | list) or len(value) != len(space.spaces):
            return f"expected a tuple of {len(space.spaces)} parts, got {type(value).__name__}"
        parts = [(str(k), sub, part) for k, (sub, part) in enumerate(zip(space.spaces, value, strict=True))]
    for name, sub, part in parts:
        problem = _cheap_problem(sub, part)
        if problem is not None:
            return f"[{name}]: {problem}"
    return None


class EnvContract:
    """Checks what a PettingZoo env returns against what it declared.

    :param possible_agents: the env's ``possible_agents``.
    :param observation_spaces: each agent's declared observation space.
    :param level: ``"cheap"`` (default), ``"full"`` or ``"off"`` (see the module docstring).
    """

    def __init__(
        self,
        possible_agents: Sequence[str],
        observation_spaces: Mapping[str, spaces.Space],
        level: ContractLevel = "cheap",
    ) -> None:
        if level not in _LEVELS:
            raise ValueError(f"check_env_contract must be one of {list(_LEVELS)}, not {level!r}.")
        self.level = level
        self.possible = frozenset(possible_agents)
        self._order = list(possible_agents)
        self.spaces = dict(observation_spaces)
        # array spaces: (shape, dtype kinds) for a check without a function call per observation
        self._arrays = {
            agent: (space.shape, "biuf" if isinstance(space, spaces.Box) else "biu")
            for agent, space in self.spaces.items()
            if isinstance(space, spaces.Box | spaces.MultiDiscrete | spaces.MultiBinary)
        }

    def check(
        self,
        agents: Sequence[str],
        observations: Mapping[str, Any],
        live: Sequence[str],
        real_step: int,
        copy: int,
        rewards: Mapping[str, Any] | None = None,
    ) -> None:
        """Check one env's reset (``real_step`` 0) or step result.

        :param agents: the env's ``agents`` after the call.
        :param observations: the observation dict it returned.
        :param live: the agents that act next (they need observations).
        :param real_step: the copy's real env steps so far (0 at reset).
        :param copy: the env copy (for the message).
        :param rewards: the step's reward dict (``None`` at reset).
        :raises ValueError: naming the agent, the real step and expected vs got.
        """
        if self.level == "off":
            return
        possible = self.possible
        if not (possible.issuperset(agents) and possible.issuperset(observations)) or (
            rewards is not None and not possible.issuperset(rewards)
        ):
            self._unknown_agent(agents, observations, rewards, real_step, copy)
        full, arrays = self.level == "full", self._arrays
        for agent in live:
            value = observations.get(agent) if isinstance(observations, dict) else observations[agent]
            if not full:  # the common case first: a numpy array of the declared shape and dtype kind
                expected = arrays.get(agent)
                if expected is not None and type(value) is np.ndarray and value.shape == expected[0]:
                    if value.dtype.kind in expected[1]:
                        continue
            self._check_value(agent, value, observations, real_step, copy, full)

    @staticmethod
    def _where(real_step: int, copy: int) -> str:
        return f"{'at reset()' if real_step == 0 else f'at real env step {real_step}'} (env copy {copy})"

    def _unknown_agent(
        self,
        agents: Sequence[str],
        observations: Mapping[str, Any],
        rewards: Mapping[str, Any] | None,
        real_step: int,
        copy: int,
    ) -> None:
        for what, names in (("agents", agents), ("observations", observations), ("rewards", rewards or ())):
            if not self.possible.issuperset(names):
                unknown = sorted(set(names) - self.possible, key=str)
                raise ValueError(
                    f"The env reports agent {unknown[0]!r} in its {what} {self._where(real_step, copy)}, but it is "
                    f"not one of possible_agents {self._order}: every agent an env can have must be in possible_agents."
                )

    def _check_value(
        self, agent: str, value: Any, observations: Mapping[str, Any], real_step: int, copy: int, full: bool
    ) -> None:
        where = self._where(real_step, copy)
        if agent not in observations:
            missing = [agent]
            raise ValueError(
                f"The env returned no observation for the live agents {missing} {where}: a PettingZoo env "
                "returns an observation for every agent in `agents`."
            )
        space = self.spaces[agent]
        problem = _cheap_problem(space, value)
        if problem is None and full and not space.contains(value):
            problem = f"{value!r} is outside it (bounds or dtype)"
        if problem is not None:
            raise ValueError(
                f"Agent {agent!r}'s observation {where} does not fit its observation space {space}: "
                f"{problem}. Fix the env or its observation_space()."
            )
