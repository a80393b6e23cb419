"""The encoder's action rules applied to a whole batch of sub-steps at once.

:meth:`SequentialEncoder.to_agent_action` and :meth:`SequentialEncoder.encode_action` work on
one agent's action; a vectorized env needs them for every env copy in one numpy call. This
module applies exactly the same rules (tested against the per-agent methods), from the
encoder's public description of the agents' action spaces, so that the rules still have one
definition of meaning: the encoder's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from seqmarl.sequential.encoding import SequentialEncoder


class BatchedActionMap:
    """Maps a batch of common-space actions to executed agent actions and their slot encodings.

    .. code-block:: python

        actions = BatchedActionMap(encoder)
        executed, encodings = actions.map(acting, batch_of_actions, masks)
        agent_action = actions.value(acting[0], executed[0])  # as encoder.to_agent_action returns it

    :param encoder: the env's encoder.
    """

    def __init__(self, encoder: SequentialEncoder) -> None:
        self.encoder = encoder
        self.kind = encoder.action_kind
        agents = encoder.agents
        per_agent = [encoder.agent_action_spaces[a] for a in agents]
        if self.kind == "box":
            dim = encoder.action_encoding_dim
            self._dims = np.array([int(s.shape[0]) for s in per_agent])  # type: ignore[index]
            self._low = np.zeros((len(agents), dim))
            self._high = np.ones((len(agents), dim))
            self._inside = np.arange(dim)[None, :] < self._dims[:, None]
            for k, space in enumerate(per_agent):
                assert isinstance(space, spaces.Box)
                d = int(space.shape[0])
                self._low[k, :d] = space.low.astype(np.float64)
                self._high[k, :d] = space.high.astype(np.float64)
            self._finite = np.isfinite(self._low) & np.isfinite(self._high)
            self._span_ok = self._finite & (self._high > self._low)
            self._safe_span = np.where(self._span_ok, self._high - self._low, 1.0)
            self._dtypes = [s.dtype for s in per_agent]
            self.n_components = dim
        else:
            nvec = np.ones((len(agents), len(encoder.common_nvec)), dtype=np.int64)
            start = np.zeros_like(nvec)
            for k, space in enumerate(per_agent):
                if isinstance(space, spaces.Discrete):
                    nvec[k, 0], start[k, 0] = int(space.n), int(space.start)
                else:
                    assert isinstance(space, spaces.MultiDiscrete)
                    nvec[k], start[k] = space.nvec, np.asarray(space.start, dtype=np.int64)
            self._start = start
            self._common = np.asarray(encoder.common_nvec, dtype=np.int64)
            self._offsets = np.asarray(encoder.component_offsets, dtype=np.int64)
            self.n_components = len(self._common)
        #: each agent's mask when the env provides none (``encoder.action_mask(agent)``)
        self.default_masks = np.stack([encoder.action_mask(a) for a in agents])

    def map(self, acting: np.ndarray, actions: Any, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply :meth:`SequentialEncoder.to_agent_action` and ``encode_action`` row by row.

        :param acting: acting agent indices, shape ``(batch,)``.
        :param actions: actions in the common action space, one per row.
        :param masks: the acting agents' masks, shape ``(batch, action_encoding_dim)``.
        :return: ``(executed, encodings)``: executed actions (``(batch, n_components)``, int64
            with each agent's ``start`` added, or float64 Box values already cast to the agent's
            dtype) and slot encodings without the ``acted`` flag (``float32``).
        """
        if self.kind == "box":
            return self._map_box(acting, actions)
        return self._map_discrete(acting, actions, masks)

    def values(self, executed: np.ndarray) -> np.ndarray | None:
        """:meth:`value` of many rows at once, when every agent's value has one shape and dtype.

        :param executed: executed actions, shape ``(*batch, n_components)``.
        :return: ``out`` with ``out[j]`` equal (values, dtype, shape) to ``value(k, executed[j])``
            for every agent ``k``, shape ``batch`` or ``(*batch, d)``; ``None`` when the agents'
            values differ in shape or dtype (heterogeneous Box actions).
        """
        if self.kind == "discrete":
            return executed[..., 0]
        if self.kind == "multidiscrete":
            return executed.copy()
        if len(set(self._dtypes)) == 1 and bool(np.all(self._dims == self._dims[0])):
            return executed[..., : self._dims[0]].astype(self._dtypes[0])
        return None

    def value(self, agent_index: int, executed: np.ndarray) -> Any:
        """The executed action of one row in the form ``encoder.to_agent_action`` returns it."""
        if self.kind == "box":
            return executed[: self._dims[agent_index]].astype(self._dtypes[agent_index])
        if self.kind == "discrete":
            return np.int64(executed[0])
        return executed.copy()

    # ------------------------------------------------------------------ discrete
    def _map_discrete(self, acting: np.ndarray, actions: Any, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        array = np.asarray(actions)
        batch = acting.shape[0]
        choices = array.reshape(batch, -1) if array.size == batch * self.n_components else None
        ok = choices is not None
        if ok and not np.issubdtype(array.dtype, np.integer):
            ok = bool(np.issubdtype(array.dtype, np.floating)) and bool(np.all(np.mod(array, 1) == 0))
        if ok:
            assert choices is not None
            choices = choices.astype(np.int64)
            ok = bool(np.all(choices >= 0) and np.all(choices < self._common))
        if not ok:
            self._raise_invalid(acting, array)
        assert choices is not None
        rows = np.arange(batch)
        executed = np.empty((batch, self.n_components), dtype=np.int64)
        encodings = np.zeros((batch, self.encoder.action_encoding_dim), dtype=np.float32)
        for c in range(self.n_components):
            lo, hi = self._offsets[c], self._offsets[c + 1]
            block = masks[:, lo:hi]
            choice = choices[:, c]
            valid = block[rows, choice]
            if valid.all():
                index = choice
            else:
                # the (choice mod k)-th valid action, k = number of valid actions
                counts = np.cumsum(block, axis=1)
                rank = choice % counts[:, -1]
                index = np.where(valid, choice, np.argmax(counts > rank[:, None], axis=1))
            executed[:, c] = index + self._start[acting, c]
            encodings[rows, lo + index] = 1.0
        return executed, encodings

    # ------------------------------------------------------------------ box
    def _map_box(self, acting: np.ndarray, actions: Any) -> tuple[np.ndarray, np.ndarray]:
        array = np.asarray(actions)
        shape = (acting.shape[0], *self.encoder.action_space.shape)  # type: ignore[misc]
        ok = array.shape == shape and bool(np.all(np.isfinite(array)))
        ok = ok and bool(np.all(array >= -1.0) and np.all(array <= 1.0))
        if not ok:
            self._raise_invalid(acting, array)
        normalized = array.astype(np.float32).astype(np.float64)
        low, high, finite = self._low[acting], self._high[acting], self._finite[acting]
        scaled = np.where(finite, low + (normalized + 1.0) * 0.5 * (high - low), normalized)
        scaled = np.clip(scaled, low, high)
        # the agent executes its own dtype; the slot encodes that executed value
        if len(set(self._dtypes)) == 1:
            scaled = scaled.astype(self._dtypes[0]).astype(np.float64)
        else:
            for k, dtype in enumerate(self._dtypes):
                rows = acting == k
                scaled[rows] = scaled[rows].astype(dtype).astype(np.float64)
        span_ok = self._span_ok[acting]
        encoded = np.where(span_ok, 2.0 * (scaled - low) / self._safe_span[acting] - 1.0, scaled)
        encoded = np.where(self._inside[acting], np.clip(encoded, -1.0, 1.0), 0.0).astype(np.float32)
        return scaled, encoded

    def _raise_invalid(self, acting: np.ndarray, array: np.ndarray) -> None:
        # Let the encoder word the error for the first row it refuses.
        agents = self.encoder.agents
        if array.ndim >= 1 and array.shape[0] == acting.shape[0]:
            for row, k in zip(array, acting, strict=True):
                self.encoder.to_agent_action(agents[int(k)], row)
        raise ValueError(
            f"Actions {array!r} do not fit the batch: pass one element of the sequential env's action "
            f"space {self.encoder.action_space} per env copy (SB3 algorithms do this already)."
        )
