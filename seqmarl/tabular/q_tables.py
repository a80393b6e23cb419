"""The Q-tables of the three tabular learners and their update rules, one real step (a round) at a time.

* :class:`JointQTable`: Q-learning on the joint MDP, one entry per (state, joint action).
* :class:`SequentialQTable`: Q-learning on the transformed MDP, one entry per (state, actions of
  the agents before, own action): agent ``k`` of a round sees the state and the ``k`` actions
  chosen before it; intermediate sub-steps give reward 0 and lead deterministically to the next
  agent's sub-state; the last one plays the real step. Every sub-step is discounted by
  ``gamma ** (1 / n)`` (:func:`~seqmarl.transformed_gamma`). With ``deterministic_backup`` it is
  the paper's Algorithm 2 (QLDT): an intermediate transition is deterministic, so its entry is
  set to the discounted max of its successor instead of being averaged, right after the real
  step's update, from the last agent back to the first (the stack of Algorithm 2).

Both expose the same three calls, which the training loop of :mod:`seqmarl.tabular.learners` drives:
``begin_round`` (choose the round's joint action, epsilon-greedy), ``end_round`` (learn from the
real step) and ``greedy`` (the learned joint action).
"""

from __future__ import annotations

import random
import zlib
from collections.abc import Callable
from typing import Literal

from seqmarl.sequential.env import transformed_gamma
from seqmarl.tabular.env_view import JointAction, StateKey, TabularEnv

__all__ = ["Exploration", "JointQTable", "SequentialQTable"]

Exploration = Literal["round", "sub_step"]
Row = list[float]
SubState = tuple[StateKey, JointAction]  # (state, actions of the agents before the one acting)


def behaviour_index(row: Row, explore: bool, rng: random.Random) -> int:
    """The epsilon-greedy choice: uniform when exploring, else the greedy entry with ties broken at random."""
    if explore:
        return rng.randrange(len(row))
    best = max(row)
    if row.count(best) == 1:
        return row.index(best)
    ties = [i for i, value in enumerate(row) if value == best]
    return ties[rng.randrange(len(ties))]


def fixed_pick(key: StateKey, prefix: JointAction, n: int) -> int:
    """A fixed pseudo-random choice among ``n`` tied entries of the sub-state ``(key, prefix)``.

    The greedy policy's tie-break: not the lowest index, since the paper's games put many optima
    at action 0, which would let an untrained table look optimal. crc32, not ``hash()``: string
    hashes are salted per process, and evaluations must be reproducible.
    """
    return zlib.crc32(repr((key[0], prefix)).encode(), zlib.crc32(b"\x00".join(key[1]))) % n


def greedy_index(row: Row | None, key: StateKey, prefix: JointAction, n: int) -> int:
    """The greedy entry of ``row`` (``n`` entries; ``None``: not visited yet, all tied); ties by :func:`fixed_pick`."""
    if row is None:
        return fixed_pick(key, prefix, n)
    best = max(row)
    if row.count(best) == 1:
        return row.index(best)
    ties = [i for i, value in enumerate(row) if value == best]
    return ties[fixed_pick(key, prefix, len(ties))]


class JointQTable:
    """Q-learning on the joint MDP: ``Q(s, (a_1, ..., a_n))``, epsilon-greedy over joint actions.

    .. code-block:: python

        table = JointQTable(TabularEnv(make("matrix-table1")), 0.1, 0.1, 1.0, 0.0)
        joint = table.begin_round(key, random.Random(0))      # key: TabularEnv.key(observations, live)
        table.end_round(reward, None)                          # the episode ended

    :param view: the env's tabular view (joint actions per live set).
    :param epsilon: exploration probability of a real step.
    :param learning_rate: the step size of the update.
    :param gamma: discount per real step.
    :param q_init: the initial value of every entry.
    """

    def __init__(self, view: TabularEnv, epsilon: float, learning_rate: float, gamma: float, q_init: float) -> None:
        self.view, self.epsilon, self.alpha, self.gamma, self.q_init = view, epsilon, learning_rate, gamma, q_init
        self.table: dict[StateKey, Row] = {}
        self._last: tuple[Row, int] | None = None

    def _row(self, key: StateKey) -> Row:
        row = self.table.get(key)
        if row is None:
            row = self.table[key] = [self.q_init] * len(self.view.joint_actions(key[0]))
        return row

    def begin_round(self, key: StateKey, rng: random.Random) -> JointAction:
        """:return: the epsilon-greedy joint action of the live agents in state ``key``."""
        row = self._row(key)
        if rng.random() < self.epsilon:
            # Uniform over joint actions, drawn agent by agent as an exploring round of the
            # transformed learners draws them: with one seed, all three explore alike.
            index = 0
            for agent in key[0]:
                index = index * self.view.action_counts[agent] + rng.randrange(self.view.action_counts[agent])
        else:
            index = self._greedy(row, key, lambda prefix, n: rng.randrange(n))
        self._last = (row, index)
        return self.view.joint_actions(key[0])[index]

    def _greedy(self, row: Row | None, key: StateKey, pick: Callable[[JointAction, int], int]) -> int:
        """The index of a best joint action; ties broken agent by agent with ``pick(prefix, n_tied)``.

        Agent by agent, as the transformed learners meet the same ties one sub-state at a time:
        so with one seed, QLDT and this table break them alike, and act alike (Proposition A.2).
        """
        joint_actions = self.view.joint_actions(key[0])
        if row is not None:
            best = max(row)
            if row.count(best) == 1:
                return row.index(best)
            tied = [joint for joint, value in zip(joint_actions, row, strict=True) if value == best]
        else:
            tied = joint_actions
        prefix: JointAction = ()
        for k in range(len(key[0])):
            options = sorted({joint[k] for joint in tied})
            choice = options[pick(prefix, len(options))] if len(options) > 1 else options[0]
            tied = [joint for joint in tied if joint[k] == choice]
            prefix = (*prefix, choice)
        return joint_actions.index(prefix)

    def end_round(self, reward: float, next_key: StateKey | None) -> None:
        """Learn from the real step: ``Q(s, a) += alpha (r + gamma max Q(s', .) - Q(s, a))``.

        :param reward: the step's team reward.
        :param next_key: the state reached; ``None`` when the episode ended (no bootstrap).
        """
        assert self._last is not None, "end_round() without begin_round()"
        row, index = self._last
        target = reward if next_key is None else reward + self.gamma * max(self._row(next_key))
        row[index] += self.alpha * (target - row[index])
        self._last = None

    def greedy(self, key: StateKey) -> JointAction:
        """:return: the joint action with the highest learned value in state ``key``."""
        index = self._greedy(self.table.get(key), key, lambda prefix, n: fixed_pick(key, prefix, n))
        return self.view.joint_actions(key[0])[index]

    @property
    def size(self) -> int:
        """Number of Q entries created so far."""
        return sum(len(row) for row in self.table.values())


