"""The sequential observation and action encoding: the one place that knows the layout.

Every component that reads or writes a sequential observation (the wrapper, the joint policy,
evaluation, the attention extractor, the distiller) goes through :class:`SequentialEncoder`;
nobody re-derives offsets by hand.

Flat layout of one observation (``float32``), in this order:

``observation``  the acting agent's own observation, flattened and zero-padded to the largest
                 agent observation;
``agent_id``     one-hot of the acting agent over ``possible_agents``;
``slots``        (only with ``share_actions=True``) for every agent of ``possible_agents``, a slot
                 ``[acted, action encoding]``: ``acted`` is 1 when the agent has already chosen
                 its action this round; the encoding is one-hot (``Discrete``), one-hot per
                 component (``MultiDiscrete``) or the action rescaled to [-1, 1] (``Box``);
``state``        (only with ``include_state=True``) the env's global ``state()``, flattened.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal

import numpy as np
from gymnasium import spaces

ActionKind = Literal["discrete", "multidiscrete", "box"]
ObservationMode = Literal["flat", "dict"]

#: Spaces that the sequential transformation cannot give one common per-agent action space.
_FLATTENABLE_OBSERVATIONS = (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)


def _is_masked_observation_space(space: spaces.Space) -> bool:
    """PettingZoo's convention for action masks: ``Dict(observation=..., action_mask=...)``."""
    return isinstance(space, spaces.Dict) and set(space.spaces) == {"observation", "action_mask"}


def _check_flattenable(space: spaces.Space, what: str) -> None:
    if isinstance(space, (spaces.Dict, spaces.Tuple)):
        for sub in space.spaces.values() if isinstance(space, spaces.Dict) else space.spaces:
            _check_flattenable(sub, what)
    elif not isinstance(space, _FLATTENABLE_OBSERVATIONS):
        raise TypeError(
            f"{what} is a {type(space).__name__} space, which has no fixed-size encoding. "
            "Wrap the PettingZoo env so that it returns Box, Discrete, MultiDiscrete, MultiBinary "
            "(or Dict/Tuple of those) observations, e.g. pad variable-size observations."
        )


def _bounds(space: spaces.Space) -> tuple[np.ndarray, np.ndarray]:
    flat = spaces.flatten_space(space)
    assert isinstance(flat, spaces.Box)
    return flat.low.astype(np.float64).ravel(), flat.high.astype(np.float64).ravel()


