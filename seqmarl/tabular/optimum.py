"""The exact optimal team return of a seeded episode, by exhaustive search over joint actions.

The reference the tabular learners (and their tests) are checked against. It needs nothing of
the env but PettingZoo's API, Discrete actions and determinism given the seed: every node is
reached by replaying its joint-action prefix from ``reset(seed=seed)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from seqmarl import checks
from seqmarl.sequential.options import TeamReward
from seqmarl.tabular.env_view import (
    EnvFn,
    JointAction,
    StateKey,
    TabularEnv,
    check_gamma,
    check_seed,
    new_view,
)

__all__ = ["DEFAULT_MAX_NODES", "NonDeterministicEnvError", "SearchLimitError", "optimal_value"]

#: the default bound on the states :func:`optimal_value` expands
DEFAULT_MAX_NODES = 100_000

Node = tuple[int, StateKey]  # (real steps played, key of the state reached)


class SearchLimitError(ValueError):
    """The exhaustive search of :func:`optimal_value` met more states than its ``max_nodes``."""


class NonDeterministicEnvError(ValueError):
    """Replaying the same joint actions from ``reset(seed=seed)`` reached different observations."""


@dataclass
class _Frame:
    prefix: tuple[JointAction, ...]
    node: Node
    children: list[tuple[JointAction, float, Node | None]]
    index: int = 0
    best: float = field(default=float("-inf"))


def optimal_value(
    env_fn: EnvFn,
    seed: int = 0,
    gamma: float = 1.0,
    team_reward: TeamReward = "mean",
    max_nodes: int = DEFAULT_MAX_NODES,
) -> float:
    """The exact optimal (discounted) team return of the episode that ``env_fn().reset(seed=seed)`` starts.

    Exhaustive search over the joint actions of the live agents, step after step, until every
    agent has terminated or been truncated (the episode's end counts as terminal: a time limit
    is part of the problem). A state is identified by the number of real steps played, the live
    agents and the bytes of their observations; states met again are not searched twice (so the
    cost is that of the distinct states, not of the action sequences). Each expansion replays
    its action prefix from a fresh ``reset(seed=seed)`` of one env instance, so the search costs
    about ``states x joint actions x depth`` env steps.

    The env must be deterministic given its seed (checked: a replay that reaches other
    observations raises :class:`NonDeterministicEnvError`). For an env with randomness, this is
    the optimum of the seeded episode with that randomness fixed: an upper bound on what a
    policy can expect, and equal to it when the randomness does not depend on the actions (e.g.
    :class:`~seqmarl.envs.MatrixGame`'s task draws). Such envs' own models give the expected
    optimum over their start states: ``MatrixGame.optimal_task_values`` / ``exact_optimum``,
    which the learners of :mod:`seqmarl.tabular.learners` score against where available.

    .. code-block:: python

        optimal_value(lambda: make("matrix-table1"))               # 10.0
        optimal_value(lambda: make("matrix-markov"), seed=3)        # 100.0: ten moves worth 10
        optimal_value(lambda: make("matrix-markov"), gamma=0.9)     # 10 (1 - 0.9**10) / 0.1

    :param env_fn: factory of the PettingZoo env (``ParallelEnv`` or ``AECEnv``); every agent
        needs a ``Discrete`` action space.
    :param seed: the seed of the episode.
    :param gamma: discount factor per real step, in ``(0, 1]``.
    :param team_reward: the team reward of a step: ``"mean"`` (default) or ``"sum"`` over the
        agents of its reward dict, or ``callable(rewards) -> float``. ``"mean"`` is the default of
        :class:`~seqmarl.SequentialOptions` and of ``evaluate_joint``, and the payoff itself in the
        matrix games (every player receives it), so this optimum matches theirs.
    :param max_nodes: the most states to expand before giving up.
    :return: the optimal team return.
    :raises SearchLimitError: (a ``ValueError``) past ``max_nodes`` states.
    :raises NonDeterministicEnvError: (a ``ValueError``) when replays disagree.
    :raises TypeError: for non-Discrete action spaces or a non-callable ``env_fn``.
    """
    seed = check_seed(seed)
    gamma = check_gamma(gamma)
    max_nodes = checks.count("max_nodes", max_nodes)
    return _Search(new_view(env_fn, team_reward), seed, gamma, max_nodes).run()


class _Search:
    def __init__(self, view: TabularEnv, seed: int, gamma: float, max_nodes: int) -> None:
        self.view, self.seed, self.gamma, self.max_nodes = view, seed, gamma, max_nodes
        self.expanded = 0

    def run(self) -> float:
        observations, live = self.view.reset(self.seed)
        root: Node = (0, self.view.key(observations, live))
        values: dict[Node, float] = {}
        stack = [self._frame((), root)]
        while stack:
            frame = stack[-1]
            while frame.index < len(frame.children):
                joint, reward, child = frame.children[frame.index]
                if child is None:
                    frame.best = max(frame.best, reward)
                elif child in values:
                    frame.best = max(frame.best, reward + self.gamma * values[child])
                else:
                    stack.append(self._frame((*frame.prefix, joint), child))
                    break
                frame.index += 1
            else:
                values[frame.node] = frame.best
                stack.pop()
        return float(values[root])

    def _frame(self, prefix: tuple[JointAction, ...], node: Node) -> _Frame:
        self.expanded += 1
        if self.expanded > self.max_nodes:
            raise SearchLimitError(
                f"optimal_value expanded more than max_nodes={self.max_nodes} states of the seeded episode of "
                f"{type(self.view.env).__name__} (the deepest so far after {len(prefix)} real steps): the search "
                "grows like joint actions ** horizon unless observations repeat. Pass a larger max_nodes= (it costs "
                "about states x joint actions x depth env steps), or use a shorter or smaller env."
            )
        live = list(node[1][0])
        children: list[tuple[JointAction, float, Node | None]] = []
        for joint in self.view.joint_actions(live):
            self._replay(prefix, node)
            observations, reward, next_live = self.view.step(live, joint)
            child = (len(prefix) + 1, self.view.key(observations, next_live)) if next_live else None
            children.append((joint, reward, child))
        return _Frame(prefix, node, children)

    def _replay(self, prefix: tuple[JointAction, ...], node: Node) -> None:
        """Bring the env to ``node`` by replaying ``prefix`` from ``reset(seed)``; check it got there."""
        observations, live = self.view.reset(self.seed)
        for joint in prefix:
            observations, _, live = self.view.step(live, joint)
            if not live:
                break
        if not live or self.view.key(observations, live) != node[1]:
            raise NonDeterministicEnvError(
                f"{type(self.view.env).__name__} is not deterministic given its seed: replaying the joint actions "
                f"{list(prefix)} from reset(seed={self.seed}) reached other observations than before. "
                "optimal_value needs reset(seed=...) to fix all of the env's randomness."
            )
