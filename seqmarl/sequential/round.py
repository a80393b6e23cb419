"""Rounds of Algorithm 1: within a real env step, the live agents choose one after another.

:class:`RoundBatch` holds the rounds of ``n`` env copies in arrays (acting order, position,
own observations, previous-action slots, masks, executed actions). It is the only place that
knows who acts, what the acting agent sees and what an action becomes; the training env
(:class:`~seqmarl.SequentialEnv`, one copy), the vec env (:class:`~seqmarl.SequentialVecEnv`,
``n`` copies), execution (:class:`~seqmarl.JointPolicy`) and distillation all drive it, so a
policy acts at execution exactly as it was trained. What happens between rounds (the real
step, the team reward, the episode end) is :mod:`seqmarl.sequential.engine`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from seqmarl.sequential.actions import row_index
from seqmarl.sequential.backends import StackedObservations
from seqmarl.sequential.encoding import SequentialEncoder


def live_agents(
    possible_agents: Sequence[str],
    agents: Sequence[str],
    terminations: Mapping[str, Any] | None = None,
    truncations: Mapping[str, Any] | None = None,
) -> list[str]:
    """The agents that act in the next round, in ``possible_agents`` order.

    An agent is live when the env lists it in ``agents`` and did not just terminate or get
    truncated (some envs keep departed agents in ``agents`` for one more step). Departed agents
    are skipped: nothing is asked of them and their slots stay empty.
    """
    present = set(agents)
    terminations, truncations = terminations or {}, truncations or {}
    return [
        agent
        for agent in possible_agents
        if agent in present and not (terminations.get(agent, False) or truncations.get(agent, False))
    ]


#: from how many rounds on :meth:`RoundBatch.begin` copies observations in one block (measured)
_BLOCK_FILL_MIN_ROUNDS = 4


class RoundBatch:
    """The rounds of ``n`` env copies, side by side (row ``i`` is copy ``i``'s round).

    .. code-block:: python

        rounds = RoundBatch(encoder, n=4)
        rounds.begin([0, 1, 2, 3], orders, observations, infos)
        while not rounds.complete.all():
            pending = rounds.pending()
            rounds.act(model.predict(rounds.observe(pending))[0], pending)
        rounds.joint_actions()          # one {agent: action} per copy

    :param encoder: the env's encoder (layout and action rules).
    :param n: number of rounds (env copies).
    """

    def __init__(self, encoder: SequentialEncoder, n: int) -> None:
        self.encoder, self.n = encoder, int(n)
        enc, rules = encoder, encoder.actions
        self.rows = np.arange(self.n)
        self._names = np.array(enc.agents, dtype=object)
        #: ``order_index[i, p]``: the agent (index) at position ``p`` of round ``i`` (one spare column,
        #: so that a complete round's ``position`` still indexes it)
        self.order_index = np.zeros((self.n, enc.n_agents + 1), dtype=np.int64)
        #: acting order of each round (agent names)
        self.orders: list[list[str]] = [[] for _ in range(self.n)]
        self.length = np.zeros(self.n, dtype=np.int64)
        #: how many agents of each round have acted
        self.position = np.zeros(self.n, dtype=np.int64)
        #: the acting agent (index) of each round (of a complete round: any agent, nobody acts)
        self.current = np.zeros(self.n, dtype=np.int64)
        # Per agent of each round. Rows of agents that are not in a round hold stale values nobody reads.
        self.own: np.ndarray = np.zeros((self.n, enc.n_agents, enc.own_obs_dim), dtype=enc.own_dtype)
        self.slots = np.zeros((self.n, enc.n_agents, enc.slot_dim), dtype=np.float32)
        self.masks = np.zeros((self.n, *rules.default_masks.shape), dtype=bool)
        self.executed: np.ndarray = np.zeros((self.n, enc.n_agents, rules.n_components), dtype=rules.executed_dtype)
        self.state = np.zeros((self.n, enc.state_dim), dtype=np.float32)
        # Agents whose own observation is a float32 copy (the encoder's rule): written straight
        # into the arrays, and a whole round in one copy when every agent has one such size.
        self._plain = enc.plain_copy_dims
        dims = set(self._plain.values())
        self._uniform_dim = dims.pop() if len(self._plain) == enc.n_agents and len(dims) == 1 else None
        #: rounds whose masks are their agents' defaults (no env mask written since)
        self._default_masks = np.zeros(self.n, dtype=bool)

    # ------------------------------------------------------------------ begin
    def begin(
        self,
        rows: Sequence[int],
        orders: Sequence[list[str]],
        observations: Sequence[Mapping[str, Any]],
        infos: Sequence[Mapping[str, Any] | None],
        states: Sequence[Any] | None = None,
    ) -> None:
        """Start new rounds: nobody has acted, the agents of ``orders`` act in that order.

        :param rows: the rounds to start.
        :param orders: each round's acting order (live agents, each once).
        :param observations: each round's PettingZoo observation dict (holds every acting agent).
        :param infos: each round's PettingZoo info dict (an agent's ``"action_mask"`` is used).
        :param states: each round's raw ``state()``, when the encoder includes it.
        :raises ValueError: if an acting agent has no observation.
        """
        enc = self.encoder
        # One block copy for many rounds pays from a few rounds on; below, agent by agent is cheaper.
        dim = self._uniform_dim if len(rows) >= _BLOCK_FILL_MIN_ROUNDS else None
        batch: list[int] = []
        arrays: list[np.ndarray] = []
        one_by_one: list[tuple[int, Mapping[str, Any], Mapping[str, Any]]] = []
        for i, order, observation, info in zip(rows, orders, observations, infos, strict=True):
            stacked = type(observation) is StackedObservations and observation.agents == tuple(order)
            if not stacked and not all(agent in observation for agent in order):
                missing = [agent for agent in order if agent not in observation]
                raise ValueError(f"The env returned no observation for the live agents {missing}.")
            if order != self.orders[i]:
                self.orders[i] = list(order)
                self.length[i] = len(order)
                self.order_index[i, : len(order)] = [enc.agent_index[agent] for agent in order]
            info = info or {}
            # The common case, for all rounds at once: float32 Box observations of one size and no
            # env mask, where the encoder's rules reduce to a copy and the default masks.
            if dim is not None and all(type(v) is dict and not v for v in info.values()):
                batch.append(i)
                if stacked:  # sent as one array by a worker
                    arrays.extend(observation.block)  # type: ignore[attr-defined]
                else:
                    arrays.extend([observation[agent] for agent in order])
            else:
                one_by_one.append((i, observation, info))
        index: Any = slice(None) if len(rows) == self.n else np.asarray(rows, dtype=np.int64)
        self.position[index] = 0
        self.current[index] = self.order_index[index, 0]
        self.slots[index] = 0.0
        if batch and not self._fill_batch(batch, arrays):
            by_row = dict(zip(rows, zip(observations, infos, strict=True), strict=True))
            one_by_one += [(i, by_row[i][0], by_row[i][1] or {}) for i in batch]
        for i, observation, info in one_by_one:
            self._fill_round(i, observation, info)
        if enc.includes_state:
            if states is None:
                raise ValueError("This encoder includes the global state: pass each round's state().")
            for i, state in zip(rows, states, strict=True):
                self.state[i] = enc.flatten_state(state)

    def _fill_batch(self, batch: list[int], arrays: list[np.ndarray]) -> bool:
        """Own observations and default masks of the rounds ``batch`` from their agents' ``arrays``.

        :return: ``False`` (nothing written) unless every array is float32 of the agents' size.
        """
        dim = int(self._uniform_dim)  # type: ignore[arg-type]
        try:
            block = np.stack(arrays)
        except (ValueError, TypeError):
            return False  # the agent-by-agent path words the error
        if block.dtype != np.float32 or block.size != len(arrays) * dim:
            return False
        rows = np.asarray(batch, dtype=np.int64)
        lengths = self.length[rows]
        if np.count_nonzero(lengths == self.encoder.n_agents) == len(lengths):
            self.own[rows[:, None], self.order_index[rows, :-1], :dim] = block.reshape(len(batch), -1, dim)
        else:
            columns = np.concatenate([self.order_index[i, :n] for i, n in zip(batch, lengths.tolist(), strict=True)])
            self.own[np.repeat(rows, lengths), columns, :dim] = block.reshape(-1, dim)
        defaults = self._default_masks[rows]
        if np.count_nonzero(defaults) < len(rows):
            stale = rows[~defaults]
            self.masks[stale] = self.encoder.actions.default_masks
            self._default_masks[stale] = True
        return True

    def _fill_round(self, i: int, observations: Mapping[str, Any], infos: Mapping[str, Any]) -> None:
        """Own observations and masks of round ``i``, agent by agent (the encoder's rules)."""
        enc = self.encoder
        index, plain, default_masks = enc.agent_index, self._plain, enc.actions.default_masks
        self._default_masks[i] = False
        for agent in self.orders[i]:
            a = index[agent]
            dim = plain.get(agent)
            info = infos.get(agent)
            if dim is None or (isinstance(info, Mapping) and info.get("action_mask") is not None):
                self.own[i, a], self.masks[i, a] = enc.agent_input(agent, observations[agent], info)
            else:  # a float32 Box observation and no env mask: a copy and the default mask
                self.own[i, a, :dim] = np.asarray(observations[agent], dtype=np.float32).reshape(dim)
                self.masks[i, a] = default_masks[a]

    # ------------------------------------------------------------------ sub-steps
    @property
    def complete(self) -> np.ndarray:
        """Whether each round's agents have all chosen, shape ``(n,)``."""
        return self.position >= self.length

    def pending(self) -> np.ndarray:
        """The rounds in which some agent still has to choose."""
        return np.flatnonzero(self.position < self.length)

    def acting(self, rows: np.ndarray | None = None) -> np.ndarray:
        """Index (in ``possible_agents``) of each round's acting agent (rounds not complete)."""
        return self.current if rows is None else self.current[rows]

    def acting_agents(self, rows: np.ndarray | None = None) -> list[str]:
        """Name of each round's acting agent."""
        return self._names[self.acting(rows)].tolist()

    def observe(self, rows: np.ndarray | None = None) -> Any:
        """The sub-step observations of the acting agents (flat ``(len(rows), obs_dim)`` or a dict)."""
        acting = self.acting(rows)
        if rows is None:
            state = self.state if self.encoder.includes_state else None
            return self.encoder.encode(self.own[self.rows, acting], acting, self.slots, state)
        state = self.state[rows] if self.encoder.includes_state else None
        return self.encoder.encode(self.own[rows, acting], acting, self.slots[rows], state)

    def action_masks(self, rows: np.ndarray | None = None) -> np.ndarray:
        """The acting agents' valid actions in the common action space, ``(len(rows), n_actions)``."""
        rows = self.rows if rows is None else rows
        return self.masks[rows, self.acting(rows)]

    def act(self, actions: Any, rows: np.ndarray | None = None) -> np.ndarray:
        """Record the acting agents' choices (elements of the common action space, one per row).

        :param actions: the learner's actions for ``rows``.
        :param rows: the rounds that act (default: all; each must be pending).
        :return: the rounds among ``rows`` that are now complete.
        :raises ValueError: for an action outside the common action space.
        """
        every = rows is None
        rows = self.rows if rows is None else rows
        acting = self.current if every else self.current[rows]
        executed, codes = self.encoder.actions.to_agent(acting, actions, self.masks[rows, acting])
        self.slots[rows, acting, 0] = 1.0
        self.slots[rows, acting, 1:] = codes
        self.executed[rows, acting] = executed
        if every:  # whole-array updates: cheaper than indexing every row
            self.position += 1
            self.current = self.order_index[rows, self.position]
            return (self.position >= self.length).nonzero()[0]
        position = self.position[rows] + 1
        self.position[rows] = position
        self.current[rows] = self.order_index[rows, position]
        return rows[position >= self.length[rows]]

    # ------------------------------------------------------------------ results
    def packed_joint_actions(self, rows: Sequence[int]) -> tuple[list[list[str]], np.ndarray] | None:
        """The joint actions of ``rows`` as ``(orders, values)``, ``values[k, p]`` the action of
        ``orders[k][p]``; ``None`` when the agents' actions differ in shape or dtype."""
        index = np.asarray(rows, dtype=np.int64)
        values = self.encoder.actions.values(self.executed[index])
        if values is None:
            return None
        # (round, agent index, ...) -> (round, acting position, ...)
        return [self.orders[i] for i in rows], values[row_index(len(index)), self.order_index[index, :-1]]

    def joint_actions(self, rows: Sequence[int] | None = None) -> list[dict[str, Any]]:
        """Each round's ``{agent: action}`` (in acting order, each in the agent's own space)."""
        rows = self.rows.tolist() if rows is None else list(rows)
        packed = self.packed_joint_actions(rows)
        if packed is not None:
            orders, values = packed
            return [dict(zip(order, row, strict=False)) for order, row in zip(orders, values, strict=True)]
        value, index = self.encoder.actions.value, self.encoder.agent_index
        return [{agent: value(index[agent], self.executed[i, index[agent]]) for agent in self.orders[i]} for i in rows]
