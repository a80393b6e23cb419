"""``SequentialOptions``: how a PettingZoo env is turned into a sequential one, in one typed object.

The options of the transformation are listed here once. The wrapper, the vec env, the
joint policy, the distiller, the zoo's YAML entries and saved policies all carry this object
(or its :meth:`~SequentialOptions.to_dict`), so a policy acts at execution exactly as it was
trained.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, TypedDict

import numpy as np
from typing_extensions import Unpack

from seqmarl.sequential.serialization import import_object, import_path

#: ``order(live_agents, rng) -> permutation of live_agents``
OrderFn = Callable[[list[str], np.random.Generator], Sequence[str]]
Order = Literal["fixed", "random"] | OrderFn
TeamRewardFn = Callable[[Mapping[str, float]], float]
TeamReward = Literal["mean", "sum"] | TeamRewardFn
ObservationMode = Literal["flat", "dict"]
#: ``others(observations, infos) -> {agent: action}`` for the agents that are not learners
OthersFn = Callable[[Mapping[str, Any], Mapping[str, Any]], Mapping[str, Any]]
Others = Literal["random"] | OthersFn

_ORDERS = ("fixed", "random")
_TEAM_REWARDS = ("mean", "sum")
_MODES = ("flat", "dict")


def _fixed_order(live: list[str], rng: np.random.Generator) -> list[str]:
    return list(live)


def _random_order(live: list[str], rng: np.random.Generator) -> list[str]:
    return [live[i] for i in rng.permutation(len(live))]


def _mean(rewards: Mapping[str, float]) -> float:
    # plain Python: several times faster than np.mean on a handful of agents
    return sum(rewards.values()) / len(rewards) if rewards else 0.0


def _sum(rewards: Mapping[str, float]) -> float:
    return float(sum(rewards.values()))


_ORDER_FNS: dict[str, OrderFn] = {"fixed": _fixed_order, "random": _random_order}
_TEAM_REWARD_FNS: dict[str, TeamRewardFn] = {"mean": _mean, "sum": _sum}


class OptionKeywords(TypedDict, total=False):
    """The options as keyword arguments (``SequentialEnv(env, order="random")``): see :class:`SequentialOptions`."""

    order: Order
    team_reward: TeamReward
    include_state: bool
    observation_mode: ObservationMode
    share_actions: bool
    learners: Sequence[str] | None
    others: Others
    agent_id: bool


@dataclass(frozen=True)
class SequentialOptions:
    """The options of the sequential transformation (validated once, here).

    .. code-block:: python

        options = SequentialOptions(order="random", team_reward="sum")
        env = SequentialEnv(par_env, options)          # or SequentialEnv(par_env, order="random", ...)
        SequentialOptions.from_dict(options.to_dict()) == options   # round-trips through YAML / JSON

    :param order: acting order of a round: ``"fixed"`` (``possible_agents`` order), ``"random"``
        (a new seeded permutation every round) or ``callable(live_agents, rng) -> order``.
    :param team_reward: ``"mean"`` over the agents in the step's reward dict, ``"sum"``, or
        ``callable(rewards) -> float``.
    :param include_state: append the env's global ``state()`` to every observation.
    :param observation_mode: ``"flat"`` Box (``"MlpPolicy"``) or ``"dict"`` (``"MultiInputPolicy"``).
    :param share_actions: show the previous agents' actions (the transformation). ``False`` hides
        them: the independent-learners baseline with one shared policy.
    :param learners: the agents the learner controls (a team); ``None``: every agent. The others act
        by ``others`` at each real step; the team reward is over the learners' rewards.
    :param others: what the other agents do: ``"random"`` (uniform actions, seeded) or
        ``callable(observations, infos) -> {agent: action}`` (a fixed or scripted team), given the
        others' own observations and infos.
    :param agent_id: show the acting agent's one-hot id. ``False`` leaves it out where the own
        observation already says who acts and the agents are alike (LBF's observations list the
        observer first): one shared function for every agent instead of one per id (what the id
        costs SuperSuit's shared-policy PPO on LBF 2p: docs/guide/concepts.rst, "Individual credit",
        ``benchmarks/results/suite_lbf-2p_49k.md``, ``shared-id``).
    """

    order: Order = "fixed"
    team_reward: TeamReward = "mean"
    include_state: bool = False
    observation_mode: ObservationMode = "flat"
    share_actions: bool = True
    learners: tuple[str, ...] | None = None
    others: Others = "random"
    agent_id: bool = True

    def __post_init__(self) -> None:
        if not (self.order in _ORDERS if isinstance(self.order, str) else callable(self.order)):
            raise ValueError(f"order must be 'fixed', 'random' or a callable(live_agents, rng), not {self.order!r}.")
        if not (self.team_reward in _TEAM_REWARDS if isinstance(self.team_reward, str) else callable(self.team_reward)):
            raise ValueError(f"team_reward must be 'mean', 'sum' or a callable(rewards), not {self.team_reward!r}.")
        if self.observation_mode not in _MODES:
            raise ValueError(f"observation_mode must be 'flat' or 'dict', not {self.observation_mode!r}.")
        for name in ("include_state", "share_actions", "agent_id"):
            value = getattr(self, name)
            if not isinstance(value, bool | np.bool_):
                raise TypeError(f"{name} must be True or False, not {value!r}.")
            object.__setattr__(self, name, bool(value))
        if self.learners is not None:
            if isinstance(self.learners, str) or not all(isinstance(a, str) for a in self.learners):
                raise TypeError(f"learners must be a list of agent names, not {self.learners!r}.")
            if not self.learners or len(set(self.learners)) != len(self.learners):
                raise ValueError(f"learners must name at least one agent, each once, got {list(self.learners)}.")
            object.__setattr__(self, "learners", tuple(self.learners))
        if not (self.others == "random" if isinstance(self.others, str) else callable(self.others)):
            raise ValueError(f"others must be 'random' or a callable(observations, infos), not {self.others!r}.")

    # ------------------------------------------------------------------ construction
    @classmethod
    def keys(cls) -> tuple[str, ...]:
        """The option names, in order (the YAML keys of a zoo entry)."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def build(
        cls, options: SequentialOptions | Mapping[str, Any] | None = None, **keywords: Unpack[OptionKeywords]
    ) -> SequentialOptions:
        """Options from an object, a mapping (as :meth:`to_dict` writes) or keyword shortcuts.

        :param options: ``SequentialOptions``, a mapping of option names, or ``None`` (defaults).
        :param keywords: option names as keywords (``order="random"``); not together with ``options``.
        :raises ValueError: for unknown names, bad values, or both ``options`` and keywords.
        """
        if options is not None and keywords:
            raise ValueError(
                f"Options were given twice (an options object and the keywords {sorted(keywords)}): "
                "pass either `options=` or the keywords."
            )
        if isinstance(options, SequentialOptions):
            return options
        return cls.from_dict({**(options or {}), **keywords})

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SequentialOptions:
        """Options from a mapping; a callable order or team reward may be given by import path.

        :raises ValueError: for unknown keys (naming the valid ones) or values.
        """
        if not isinstance(data, Mapping):
            raise TypeError(f"Sequential options must be a mapping of option names, got {type(data).__name__}.")
        unknown = sorted(set(data) - set(cls.keys()))
        if unknown:
            raise ValueError(f"Unknown sequential options {unknown}; the options are {list(cls.keys())}.")
        values = dict(data)
        for name, words in (("order", _ORDERS), ("team_reward", _TEAM_REWARDS), ("others", ("random",))):
            value = values.get(name)
            if isinstance(value, str) and value not in words and (":" in value or "." in value):
                try:
                    values[name] = import_object(value)
                except (TypeError, ValueError) as exc:
                    raise ValueError(
                        f"{name} must be one of {list(words)} or a callable's import path "
                        f"('package.module:function'), but {value!r} cannot be imported: {exc}"
                    ) from exc
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """The options as plain values (YAML/JSON); callables become their import paths.

        :raises ValueError: for a callable that cannot be named by import path (a lambda or a
            local function), saying how to make it savable.
        """
        data: dict[str, Any] = dataclasses.asdict(self)
        for name in ("order", "team_reward", "others"):
            if callable(data[name]):
                data[name] = import_path(data[name], f"The {name} callable")
        data["learners"] = None if self.learners is None else list(self.learners)
        return data

    def replace(self, **changes: Any) -> SequentialOptions:
        """A copy with some options changed (validated again)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ the rules they select
    @property
    def order_fn(self) -> OrderFn:
        """``(live_agents, rng) -> acting order``."""
        return _ORDER_FNS[self.order] if isinstance(self.order, str) else self.order

    @property
    def team_reward_fn(self) -> TeamRewardFn:
        """Aggregates a step's reward dict into the team reward."""
        return _TEAM_REWARD_FNS[self.team_reward] if isinstance(self.team_reward, str) else self.team_reward

    def draw_order(self, live: list[str], rng: np.random.Generator) -> list[str]:
        """The acting order of one round of the ``live`` agents (checked to be a permutation).

        :raises ValueError: if a callable order does not return a permutation of ``live``.
        """
        if self.order == "fixed":
            return list(live)
        result: Any = self.order_fn(list(live), rng)
        try:
            order = list(result)
            same = Counter(order) == Counter(live)
        except TypeError:  # not iterable, or names that cannot be counted
            same = False
        if not same:
            raise ValueError(
                f"The order function returned {result!r}, which is not a permutation of the live agents "
                f"{live}: every live agent must act exactly once per round."
            )
        return order

    def checked_team_reward(self, rewards: Mapping[str, Any], real_step: int) -> float:
        """The team reward of a real step, refusing NaN/inf instead of training on them silently.

        :raises ValueError: naming the agent and the real env step of a non-finite reward.
        """
        for agent, value in rewards.items():
            if not math.isfinite(float(value)):
                raise ValueError(
                    f"Agent {agent!r} received a non-finite reward ({value}) at real env step {real_step}. "
                    "Fix the env's reward (or clip it with a PettingZoo wrapper) before training."
                )
        team = float(self.team_reward_fn({agent: float(value) for agent, value in rewards.items()}))
        if not math.isfinite(team):
            raise ValueError(
                f"The team reward function returned {team} at real env step {real_step} "
                f"from finite agent rewards {dict(rewards)}."
            )
        return team
