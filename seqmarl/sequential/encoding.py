"""The sequential observation encoding: the one place that builds sub-step observations.

Every component that reads or writes a sequential observation (the wrapper, the joint policy,
evaluation, the attention extractor, the distiller) goes through :class:`SequentialEncoder`
(or its :class:`~seqmarl.sequential.layout.ObservationLayout`); nobody re-derives offsets by
hand. The action rules (common action space, masks, slot codes) are
:mod:`seqmarl.sequential.actions`.

Flat layout of one observation (``float32``), in this order:

``observation``  the acting agent's own observation, flattened and zero-padded to the largest
                 agent observation;
``agent_id``     (unless ``agent_id=False``) one-hot of the acting agent over ``possible_agents``;
``slots``        (only with ``share_actions=True``) for every agent of ``possible_agents``, a slot
                 ``[acted, action encoding]``: ``acted`` is 1 when the agent has already chosen
                 its action this round; the encoding is one-hot (``Discrete``), one-hot per
                 component (``MultiDiscrete``) or the action rescaled to [-1, 1] (``Box``);
``state``        (only with ``include_state=True``) the env's global ``state()``, flattened.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from seqmarl.sequential.actions import ActionRules, row_index
from seqmarl.sequential.layout import ObservationLayout
from seqmarl.sequential.observation_spaces import (
    LARGE_OBSERVATION,
    check_flattenable,
    flat_bounds,
    is_image,
    is_masked_observation_space,
)
from seqmarl.sequential.options import ObservationMode, SequentialOptions
from seqmarl.sequential.parallel import spec_of
from seqmarl.sequential.serialization import space_from_dict, space_to_dict
from seqmarl.sequential.teams import learner_agents


class SequentialEncoder:
    """Encodes the sub-step observations of the sequential transformation.

    One instance describes one multi-agent env (its agents and spaces) and is shared by the
    training wrapper, execution in the original env, evaluation and distillation, so that an
    observation means the same thing everywhere. Its :attr:`actions` are the env's action rules.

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
    :param agent_id: include the acting agent's one-hot id (``False``: alike agents whose own
        observation says who acts).
    """

    def __init__(
        self,
        possible_agents: Sequence[str],
        observation_spaces: Mapping[str, spaces.Space],
        action_spaces: Mapping[str, spaces.Space],
        state_space: spaces.Space | None = None,
        share_actions: bool = True,
        observation_mode: ObservationMode = "flat",
        agent_id: bool = True,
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
        self.share_actions = bool(share_actions)
        self.agent_id = bool(agent_id)
        self.observation_mode: ObservationMode = observation_mode
        self.includes_state = state_space is not None

        self._init_observations(observation_spaces)
        #: the action rules (common action space, masks, mapping, slot codes)
        self.actions = ActionRules(self.agents, action_spaces)
        #: the learner's (common) action space
        self.action_space: spaces.Space = self.actions.space
        #: size of an action code in a slot; a slot is ``[acted flag, action code]``
        self.action_encoding_dim = self.actions.encoding_dim
        self.slot_dim = 1 + self.action_encoding_dim
        #: where each action component's one-hot starts in a code or a mask, plus the end (discrete)
        self.component_offsets = self.actions.component_offsets
        self._state_space = state_space
        state_low, state_high = (np.zeros(0), np.zeros(0))
        if state_space is not None:
            check_flattenable(state_space, "The env's state_space")
            state_low, state_high = flat_bounds(state_space)

        sizes = {
            "observation": 0 if self.image_shape is not None else self.own_obs_dim,
            "agent_id": self.n_agents if self.agent_id else 0,
            "slots": self.n_agents * self.slot_dim if share_actions else 0,
            "state": state_low.size,
        }
        parts: dict[str, tuple[int, int]] = {}
        start = 0
        for name, size in sizes.items():
            if size > 0 or name == "observation":
                parts[name] = (start, start + size)
                start += size
        self.observation_layout = ObservationLayout(
            self.n_agents, self.own_obs_dim, self.slot_dim, parts, observation_mode, self.image_shape
        )
        #: ``{part name: slice}`` of the flat observation
        self.layout: dict[str, slice] = self.observation_layout.slices
        self.obs_dim = start
        #: size of the flattened global state in an observation (0 without ``include_state``)
        self.state_dim = self.observation_layout.state_dim

        # the bounds of each part, in the layout's order: [own, agent id, slots, state]
        slot_bounds = (np.concatenate([[0.0], self.actions.encoding_low]), np.ones(self.slot_dim))
        if self.image_shape is not None:  # the image is not in the flat vector
            self._own_low, self._own_high = np.zeros(0), np.zeros(0)
        low, high = (
            np.concatenate(
                [own, np.full(self.n_agents * self.agent_id, flag), np.tile(slot, self.n_agents * share_actions), state]
            ).astype(np.float32)
            for own, flag, slot, state in zip(
                (self._own_low, self._own_high), (0.0, 1.0), slot_bounds, (state_low, state_high), strict=True
            )
        )
        self.flat_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.observation_space: spaces.Space = self.flat_observation_space
        if observation_mode == "dict":
            parts_spaces: dict[str, spaces.Space] = {
                name: spaces.Box(low[sl], high[sl], dtype=np.float32) for name, sl in self.layout.items()
            }
            if self.image_shape is not None:  # kept an image, so that SB3's CombinedExtractor gives it a CNN
                parts_spaces["observation"] = spaces.Box(0, 255, self.image_shape, dtype=np.uint8)
            self.observation_space = spaces.Dict(parts_spaces)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_spaces(
        cls,
        possible_agents: Sequence[str],
        observation_spaces: Mapping[str, spaces.Space],
        action_spaces: Mapping[str, spaces.Space],
        state_space: spaces.Space | None,
        options: SequentialOptions,
        env_name: str = "the env",
    ) -> SequentialEncoder:
        """The encoder of an env's spaces under ``options`` (``include_state`` needs ``state_space``).

        :raises ValueError: ``include_state=True`` without a ``state_space``.
        """
        if options.include_state and state_space is None:
            raise ValueError(
                f"include_state=True but {env_name} has no `state_space`: use include_state=False or an env "
                "that implements state()."
            )
        agents = learner_agents(possible_agents, options)  # a team: the rounds are the learners'
        return cls(
            agents,
            {a: observation_spaces[a] for a in agents},
            {a: action_spaces[a] for a in agents},
            state_space=state_space if options.include_state else None,
            share_actions=options.share_actions,
            observation_mode=options.observation_mode,
            agent_id=options.agent_id,
        )

    @classmethod
    def from_parallel_env(
        cls, env: Any, options: SequentialOptions | None = None, **keywords: Any
    ) -> SequentialEncoder:
        """Build the encoder of a PettingZoo ``ParallelEnv`` from its spaces.

        :param env: the PettingZoo parallel env.
        :param options: the sequential options (or their keywords: ``include_state=True``...).
        :return: the encoder.
        """
        options = SequentialOptions.build(options, **keywords)
        spec = spec_of(env)
        agents = spec.possible_agents
        return cls.from_spaces(
            agents,
            spec.observation_spaces,
            spec.action_spaces,
            spec.state_space,
            options,
            type(env).__name__,
        )

    def _init_observations(self, observation_spaces: Mapping[str, spaces.Space]) -> None:
        #: each agent's observation space, as the PettingZoo env declares it
        self.observation_spaces = {a: observation_spaces[a] for a in self.agents if a in observation_spaces}
        self._own_spaces: dict[str, spaces.Space] = {}
        self._obs_has_mask: dict[str, bool] = {}
        lows, highs = [], []
        for agent in self.agents:
            if agent not in observation_spaces:
                raise ValueError(f"No observation space for agent {agent!r}.")
            space = observation_spaces[agent]
            masked = is_masked_observation_space(space)
            own = space["observation"] if masked else space  # type: ignore[index]
            check_flattenable(own, f"The observation space of agent {agent!r}")
            self._own_spaces[agent] = own
            self._obs_has_mask[agent] = masked
            low, high = flat_bounds(own)
            lows.append(low)
            highs.append(high)
        self.own_obs_dims = {a: low.size for a, low in zip(self.agents, lows, strict=True)}
        self.own_obs_dim = max(self.own_obs_dims.values())
        self._init_images()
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

    def _init_images(self) -> None:
        """Image observations: kept images (channels first, uint8) in dict mode; a warning in flat mode."""
        shapes = {tuple(s.shape or ()) for s in self._own_spaces.values() if is_image(s)}
        every = all(is_image(s) for s in self._own_spaces.values())
        #: ``(channels, height, width)`` of the agents' image observations in dict mode, else ``None``
        self.image_shape: tuple[int, int, int] | None = None
        #: the dtype of own observations: ``uint8`` for images kept as images, else ``float32``
        self.own_dtype: type = np.float32
        self._channels_last = False
        if self.observation_mode == "dict" and every and len(shapes) == 1:
            shape = shapes.pop()
            self._channels_last = int(np.argmin(shape)) == 2  # (H, W, C), the usual layout of envs
            height_width_channels = (shape[2], shape[0], shape[1]) if self._channels_last else shape
            self.image_shape = height_width_channels  # type: ignore[assignment]
            self.own_dtype = np.uint8
        elif self.observation_mode == "flat" and (shapes or self.own_obs_dim > LARGE_OBSERVATION):
            warnings.warn(
                f"The agents' observations are {'images' if shapes else f'{self.own_obs_dim} numbers'}: flat mode "
                'feeds them to an MLP, one float32 per pixel. Use observation_mode="dict" with '
                '"MultiInputPolicy" (a CNN on image observations, uint8 in the rollout).',
                stacklevel=3,
            )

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
        if self.image_shape is not None:  # channels first, uint8, flattened (the round engine keeps rows)
            image = np.asarray(observation, dtype=np.uint8)
            return (image.transpose(2, 0, 1) if self._channels_last else image).ravel(), mask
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
        return own, self.actions.mask(self.agent_index[agent], env_mask)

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
        :return: flat ``float32`` array of shape ``(*batch, obs_dim)``, or the dict of its parts (with
            the image observation kept an image, ``uint8`` of :attr:`image_shape`).
        """
        image = self.image_shape is not None
        own_obs = np.asarray(own_obs, dtype=self.own_dtype)
        batch = own_obs.shape[:-1]
        out = np.zeros((*batch, self.obs_dim), dtype=np.float32)
        if not image:  # an image is a part of its own, outside the flat vector
            out[..., self.layout["observation"]] = own_obs
        acting = np.asarray(acting, dtype=np.int64)
        if self.agent_id:
            first_id = self.layout["agent_id"].start
            if out.ndim == 2:  # the common case, a batch of rows: one fancy write
                out[row_index(len(out))[:, 0], first_id + acting] = 1.0
            else:  # ``ids`` is a view into ``out``: this writes the one-hot in place.
                np.put_along_axis(out[..., self.layout["agent_id"]], acting[..., None], 1.0, axis=-1)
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
        parts = {name: out[..., sl] for name, sl in self.layout.items()}
        if image:
            parts["observation"] = own_obs.reshape(*batch, *self.image_shape)  # type: ignore[misc]
        return parts

    def split(self, observation: Any) -> dict[str, Any]:
        """Named views of observations (numpy arrays or torch tensors): :meth:`ObservationLayout.split`."""
        return self.observation_layout.split(observation)

    # ------------------------------------------------------------------ description
    def describe(self) -> dict[str, Any]:
        """A JSON-serializable description: the agents, their spaces and the layout.

        :meth:`from_description` rebuilds an equal encoder (a saved policy stores this, not a
        pickled encoder).
        """
        return {
            "possible_agents": list(self.agents),
            "observation_spaces": {a: space_to_dict(self.observation_spaces[a]) for a in self.agents},
            "action_spaces": {a: space_to_dict(self.actions.agent_spaces[a]) for a in self.agents},
            "state_space": None if self._state_space is None else space_to_dict(self._state_space),
            "share_actions": self.share_actions,
            "observation_mode": self.observation_mode,
            "agent_id": self.agent_id,
            "layout": self.observation_layout.to_dict(),
        }

    @classmethod
    def from_description(cls, data: Mapping[str, Any]) -> SequentialEncoder:
        """The encoder :meth:`describe` described.

        :raises ValueError: if the rebuilt layout differs from the described one.
        """
        agents = list(data["possible_agents"])
        state = data.get("state_space")
        encoder = cls(
            agents,
            {a: space_from_dict(data["observation_spaces"][a]) for a in agents},
            {a: space_from_dict(data["action_spaces"][a]) for a in agents},
            state_space=None if state is None else space_from_dict(state),
            share_actions=bool(data["share_actions"]),
            observation_mode=data["observation_mode"],
            agent_id=bool(data.get("agent_id", True)),  # saved before the option existed: with the id
        )
        if "layout" in data and ObservationLayout.from_dict(data["layout"]) != encoder.observation_layout:
            raise ValueError(
                "The described observation layout differs from the one this seqmarl builds from the same "
                "spaces: the policy was saved by an incompatible seqmarl version."
            )
        return encoder

    def check_spaces(
        self, possible_agents: Sequence[str], observation_space: Any, action_space: Any, state_space: Any = None
    ) -> None:
        """Check that an env has the agents and spaces this encoder was built for.

        :param possible_agents: the env's ``possible_agents``.
        :param observation_space: ``agent -> space`` (the PettingZoo method, or a mapping's ``get``).
        :param action_space: ``agent -> space``.
        :param state_space: the env's ``state_space`` (checked when the encoder includes the state).
        :raises ValueError: naming the first mismatch.
        """
        if tuple(possible_agents) != self.agents:
            raise ValueError(
                f"The env's agents {list(possible_agents)} differ from the policy's {list(self.agents)}: "
                "use the env the policy was trained on."
            )
        for agent in self.agents:
            for what, got, want in (
                ("observation", observation_space(agent), self.observation_spaces[agent]),
                ("action", action_space(agent), self.actions.agent_spaces[agent]),
            ):
                if got != want:
                    raise ValueError(
                        f"Agent {agent!r} has the {what} space {got} in this env, but the policy was trained "
                        f"with {want}: use the env the policy was trained on."
                    )
        if self.includes_state and state_space is not None and state_space != self._state_space:
            raise ValueError(f"The env's state_space {state_space} differs from the policy's {self._state_space}.")