class SequentialQTable:
    """Q-learning on the transformed MDP (``deterministic_backup=False``) or QLDT (``True``).

    .. code-block:: python

        table = SequentialQTable(TabularEnv(make("matrix-table1")), 0.1, 0.1, 1.0, 0.0, deterministic_backup=True)
        joint = table.begin_round(key, random.Random(0))      # every agent in turn, intermediate backups
        table.end_round(reward, next_key)                      # the real step, then the stack

    :param view: the env's tabular view.
    :param epsilon: exploration probability (of a round, or of each sub-step: ``exploration``).
    :param learning_rate: the step size of the real step's update (and of the intermediate
        ones without ``deterministic_backup``).
    :param gamma: discount per real step; each sub-step is discounted by ``gamma ** (1 / n)``.
    :param q_init: the initial value of every entry.
    :param deterministic_backup: Algorithm 2 (QLDT): intermediate entries take their successor's
        discounted max, set at once instead of averaged.
    :param exploration: ``"round"``: with probability ``epsilon`` a whole round is random (every
        agent uniform), the joint learner's epsilon-greedy, so that the learners differ only in their
        updates; ``"sub_step"``: every sub-step explores on its own with probability ``epsilon``
        (plain single-agent epsilon-greedy on the transformed MDP).
    """

    def __init__(
        self,
        view: TabularEnv,
        epsilon: float,
        learning_rate: float,
        gamma: float,
        q_init: float,
        deterministic_backup: bool,
        exploration: Exploration = "round",
    ) -> None:
        if exploration not in ("round", "sub_step"):
            raise ValueError(f"exploration must be 'round' or 'sub_step', got {exploration!r}.")
        self.view, self.epsilon, self.alpha, self.q_init = view, epsilon, learning_rate, q_init
        self.gamma_sub = transformed_gamma(gamma, len(view.possible_agents))
        self.deterministic_backup, self.exploration = deterministic_backup, exploration
        self.table: dict[SubState, Row] = {}
        # The round's sub-steps (entry, action index, successor) — Algorithm 2's stack v.
        self._stack: list[tuple[Row, int, Row]] = []
        self._last: tuple[Row, int] | None = None

    def _row(self, key: StateKey, prefix: JointAction) -> Row:
        row = self.table.get((key, prefix))
        if row is None:
            agent = key[0][len(prefix)]
            row = self.table[(key, prefix)] = [self.q_init] * self.view.action_counts[agent]
        return row

    def begin_round(self, key: StateKey, rng: random.Random) -> JointAction:
        """Choose the live agents' actions one after another, learning from each intermediate sub-step.

        :return: the round's joint action.
        """
        live = key[0]
        explore_round = self.exploration == "round" and rng.random() < self.epsilon
        prefix: JointAction = ()
        row = self._row(key, prefix)
        self._stack.clear()
        for k, agent in enumerate(live):
            explore = explore_round if self.exploration == "round" else rng.random() < self.epsilon
            index = behaviour_index(row, explore, rng)
            prefix = (*prefix, self.view.action_starts[agent] + index)
            if k == len(live) - 1:
                self._last = (row, index)
                break
            successor = self._row(key, prefix)  # deterministic, reward 0
            target = self.gamma_sub * max(successor)
            if self.deterministic_backup:
                row[index] = target
                self._stack.append((row, index, successor))
            else:
                row[index] += self.alpha * (target - row[index])
            row = successor
        return prefix

    def end_round(self, reward: float, next_key: StateKey | None) -> None:
        """Learn from the real step (the last sub-step); QLDT then backs the round up to its first agent."""
        assert self._last is not None, "end_round() without begin_round()"
        row, index = self._last
        target = reward if next_key is None else reward + self.gamma_sub * max(self._row(next_key, ()))
        row[index] += self.alpha * (target - row[index])
        while self._stack:  # last pushed first: each entry sees its successor's new value
            entry, entry_index, successor = self._stack.pop()
            entry[entry_index] = self.gamma_sub * max(successor)
        self._last = None

    def greedy(self, key: StateKey) -> JointAction:
        """:return: the agents' greedy actions, each given the ones chosen before it."""
        prefix: JointAction = ()
        for agent in key[0]:
            index = greedy_index(self.table.get((key, prefix)), key, prefix, self.view.action_counts[agent])
            prefix = (*prefix, self.view.action_starts[agent] + index)
        return prefix

    @property
    def size(self) -> int:
        """Number of Q entries created so far."""
        return sum(len(row) for row in self.table.values())