class SequentialEncoder:
    """Encodes the sub-step observation of the sequential transformation and maps actions.

    One instance describes one multi-agent env (its agents and spaces) and is shared by the
    training wrapper, execution in the original env, evaluation and distillation, so that an
    observation means the same thing everywhere.

    .. code-block:: python

        encoder = SequentialEncoder.from_parallel_env(par_env)
        obs = encoder.encode(own_obs, acting=0, slots=encoder.empty_slots())
        parts = encoder.split(obs)  # {"observation": ..., "agent_id": ..., "slots": ...}

    :param possible_agents: the env's ``possible_agents``, in order (the slot order).
    :param observation_spaces: each agent's observation space.
    :param action_spaces: each agent's action space; all ``Discrete``, all ``MultiDiscrete``
        (same number of components) or all ``Box`` (1-D).
    :param state_space: the env's ``state_space``, to append ``state()`` to every observation.
    :param share_actions: include the previous agents' action slots. ``False`` gives the
        independent-learners baseline: one shared policy that sees only its own observation and id.
    :param observation_mode: ``"flat"`` (a ``Box``, for ``"MlpPolicy"``) or ``"dict"`` (a ``Dict``
        keyed by the layout names, for ``"MultiInputPolicy"`` and custom extractors).
    """

    def __init__(
        self,
        possible_agents: Sequence[str],
        observation_spaces: Mapping[str, spaces.Space],
        action_spaces: Mapping[str, spaces.Space],
        state_space: spaces.Space | None = None,
        share_actions: bool = True,
        observation_mode: ObservationMode = "flat",
    ) -> None:
        if len(possible_agents) == 0:
            raise ValueError("The env has no possible_agents: a multi-agent env needs at least one agent.")
        if len(set(possible_agents)) != len(possible_agents):
            raise ValueError(f"possible_agents contains duplicates: {list(possible_agents)}.")
        if observation_mode not in ("flat", "dict"):
            raise ValueError(f"observation_mode must be 'flat' or 'dict', not {observation_mode!r}.")
        self.agents: tuple[str, ...] = tuple(possible_agents)
        self.n_agents = len(self.agents)
        self.agent_index: dict[str, int] = {agent: i for i, agent in enumerate(self.agents)}
        self.share_actions = share_actions
        self.observation_mode: ObservationMode = observation_mode
        self.includes_state = state_space is not None

        self._init_observations(observation_spaces)
        self._init_actions(action_spaces)
        self._state_space = state_space
        state_low, state_high = (np.zeros(0), np.zeros(0))
        if state_space is not None:
            _check_flattenable(state_space, "The env's state_space")
            state_low, state_high = _bounds(state_space)

        sizes = {
            "observation": self.own_obs_dim,
            "agent_id": self.n_agents,
            "slots": self.n_agents * self.slot_dim if share_actions else 0,
            "state": state_low.size,
        }
        self.layout: dict[str, slice] = {}
        start = 0
        for name, size in sizes.items():
            if size > 0 or name == "observation":
                self.layout[name] = slice(start, start + size)
                start += size
        self.obs_dim = start

        slot_low = np.concatenate([[0.0], self._action_encoding_low])
        slot_high = np.ones(self.slot_dim)
        low = np.concatenate(
            [
                self._own_low,
                np.zeros(self.n_agents),
                np.tile(slot_low, self.n_agents) if share_actions else np.zeros(0),
                state_low,
            ]
        ).astype(np.float32)
        high = np.concatenate(
            [
                self._own_high,
                np.ones(self.n_agents),
                np.tile(slot_high, self.n_agents) if share_actions else np.zeros(0),
                state_high,
            ]
        ).astype(np.float32)
        self.flat_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.observation_space: spaces.Space = (
            self.flat_observation_space
            if observation_mode == "flat"
            else spaces.Dict(
                {name: spaces.Box(low[sl], high[sl], dtype=np.float32) for name, sl in self.layout.items()}
            )
        )

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_parallel_env(cls, env: Any, include_state: bool = False, **kwargs: Any) -> SequentialEncoder:
        """Build the encoder of a PettingZoo ``ParallelEnv`` from its spaces.

        :param env: the PettingZoo parallel env.
        :param include_state: append the env's ``state()`` (needs ``env.state_space``).
        :param kwargs: forwarded to :class:`SequentialEncoder`.
        :return: the encoder.
        """
        state_space = None
        if include_state:
            state_space = getattr(env, "state_space", None)
            if state_space is None:
                raise ValueError(
                    f"include_state=True but {type(env).__name__} has no `state_space`: "
                    "use include_state=False or an env that implements state()."
                )
        agents = list(env.possible_agents)
        return cls(
            agents,
            {a: env.observation_space(a) for a in agents},
            {a: env.action_space(a) for a in agents},
            state_space=state_space,
            **kwargs,
        )

    def _init_observations(self, observation_spaces: Mapping[str, spaces.Space]) -> None:
        self._own_spaces: dict[str, spaces.Space] = {}
        self._obs_has_mask: dict[str, bool] = {}
        lows, highs = [], []
        for agent in self.agents:
            if agent not in observation_spaces:
                raise ValueError(f"No observation space for agent {agent!r}.")
            space = observation_spaces[agent]
            masked = _is_masked_observation_space(space)
            own = space["observation"] if masked else space  # type: ignore[index]
            _check_flattenable(own, f"The observation space of agent {agent!r}")
            self._own_spaces[agent] = own
            self._obs_has_mask[agent] = masked
            low, high = _bounds(own)
            lows.append(low)
            highs.append(high)
        self.own_obs_dims = {a: low.size for a, low in zip(self.agents, lows, strict=True)}
        self.own_obs_dim = max(self.own_obs_dims.values())
        #: agents whose observation is a float32 Box (no mask inside): for them
        #: :meth:`own_observation` is a float32 copy into the first ``dim`` entries, which batched
        #: callers may do straight into their arrays.
        self.plain_copy_dims: dict[str, int] = {
            a: self.own_obs_dims[a]
            for a in self.agents
            if isinstance(self._own_spaces[a], spaces.Box)
            and not self._obs_has_mask[a]
            and self._own_spaces[a].dtype == np.float32
        }
        # Padded positions hold 0 for the agents that lack them, so 0 lies inside the bounds.
        low_pad = np.full(self.own_obs_dim, np.inf)
        high_pad = np.full(self.own_obs_dim, -np.inf)
        for low, high in zip(lows, highs, strict=True):
            low_pad[: low.size] = np.minimum(low_pad[: low.size], low)
            high_pad[: high.size] = np.maximum(high_pad[: high.size], high)
            low_pad[low.size :] = np.minimum(low_pad[low.size :], 0.0)
            high_pad[high.size :] = np.maximum(high_pad[high.size :], 0.0)
        self._own_low, self._own_high = low_pad, high_pad

    def _init_actions(self, action_spaces: Mapping[str, spaces.Space]) -> None:
        for agent in self.agents:
            if agent not in action_spaces:
                raise ValueError(f"No action space for agent {agent!r}.")
        per_agent = [action_spaces[a] for a in self.agents]
        kinds = set()
        for agent, space in zip(self.agents, per_agent, strict=True):
            if isinstance(space, spaces.Discrete):
                kinds.add("discrete")
            elif isinstance(space, spaces.MultiDiscrete) and space.nvec.ndim == 1:
                kinds.add("multidiscrete")
            elif isinstance(space, spaces.Box) and len(space.shape) == 1:
                kinds.add("box")
            else:
                raise TypeError(
                    f"Agent {agent!r} has an unsupported action space {space}. The sequential "
                    "transformation supports Discrete, 1-D MultiDiscrete and 1-D Box actions; "
                    "flatten Tuple/Dict/Graph or multi-dimensional actions with a PettingZoo wrapper."
                )
        if len(kinds) > 1:
            raise ValueError(
                f"The agents mix action space types ({sorted(kinds)}): one learner needs one common "
                "action space. Give all agents Discrete, all MultiDiscrete or all Box actions "
                "(e.g. discretize the Box agents)."
            )
        self.action_kind: ActionKind = kinds.pop()  # type: ignore[assignment]
        self.agent_action_spaces = dict(zip(self.agents, per_agent, strict=True))
        if self.action_kind == "box":
            self._init_box_actions()
        else:
            self._init_discrete_actions()
        self.slot_dim = 1 + self.action_encoding_dim

    def _init_discrete_actions(self) -> None:
        # Discrete is treated as a MultiDiscrete with one component: one code path for both.
        nvecs, starts = {}, {}
        for agent, space in self.agent_action_spaces.items():
            if isinstance(space, spaces.Discrete):
                nvecs[agent] = np.array([space.n], dtype=np.int64)
                starts[agent] = np.array([space.start], dtype=np.int64)
            else:
                assert isinstance(space, spaces.MultiDiscrete)
                nvecs[agent] = space.nvec.astype(np.int64)
                starts[agent] = np.asarray(space.start, dtype=np.int64)
        lengths = {len(v) for v in nvecs.values()}
        if len(lengths) > 1:
            raise ValueError(
                "The agents' MultiDiscrete action spaces have different numbers of components "
                f"({ {a: v.tolist() for a, v in nvecs.items()} }); pad them to the same length."
            )
        self._nvec = nvecs
        self._action_start = starts
        self.common_nvec = np.max(np.stack(list(nvecs.values())), axis=0)
        self.component_offsets = np.concatenate([[0], np.cumsum(self.common_nvec)])
        self.action_encoding_dim = int(self.common_nvec.sum())
        self._action_encoding_low = np.zeros(self.action_encoding_dim)
        self.action_space: spaces.Space = (
            spaces.Discrete(int(self.common_nvec[0]))
            if self.action_kind == "discrete"
            else spaces.MultiDiscrete(self.common_nvec)
        )

    def _init_box_actions(self) -> None:
        dims = {a: int(s.shape[0]) for a, s in self.agent_action_spaces.items() if s.shape is not None}
        self._box_dims = dims
        self.action_encoding_dim = max(dims.values())
        self._action_encoding_low = -np.ones(self.action_encoding_dim)
        # SB3 wants a symmetric [-1, 1] Box; each agent's slice is rescaled to its own bounds.
        self.action_space = spaces.Box(-1.0, 1.0, (self.action_encoding_dim,), dtype=np.float32)

    # ------------------------------------------------------------------ observations
    def empty_slots(self) -> np.ndarray:
        """Slots of a round in which nobody has acted yet: shape ``(n_agents, slot_dim)``."""
        return np.zeros((self.n_agents, self.slot_dim), dtype=np.float32)

    def own_observation(self, agent: str, observation: Any) -> tuple[np.ndarray, np.ndarray | None]:
        """Flatten and pad one agent's raw observation; extract its env-provided action mask.

        :param agent: the agent's name.
        :param observation: the agent's observation as the PettingZoo env returned it.
        :return: ``(padded flat observation, action mask or None)``.
        """
        mask = None
        if self._obs_has_mask[agent]:
            mask = np.asarray(observation["action_mask"], dtype=bool)
            observation = observation["observation"]
        flat = spaces.flatten(self._own_spaces[agent], observation)
        padded = np.zeros(self.own_obs_dim, dtype=np.float32)
        padded[: self.own_obs_dims[agent]] = np.asarray(flat, dtype=np.float32).ravel()
        return padded, mask

    def agent_input(
        self, agent: str, observation: Any, info: Mapping[str, Any] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """One agent's padded own observation and its valid actions in the common action space.

        The env's mask comes from a ``Dict(observation, action_mask)`` observation and/or
        ``info["action_mask"]`` (both are combined with AND), merged with the agent's own action
        count. Reads nothing but this agent's data.

        :param agent: the agent's name.
        :param observation: its raw observation.
        :param info: its PettingZoo info dict, if any.
        :return: ``(own observation, mask)``; the mask is empty for Box actions.
        """
        own, env_mask = self.own_observation(agent, observation)
        info_mask = info.get("action_mask") if isinstance(info, Mapping) else None
        if info_mask is not None:
            info_mask = np.asarray(info_mask, dtype=bool)
            env_mask = info_mask if env_mask is None else env_mask & info_mask
        return own, self.action_mask(agent, env_mask)

    def flatten_state(self, state: Any) -> np.ndarray:
        """Flatten the env's global ``state()``."""
        assert self._state_space is not None
        return np.asarray(spaces.flatten(self._state_space, state), dtype=np.float32).ravel()

    def encode(
        self,
        own_obs: np.ndarray,
        acting: int | np.ndarray,
        slots: np.ndarray | None = None,
        state: np.ndarray | None = None,
    ) -> Any:
        """Assemble sub-step observations; works on one observation or a batch.

        :param own_obs: padded own observations, shape ``(*batch, own_obs_dim)``.
        :param acting: index (in ``possible_agents``) of the acting agent, shape ``batch``.
        :param slots: previous-action slots, shape ``(*batch, n_agents, slot_dim)``
            (ignored with ``share_actions=False``).
        :param state: flattened global states, shape ``(*batch, state_dim)``, when included.
        :return: flat ``float32`` array of shape ``(*batch, obs_dim)``, or the dict of its parts.
        """
        own_obs = np.asarray(own_obs, dtype=np.float32)
        batch = own_obs.shape[:-1]
        out = np.zeros((*batch, self.obs_dim), dtype=np.float32)
        out[..., self.layout["observation"]] = own_obs
        ids = out[..., self.layout["agent_id"]]
        # ``ids`` is a view into ``out``: this writes the one-hot in place.
        np.put_along_axis(ids, np.asarray(acting, dtype=np.int64)[..., None], 1.0, axis=-1)
        if self.share_actions:
            if slots is None:
                raise ValueError("encode() needs the previous-action slots when share_actions=True.")
            out[..., self.layout["slots"]] = np.asarray(slots, dtype=np.float32).reshape(*batch, -1)
        if self.includes_state:
            if state is None:
                raise ValueError("encode() needs the global state: this encoder has include_state=True.")
            out[..., self.layout["state"]] = state
        if self.observation_mode == "flat":
            return out
        return {name: out[..., sl] for name, sl in self.layout.items()}

    def split(self, observation: Any) -> dict[str, Any]:
        """Named views of flat observations (numpy arrays or torch tensors), by the layout.

        ``"slots"`` is reshaped to ``(*batch, n_agents, slot_dim)``; column 0 of a slot is the
        ``acted`` flag, the rest the action encoding.
        """
        if isinstance(observation, Mapping):
            parts = dict(observation)
        else:
            parts = {name: observation[..., sl] for name, sl in self.layout.items()}
        if "slots" in parts:
            slots = parts["slots"]
            parts["slots"] = slots.reshape(*slots.shape[:-1], self.n_agents, self.slot_dim)
        return parts

    # ------------------------------------------------------------------ actions
    def action_mask(self, agent: str, env_mask: np.ndarray | None = None) -> np.ndarray:
        """Valid actions of ``agent`` in the common action space (the MaskablePPO format).

        :param agent: the acting agent.
        :param env_mask: the env-provided mask in the agent's own action space, if any
            (one flag per action; for MultiDiscrete the components' flags concatenated).
        :return: boolean mask; for Box actions an empty array (nothing to mask).
        """
        if self.action_kind == "box":
            return np.zeros(0, dtype=bool)
        nvec = self._nvec[agent]
        if env_mask is not None and env_mask.size != nvec.sum():
            raise ValueError(
                f"Agent {agent!r}'s action mask has {env_mask.size} entries but its action space "
                f"has {int(nvec.sum())} actions."
            )
        mask = np.zeros(self.action_encoding_dim, dtype=bool)
        agent_offset = 0
        for c, n in enumerate(nvec):
            start = self.component_offsets[c]
            component = np.ones(n, dtype=bool) if env_mask is None else env_mask[agent_offset : agent_offset + n]
            if not component.any():
                raise ValueError(
                    f"The env's action mask of agent {agent!r} allows no action at all "
                    f"(component {c}); an agent that is asked to act needs at least one valid action."
                )
            mask[start : start + n] = component
            agent_offset += n
        return mask

    def to_agent_action(self, agent: str, action: Any, mask: np.ndarray | None = None) -> Any:
        """Map an action of the common space to the action ``agent`` executes.

        Rule for algorithms that do not mask (documented, deterministic): a discrete choice that
        is not valid for the agent (beyond its own action count, or forbidden by ``mask``) is
        replaced by the ``choice mod k``-th valid action, where ``k`` is the number of valid
        actions. Box actions keep the agent's first ``d`` components, rescaled from [-1, 1] to
        the agent's bounds (components with infinite bounds pass through unscaled).

        :param agent: the acting agent.
        :param action: an element of :attr:`action_space`.
        :param mask: the agent's mask from :meth:`action_mask` (default: every own action valid).
        :raises ValueError: if ``action`` is not in the common action space.
        :return: the action in the agent's own space.
        """
        action = self._validate_common_action(action)
        space = self.agent_action_spaces[agent]
        if self.action_kind == "box":
            assert isinstance(space, spaces.Box)
            d = self._box_dims[agent]
            normalized = action[:d].astype(np.float64)
            low, high = space.low.astype(np.float64), space.high.astype(np.float64)
            finite = np.isfinite(low) & np.isfinite(high)
            scaled = np.where(finite, low + (normalized + 1.0) * 0.5 * (high - low), normalized)
            return np.clip(scaled, low, high).astype(space.dtype)
        if mask is None:
            mask = self.action_mask(agent)
        choices = np.atleast_1d(action).astype(np.int64)
        executed = np.empty(len(self._nvec[agent]), dtype=np.int64)
        for c, n in enumerate(self._nvec[agent]):
            start = self.component_offsets[c]
            valid = np.flatnonzero(mask[start : start + n])
            choice = int(choices[c])
            executed[c] = choice if choice < n and mask[start + choice] else valid[choice % valid.size]
        executed += self._action_start[agent]
        if isinstance(space, spaces.Discrete):
            return np.int64(executed[0])
        return executed

    def encode_action(self, agent: str, agent_action: Any) -> np.ndarray:
        """Encoding of an executed agent action in its slot (without the ``acted`` flag)."""
        encoding = np.zeros(self.action_encoding_dim, dtype=np.float32)
        if self.action_kind == "box":
            space = self.agent_action_spaces[agent]
            assert isinstance(space, spaces.Box)
            low, high = space.low.astype(np.float64), space.high.astype(np.float64)
            value = np.asarray(agent_action, dtype=np.float64)
            finite = np.isfinite(low) & np.isfinite(high) & (high > low)
            safe_span = np.where(finite, high - low, 1.0)
            normalized = np.where(finite, 2.0 * (value - low) / safe_span - 1.0, value)
            encoding[: self._box_dims[agent]] = np.clip(normalized, -1.0, 1.0)
            return encoding
        index = np.atleast_1d(np.asarray(agent_action, dtype=np.int64)) - self._action_start[agent]
        encoding[self.component_offsets[:-1] + index] = 1.0
        return encoding

    def _validate_common_action(self, action: Any) -> np.ndarray:
        array = np.asarray(action)
        if self.action_kind == "box":
            ok = array.shape == self.action_space.shape and bool(np.all(np.isfinite(array)))
            ok = ok and bool(np.all(array >= -1.0) and np.all(array <= 1.0))
        else:
            array = array.reshape(-1)
            integral = bool(np.issubdtype(array.dtype, np.integer)) or (
                bool(np.issubdtype(array.dtype, np.floating)) and bool(np.all(np.mod(array, 1) == 0))
            )
            ok = integral and array.size == len(self.common_nvec)
            ok = ok and bool(np.all(array >= 0) and np.all(array < self.common_nvec))
        if not ok:
            raise ValueError(
                f"Action {action!r} is outside the sequential env's action space {self.action_space}. "
                "Pass an element of env.action_space (SB3 algorithms do this already)."
            )
        return array.astype(np.float32) if self.action_kind == "box" else array.astype(np.int64)
