"""The action rules of the sequential transformation: the one place that maps actions.

The learner picks every agent's action in one **common action space**:

- ``Discrete`` agents (any sizes) → ``Discrete(max n)``; ``MultiDiscrete`` (same number of
  components) → ``MultiDiscrete(max per component)``. An agent's valid actions are a mask over
  the common space (its own count, merged with any env mask). For algorithms that do not mask,
  a choice ``c`` that is not valid executes the ``(c mod k)``-th valid action, ``k`` the number
  of valid actions (documented and deterministic).
- ``Box`` agents (1-D, any sizes) → ``Box(-1, 1, (max d,))``; an agent takes its first ``d``
  components, rescaled from [-1, 1] to its own bounds (infinite bounds pass through).

Every executed action is written into the agent's slot of the observation: one-hot per
component (Discrete/MultiDiscrete) or the executed action rescaled back to [-1, 1] (Box).

All rules work on batches of rows (one row = one acting agent of one env copy); one agent is
a batch of one (:meth:`ActionRules.to_agent_action`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal

import numpy as np
from gymnasium import spaces

ActionKind = Literal["discrete", "multidiscrete", "box"]

_ROW_INDEX: dict[int, np.ndarray] = {}


def row_index(n: int) -> np.ndarray:
    """``arange(n)[:, None]`` (read-only, cached): the row index of fancy writes into ``(n, k)`` arrays."""
    index = _ROW_INDEX.get(n)
    if index is None:
        index = np.arange(n)[:, None]
        index.flags.writeable = False
        _ROW_INDEX[n] = index
    return index


def _kind(agent: str, space: spaces.Space) -> ActionKind:
    if isinstance(space, spaces.Discrete):
        return "discrete"
    if isinstance(space, spaces.MultiDiscrete) and space.nvec.ndim == 1:
        return "multidiscrete"
    if isinstance(space, spaces.Box) and len(space.shape) == 1:
        return "box"
    raise TypeError(
        f"Agent {agent!r} has an unsupported action space {space}. The sequential "
        "transformation supports Discrete, 1-D MultiDiscrete and 1-D Box actions; "
        "flatten Tuple/Dict/Graph or multi-dimensional actions with a PettingZoo wrapper."
    )


class ActionRules:
    """The common action space of a multi-agent env's agents and the rules that map into it.

    .. code-block:: python

        rules = ActionRules(["a", "b"], {"a": Discrete(2), "b": Discrete(5)})
        rules.space                                   # Discrete(5)
        executed, codes = rules.to_agent(acting, actions, masks)   # a batch of rows
        rules.to_agent_action("a", 4)                 # one agent: 0 (4 mod 2)

    :param agents: the agents, in ``possible_agents`` order (the row index of an agent).
    :param action_spaces: each agent's action space: all ``Discrete``, all 1-D ``MultiDiscrete``
        with the same number of components, or all 1-D ``Box``.
    """

    def __init__(self, agents: Sequence[str], action_spaces: Mapping[str, spaces.Space]) -> None:
        self.agents = tuple(agents)
        self.index = {agent: k for k, agent in enumerate(self.agents)}
        for agent in self.agents:
            if agent not in action_spaces:
                raise ValueError(f"No action space for agent {agent!r}.")
        self.agent_spaces: dict[str, spaces.Space] = {a: action_spaces[a] for a in self.agents}
        kinds = {_kind(agent, space) for agent, space in self.agent_spaces.items()}
        if len(kinds) > 1:
            raise ValueError(
                f"The agents mix action space types ({sorted(kinds)}): one learner needs one common "
                "action space. Give all agents Discrete, all MultiDiscrete or all Box actions "
                "(e.g. discretize the Box agents)."
            )
        self.kind: ActionKind = kinds.pop()
        per_agent = list(self.agent_spaces.values())
        if self.kind == "box":
            self._init_box(per_agent)  # type: ignore[arg-type]
        else:
            self._init_discrete(per_agent)
        #: each agent's valid actions when the env gives no mask, shape ``(n_agents, encoding_dim)``
        self.default_masks = np.stack([self.mask(k) for k in range(len(self.agents))])

    def _init_discrete(self, per_agent: list[spaces.Space]) -> None:
        # Discrete is a MultiDiscrete of one component: one code path for both.
        nvecs, starts = [], []
        for space in per_agent:
            if isinstance(space, spaces.Discrete):
                nvecs.append(np.array([space.n], dtype=np.int64))
                starts.append(np.array([space.start], dtype=np.int64))
            else:
                assert isinstance(space, spaces.MultiDiscrete)
                nvecs.append(space.nvec.astype(np.int64))
                starts.append(np.asarray(space.start, dtype=np.int64))
        if len({len(v) for v in nvecs}) > 1:
            raise ValueError(
                "The agents' MultiDiscrete action spaces have different numbers of components "
                f"({ {a: v.tolist() for a, v in zip(self.agents, nvecs, strict=True)} }); pad them to the same length."
            )
        self.nvec = np.stack(nvecs)  # (n_agents, components)
        self.start = np.stack(starts)
        #: size of each component of the common space
        self.common_nvec = self.nvec.max(axis=0)
        #: where each component's one-hot starts in an encoding (and in a mask), plus the end
        self.component_offsets = np.concatenate([[0], np.cumsum(self.common_nvec)]).astype(np.int64)
        self.n_components = len(self.common_nvec)
        self._component_starts = self.component_offsets[:-1].copy()
        self._common_unsigned = self.common_nvec.astype(np.uint64)
        self.encoding_dim = int(self.common_nvec.sum())
        self.encoding_low = np.zeros(self.encoding_dim)
        self.space: spaces.Space = (
            spaces.Discrete(int(self.common_nvec[0]))
            if self.kind == "discrete"
            else spaces.MultiDiscrete(self.common_nvec)
        )
        self.executed_dtype: type = np.int64

    def _init_box(self, per_agent: list[spaces.Box]) -> None:
        #: each agent's action size
        self.box_dims = np.array([int(space.shape[0]) for space in per_agent], dtype=np.int64)
        dim = int(self.box_dims.max())
        self.encoding_dim = self.n_components = dim
        self.encoding_low = -np.ones(dim)
        self.component_offsets = np.zeros(0, dtype=np.int64)
        self._low = np.zeros((len(per_agent), dim))
        self._high = np.ones((len(per_agent), dim))
        for k, space in enumerate(per_agent):
            d = int(self.box_dims[k])
            self._low[k, :d], self._high[k, :d] = space.low.astype(np.float64), space.high.astype(np.float64)
        self._inside = np.arange(dim)[None, :] < self.box_dims[:, None]
        self._finite = np.isfinite(self._low) & np.isfinite(self._high)
        self._span_ok = self._finite & (self._high > self._low)
        self._safe_span = np.where(self._span_ok, self._high - self._low, 1.0)
        self._dtypes = [space.dtype for space in per_agent]
        self._one_dtype = len(set(self._dtypes)) == 1
        self._uniform_box = self._one_dtype and bool(np.all(self.box_dims == self.box_dims[0]))
        # SB3 wants a symmetric [-1, 1] Box; each agent's slice is rescaled to its own bounds.
        self.space = spaces.Box(-1.0, 1.0, (dim,), dtype=np.float32)
        self.executed_dtype = np.float64

    # ------------------------------------------------------------------ masks
    def mask(self, agent_index: int, env_mask: np.ndarray | None = None) -> np.ndarray:
        """Valid actions of one agent in the common action space (the MaskablePPO format).

        :param agent_index: the agent's index in :attr:`agents`.
        :param env_mask: the env-provided mask in the agent's own action space, if any (one flag
            per action; for MultiDiscrete the components' flags concatenated).
        :return: boolean mask; for Box actions an empty array (nothing to mask).
        :raises ValueError: for a mask of the wrong size, or one that allows no action.
        """
        if self.kind == "box":
            return np.zeros(0, dtype=bool)
        agent, nvec = self.agents[agent_index], self.nvec[agent_index]
        if env_mask is not None and env_mask.size != nvec.sum():
            raise ValueError(
                f"Agent {agent!r}'s action mask has {env_mask.size} entries but its action space "
                f"has {int(nvec.sum())} actions."
            )
        mask = np.zeros(self.encoding_dim, dtype=bool)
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

    # ------------------------------------------------------------------ common -> agent
    def to_agent(self, acting: np.ndarray, actions: Any, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map a batch of common-space actions to the executed agent actions and their slot codes.

        :param acting: acting agent indices, shape ``(batch,)``.
        :param actions: one element of :attr:`space` per row.
        :param masks: the acting agents' masks, shape ``(batch, encoding_dim)``.
        :return: ``(executed, codes)``: the executed actions, shape ``(batch, n_components)`` (for
            (Multi)Discrete the int64 index in the common space of what the agent executes, i.e.
            its own action minus its ``start``; for Box the float64 values already cast through the
            agent's dtype; :meth:`value` gives the agent's own action), and their slot codes.
        :raises ValueError: if a row is not an element of :attr:`space`.
        """
        if self.kind == "box":
            executed = self._choose_box(acting, actions)
            return executed, self.encode(acting, executed)
        index = self._choose(acting, actions, masks)
        return index, self._codes(index)

    def encode(self, acting: np.ndarray, executed: np.ndarray) -> np.ndarray:
        """Slot codes (without the ``acted`` flag) of executed actions, shape ``(batch, encoding_dim)``."""
        codes = np.zeros((len(acting), self.encoding_dim), dtype=np.float32)
        if self.kind == "box":
            low, value = self._low[acting], executed.astype(np.float64)
            normalized = np.where(self._span_ok[acting], 2.0 * (value - low) / self._safe_span[acting] - 1.0, value)
            codes[:] = np.where(self._inside[acting], np.clip(normalized, -1.0, 1.0), 0.0)
            return codes
        return self._codes(executed)

    def _codes(self, index: np.ndarray) -> np.ndarray:
        """One-hot codes of choices given as indices of the common space, ``(batch, encoding_dim)``."""
        codes = np.zeros((len(index), self.encoding_dim), dtype=np.float32)
        codes[row_index(len(index)), self._component_starts + index] = 1.0
        return codes

    def value(self, agent_index: int, executed: np.ndarray) -> Any:
        """One row of executed actions as the agent's own action (what its env ``step`` receives)."""
        if self.kind == "box":
            return executed[: self.box_dims[agent_index]].astype(self._dtypes[agent_index])
        if self.kind == "discrete":
            return np.int64(executed[0] + self.start[agent_index, 0])
        return executed + self.start[agent_index]

    def values(self, executed: np.ndarray) -> np.ndarray | None:
        """:meth:`value` of many rows at once, when every agent's action has one shape and dtype.

        :param executed: shape ``(*batch, n_agents, n_components)``: every agent's executed action,
            in ``agents`` order (as the round engine keeps them).
        :return: ``out`` with ``out[..., k]`` equal (values, dtype, shape) to ``value(k, executed[..., k, :])``;
            ``None`` when the agents' actions differ in shape or dtype.
        """
        if self.kind == "discrete":
            return executed[..., 0] + self.start[:, 0]
        if self.kind == "multidiscrete":
            return executed + self.start
        if self._uniform_box:
            return executed[..., : self.box_dims[0]].astype(self._dtypes[0])
        return None

    # ------------------------------------------------------------------ one agent: a batch of one
    def to_agent_action(self, agent: str, action: Any, mask: np.ndarray | None = None) -> Any:
        """The action ``agent`` executes for a choice in the common space (see the module rules).

        :param agent: the acting agent.
        :param action: an element of :attr:`space`.
        :param mask: the agent's mask from :meth:`mask` (default: every own action valid).
        :raises ValueError: if ``action`` is not in the common action space.
        """
        k = self.index[agent]
        masks = (self.default_masks[k] if mask is None else mask)[None]
        executed, _ = self.to_agent(np.array([k]), np.asarray(action)[None], masks)
        return self.value(k, executed[0])

    def encode_action(self, agent: str, agent_action: Any) -> np.ndarray:
        """The slot code of an action in ``agent``'s own space (without the ``acted`` flag)."""
        k = self.index[agent]
        if self.kind == "box":
            executed = np.zeros((1, self.encoding_dim))
            executed[0, : self.box_dims[k]] = np.asarray(agent_action, dtype=np.float64)
        else:
            executed = np.atleast_1d(np.asarray(agent_action, dtype=np.int64))[None] - self.start[k]
        return self.encode(np.array([k]), executed)[0]

    # ------------------------------------------------------------------ rules
    def _choose(self, acting: np.ndarray, actions: Any, masks: np.ndarray) -> np.ndarray:
        """Each row's choice per component, as an index of the common space (the mod-k rule applied)."""
        array = np.asarray(actions)
        batch = acting.shape[0]
        if array.size != batch * self.n_components:
            self._refuse(acting, array)
        choices = array.reshape(batch, self.n_components)
        if array.dtype.kind not in "iu":  # floats are accepted when they hold whole numbers
            if array.dtype.kind != "f" or not bool(np.all(np.mod(choices, 1) == 0)):
                self._refuse(acting, array)
        if choices.dtype != np.int64:
            choices = choices.astype(np.int64)
        # one comparison for both bounds: negative choices view as huge unsigned numbers
        if np.count_nonzero(choices.view(np.uint64) >= self._common_unsigned):
            self._refuse(acting, array)
        valid = masks[row_index(batch), choices + self._component_starts]
        if np.count_nonzero(valid) == valid.size:
            return choices
        index = choices.copy()
        for c in np.flatnonzero(~valid.all(axis=0)):  # the (choice mod k)-th valid action, k valid actions
            block = masks[:, self.component_offsets[c] : self.component_offsets[c + 1]]
            counts = np.cumsum(block, axis=1)
            rank = index[:, c] % counts[:, -1]
            index[:, c] = np.where(valid[:, c], index[:, c], np.argmax(counts > rank[:, None], axis=1))
        return index

    def _choose_box(self, acting: np.ndarray, actions: Any) -> np.ndarray:
        array = np.asarray(actions)
        shape = (acting.shape[0], *self.space.shape)  # type: ignore[misc]
        ok = array.shape == shape and bool(np.all(np.isfinite(array)))
        ok = ok and bool(np.all(array >= -1.0) and np.all(array <= 1.0))
        if not ok:
            self._refuse(acting, array)
        normalized = array.astype(np.float32).astype(np.float64)
        low, high = self._low[acting], self._high[acting]
        scaled = np.where(self._finite[acting], low + (normalized + 1.0) * 0.5 * (high - low), normalized)
        scaled = np.clip(scaled, low, high)
        # the agent executes its own dtype; the slot codes that executed value
        if self._one_dtype:
            return scaled.astype(self._dtypes[0]).astype(np.float64)
        for k, dtype in enumerate(self._dtypes):
            rows = acting == k
            scaled[rows] = scaled[rows].astype(dtype).astype(np.float64)
        return scaled

    def _refuse(self, acting: np.ndarray, array: np.ndarray) -> None:
        """Raise for the first row that is not an element of the common space."""
        rows = array.reshape(acting.shape[0], -1) if array.ndim and array.shape[0] == acting.shape[0] else None
        bad: Any = array
        if rows is not None and array.shape[0] > 1:
            for row in array:
                if not self._is_element(row):
                    bad = row
                    break
        elif rows is not None:
            bad = array[0]
        raise ValueError(
            f"Action {bad!r} is outside the sequential env's action space {self.space}. "
            "Pass an element of env.action_space (SB3 algorithms do this already)."
        )

    def _is_element(self, row: np.ndarray) -> bool:
        if self.kind == "box":
            return row.shape == self.space.shape and bool(np.all(np.isfinite(row)) and np.all(np.abs(row) <= 1.0))
        flat = row.reshape(-1)
        integral = np.issubdtype(flat.dtype, np.integer) or (
            np.issubdtype(flat.dtype, np.floating) and bool(np.all(np.mod(flat, 1) == 0))
        )
        return bool(integral and flat.size == self.n_components and np.all((flat >= 0) & (flat < self.common_nvec)))
