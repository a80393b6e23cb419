"""Tabular Q-learning on the joint MDP, on the transformed MDP, and QLDT (the paper's Algorithm 2).

The three learners share one interface and one training loop, so a benchmark compares their
updates and nothing else: the same env, seed, budget (real env steps), epsilon-greedy exploration,
learning rate and discount. Every ``eval_every`` real steps the greedy policy is scored against
the optimum, and the result says after how many real steps it first reached it.

.. code-block:: python

    from seqmarl.envs import make
    result = qldt(lambda: make("matrix-multitask"), budget=20_000, epsilon=1.0, learning_rate=0.5,
                  stop_at_optimum=True)
    result.samples_to_optimal, result.score, result.optimum      # (2100, 100.0, 100.0)
"""

from __future__ import annotations

import inspect
import math
import random
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Concatenate, Literal, ParamSpec, Protocol

from seqmarl import checks
from seqmarl.evaluation import MAX_EPISODE_STEPS, EpisodeLimitError, ExactlyScorable
from seqmarl.sequential.options import TeamReward
from seqmarl.tabular.env_view import (
    EnvFn,
    JointAction,
    StateKey,
    TabularEnv,
    check_gamma,
    check_probability,
    check_seed,
    finite,
    new_view,
)
from seqmarl.tabular.optimum import DEFAULT_MAX_NODES, optimal_value
from seqmarl.tabular.q_tables import Exploration, JointQTable, SequentialQTable

__all__ = [
    "LEARNERS",
    "Evaluation",
    "GreedyPolicy",
    "LearningResult",
    "q_learning",
    "qldt",
    "transformed_q_learning",
]

Evaluation = Literal["auto", "exact", "episodes"]
_P = ParamSpec("_P")


class _Table(Protocol):
    @property
    def size(self) -> int: ...

    def begin_round(self, key: StateKey, rng: random.Random) -> JointAction: ...
    def end_round(self, reward: float, next_key: StateKey | None) -> None: ...
    def greedy(self, key: StateKey) -> JointAction: ...


class GreedyPolicy:
    """The learned greedy joint policy: ``policy(observations) -> {agent: action}``.

    .. code-block:: python

        policy = q_learning(lambda: make("matrix-table1"), budget=2000).policy
        make("matrix-table1").exact_score(policy)       # 10.0 once learned

    The agents that act are those with an observation (in ``possible_agents`` order), unless
    ``agents`` names them; a state never visited in training gets a fixed arbitrary action.
    """

    def __init__(self, view: TabularEnv, table: _Table) -> None:
        self._view, self._table = view, table

    @property
    def table(self) -> Any:
        """The learned Q-table (:class:`~seqmarl.tabular.JointQTable` or :class:`~seqmarl.tabular.SequentialQTable`)."""
        return self._table

    def __call__(self, observations: Mapping[str, Any], agents: Sequence[str] | None = None) -> dict[str, int]:
        live = [a for a in self._view.possible_agents if a in (observations if agents is None else set(agents))]
        joint = self._table.greedy(self._view.key(observations, live))
        return dict(zip(live, joint, strict=True))


@dataclass(frozen=True)
class LearningResult:
    """What a tabular learner did: the greedy policy's score and when it first reached the optimum.

    .. code-block:: python

        result = q_learning(lambda: make("matrix-table1"), budget=2000)
        result.reached_optimum, result.samples_to_optimal       # (True, 100)
        json.dumps(result.to_dict())                            # without the policy

    :param learner: ``"joint"``, ``"transformed"`` or ``"qldt"``.
    :param seed: the training seed.
    :param budget: the budget, in real env steps.
    :param steps: real env steps taken (fewer than ``budget`` with ``stop_at_optimum``).
    :param episodes: episodes completed.
    :param score: the greedy policy's score at the last evaluation.
    :param optimum: the best score (the same units as ``score``).
    :param samples_to_optimal: real env steps at the first evaluation that scored the optimum
        (``None``: never within the budget).
    :param evaluations: ``(real steps, score)`` of every evaluation.
    :param evaluation: ``"exact"`` (the env's ``exact_score``) or ``"episodes"`` (seeded episodes
        against :func:`~seqmarl.tabular.optimal_value`).
    :param table_size: Q entries created.
    :param policy: the greedy policy learned.
    """

    learner: str
    seed: int
    budget: int
    steps: int
    episodes: int
    score: float
    optimum: float
    samples_to_optimal: int | None
    evaluations: tuple[tuple[int, float], ...]
    evaluation: str
    table_size: int
    policy: GreedyPolicy = field(repr=False, compare=False)

    @property
    def reached_optimum(self) -> bool:
        """Whether some evaluation scored the optimum."""
        return self.samples_to_optimal is not None

    def to_dict(self) -> dict[str, Any]:
        """The result as JSON-ready values (without the policy)."""
        data = asdict(self)
        del data["policy"]
        data["evaluations"] = [list(pair) for pair in self.evaluations]
        return data


class _Evaluator:
    """Scores a greedy policy: exactly when the env can (``exact_score``), else on seeded episodes."""

    def __init__(
        self,
        env_fn: EnvFn,
        evaluation: Evaluation,
        eval_seeds: Sequence[int],
        gamma: float,
        team_reward: TeamReward,
        max_nodes: int,
        optimum: float | None,
    ) -> None:
        env = env_fn()
        if evaluation not in ("auto", "exact", "episodes"):
            raise ValueError(f"evaluation must be 'auto', 'exact' or 'episodes', got {evaluation!r}.")
        scorable = isinstance(env, ExactlyScorable)
        if evaluation == "exact" and not scorable:
            raise TypeError(
                f"evaluation='exact' needs an env with exact_score() and exact_optimum() (ExactlyScorable), but "
                f"{type(env).__name__} has none; use evaluation='episodes' (seeded episodes against optimal_value)."
            )
        self.kind = "exact" if scorable and evaluation != "episodes" else "episodes"
        self.env = env
        self.view = TabularEnv(env, team_reward)
        self.gamma, self.seeds = gamma, list(eval_seeds)
        if optimum is not None:
            self.optimum = finite("optimum", optimum)
        elif self.kind == "exact":
            self.optimum = float(env.exact_optimum())
        else:
            values = [optimal_value(env_fn, s, gamma, team_reward, max_nodes) for s in self.seeds]
            self.optimum = sum(values) / len(values)

    def score(self, policy: GreedyPolicy) -> float:
        if self.kind == "exact":
            return float(self.env.exact_score(policy))
        return sum(self._episode(policy, s) for s in self.seeds) / len(self.seeds)

    def is_optimal(self, score: float) -> bool:
        return score >= self.optimum or math.isclose(score, self.optimum, rel_tol=1e-9, abs_tol=1e-6)

    def _episode(self, policy: GreedyPolicy, seed: int) -> float:
        observations, live = self.view.reset(seed)
        total, discount, step = 0.0, 1.0, 0
        while live:
            step += 1
            if step > MAX_EPISODE_STEPS:
                raise EpisodeLimitError(
                    f"A greedy evaluation episode did not end after {MAX_EPISODE_STEPS} real steps: "
                    "the tabular learners need episodes that end (give the env a time limit)."
                )
            actions = policy(observations, live)
            observations, reward, live = self.view.step(list(actions), tuple(actions.values()))
            total += discount * reward
            discount *= self.gamma
        return total


_TableFactory = Callable[[TabularEnv, float, float, float, float, Exploration], _Table]
"""``make_table(view, epsilon, learning_rate, gamma, q_init, exploration)``: one learner's Q-table."""


def _train(
    learner: str,
    make_table: _TableFactory,
    /,
    env_fn: EnvFn,
    seed: int = 0,
    budget: int = 10_000,
    epsilon: float = 0.1,
    learning_rate: float = 0.1,
    gamma: float = 1.0,
    team_reward: TeamReward = "mean",
    q_init: float = 0.0,
    eval_every: int = 100,
    eval_seeds: Sequence[int] | None = None,
    evaluation: Evaluation = "auto",
    stop_at_optimum: bool = False,
    optimum: float | None = None,
    max_nodes: int = DEFAULT_MAX_NODES,
    exploration: Exploration = "round",
) -> LearningResult:
    # The one signature of the three learners (see _learner): its parameters after the first two.
    seed = check_seed(seed)
    budget = checks.count("budget", budget)
    eval_every = checks.count("eval_every", eval_every)
    epsilon = check_probability("epsilon", epsilon)
    learning_rate = check_probability("learning_rate", learning_rate, low_open=True)
    gamma = check_gamma(gamma)
    q_init = finite("q_init", q_init)
    seeds = [seed] if eval_seeds is None else [check_seed(s) for s in eval_seeds]
    if not seeds:
        raise ValueError("eval_seeds must name at least one seed (None: the training seed).")

    view = new_view(env_fn, team_reward)
    evaluator = _Evaluator(env_fn, evaluation, seeds, gamma, team_reward, max_nodes, optimum)
    table = make_table(view, epsilon, learning_rate, gamma, q_init, exploration)
    policy = GreedyPolicy(view, table)
    rng = random.Random(seed)
    history: list[tuple[int, float]] = []
    first: int | None = None
    steps = episodes = 0
    observations, live = view.reset(seed)
    key = view.key(observations, live)
    while steps < budget:
        joint = table.begin_round(key, rng)
        observations, reward, live = view.step(key[0], joint)
        next_key = view.key(observations, live) if live else None
        table.end_round(reward, next_key)
        steps += 1
        if next_key is None:
            episodes += 1
            observations, live = view.reset(None)  # the env's generator goes on: a new episode
            next_key = view.key(observations, live)
        key = next_key
        if steps % eval_every == 0 or steps == budget:
            score = evaluator.score(policy)
            history.append((steps, score))
            if first is None and evaluator.is_optimal(score):
                first = steps
                if stop_at_optimum:
                    break
    return LearningResult(
        learner,
        seed,
        budget,
        steps,
        episodes,
        history[-1][1],
        evaluator.optimum,
        first,
        tuple(history),
        evaluator.kind,
        table.size,
        policy,
    )


_COMMON_PARAMS = """
    :param env_fn: factory of the PettingZoo env (every agent with a ``Discrete`` action space); it
        is called once for training and once for evaluation.
    :param seed: seeds the first training episode (``reset(seed=seed)``; later episodes continue the
        env's generator) and the exploration.
    :param budget: real env steps to train for.
    :param epsilon: epsilon of epsilon-greedy exploration, in ``[0, 1]``.
    :param learning_rate: the step size alpha, in ``(0, 1]``.
    :param gamma: discount per real step, in ``(0, 1]``; the episode's end is terminal (no
        bootstrap), so a time limit is part of the problem, as in :func:`optimal_value`.
    :param team_reward: ``"mean"`` (default, as :class:`~seqmarl.SequentialOptions`) or ``"sum"`` of a
        step's rewards, or ``callable(rewards) -> float``.
    :param q_init: initial value of every Q entry.
    :param eval_every: score the greedy policy every this many real steps (and at the end).
    :param eval_seeds: the seeds of the evaluation episodes with ``evaluation="episodes"``
        (default: the training seed); their mean return is compared with the mean
        :func:`optimal_value`.
    :param evaluation: ``"exact"``: the env's ``exact_score`` against its ``exact_optimum`` (every
        start task of a :class:`~seqmarl.envs.MatrixGame`, undiscounted: the paper's measure);
        ``"episodes"``: seeded greedy episodes; ``"auto"`` (default): exact when the env can.
    :param stop_at_optimum: stop at the first evaluation that scores the optimum.
    :param optimum: the best score, when known (skips computing it).
    :param max_nodes: ``max_nodes`` of :func:`optimal_value`, for the ``"episodes"`` optimum.
    :return: a :class:`LearningResult`.
    :raises TypeError: for non-Discrete action spaces, or wrongly typed arguments.
    :raises ValueError: for out-of-range arguments.
"""


def _learner(
    train: Callable[Concatenate[str, _TableFactory, _P], LearningResult],
    name: str,
    learner: str,
    make_table: _TableFactory,
    doc: str,
) -> Callable[_P, LearningResult]:
    """The public learner ``name(env_fn, seed=0, ...)``: ``train`` (:func:`_train`) with its learner and Q-table.

    One function trains, so the three learners take the same arguments with the same defaults;
    each is a plain function with its own name, docstring and signature: ``help``, Sphinx and
    ``inspect.signature`` read ``train``'s parameters after the first two, type checkers the same
    through the ``ParamSpec``.
    """

    signature = inspect.signature(train)
    public = signature.replace(parameters=list(signature.parameters.values())[2:])

    def run(*args: _P.args, **kwargs: _P.kwargs) -> LearningResult:
        try:  # a wrong argument is named with the function the user called
            public.bind(*args, **kwargs)
        except TypeError as exc:
            raise TypeError(f"{name}() {exc}") from None
        return train(learner, make_table, *args, **kwargs)

    run.__name__ = run.__qualname__ = name
    run.__doc__ = doc
    vars(run).update(
        __signature__=public,
        __wrapped__=train,  # its source: Sphinx shows the defaults as written (DEFAULT_MAX_NODES)
    )
    return run


def _joint_table(
    view: TabularEnv, epsilon: float, learning_rate: float, gamma: float, q_init: float, exploration: Exploration
) -> _Table:
    if exploration != "round":
        raise ValueError(
            f"exploration must be 'round' for q_learning (the joint MDP has no sub-steps), got {exploration!r}."
        )
    return JointQTable(view, epsilon, learning_rate, gamma, q_init)


def _sequential_table(deterministic_backup: bool) -> _TableFactory:
    def make_table(
        view: TabularEnv, epsilon: float, learning_rate: float, gamma: float, q_init: float, exploration: Exploration
    ) -> _Table:
        return SequentialQTable(view, epsilon, learning_rate, gamma, q_init, deterministic_backup, exploration)

    return make_table


_EXPLORATION_PARAM = """    :param exploration: ``"round"`` (default): with probability ``epsilon`` a whole round is
        random, the joint learner's epsilon-greedy, so the learners differ only in their updates;
        ``"sub_step"``: each agent's sub-step explores on its own (single-agent epsilon-greedy on
        the transformed MDP).
"""

q_learning = _learner(
    _train,
    "q_learning",
    "joint",
    _joint_table,
    """Q-learning on the joint MDP: one Q entry per (observations, joint action), epsilon-greedy over joint actions.

    The joint action space is the product of the live agents' actions, so the table grows like
    ``|A|^n``; this is the baseline the transformed learners are compared with.
"""
    + _COMMON_PARAMS
    + """    :param exploration: ``"round"`` (default, the only one here): with probability ``epsilon`` the
        joint action is random; taken so that the three learners take the same arguments.
""",
)
transformed_q_learning = _learner(
    _train,
    "transformed_q_learning",
    "transformed",
    _sequential_table(deterministic_backup=False),
    """Q-learning on the sequentially transformed MDP: the agents act one after another.

    The state of sub-step ``k`` is ``(observations, k, actions of agents 0..k-1)``; the
    intermediate sub-steps give reward 0 and lead deterministically to the next agent's
    sub-state, the last one plays the real step, and every sub-step is discounted by
    ``gamma ** (1 / n)``. Every sub-step is an ordinary Q-learning update, so a reward takes
    ``n`` times as many averaged backups to reach the first agent: the longer horizon the paper's
    Appendix A.4 warns about.
"""
    + _COMMON_PARAMS
    + _EXPLORATION_PARAM,
)
qldt = _learner(
    _train,
    "qldt",
    "qldt",
    _sequential_table(deterministic_backup=True),
    """QLDT (the paper's Algorithm 2) on the transformed MDP: deterministic transitions are backed up directly.

    As :func:`transformed_q_learning`, except that an intermediate sub-step's transition is known
    to be deterministic (the oracle ``D`` of Algorithm 2): its entry is set to
    ``gamma ** (1 / n) * max Q(successor, .)`` instead of being averaged, and after the real step's
    update the round's entries are set again from the last agent back to the first (the stack).
    Hence ``Q((s, a_1..a_{k-1}), a_k) = gamma ** (1/n) max Q((s, a_1..a_k), .)`` always holds, and
    QLDT learns like joint Q-learning (Proposition A.2: the same sample complexity). Here exactly
    so: with ``exploration="round"`` and one seed it takes the same joint actions and has the same
    greedy policy as :func:`q_learning` at every step (both break ties agent by agent; with
    ``gamma < 1``, up to the rounding of ``gamma ** (1 / n)``), as the tests check.
"""
    + _COMMON_PARAMS
    + _EXPLORATION_PARAM,
)

#: the learners by the names :attr:`LearningResult.learner` gives them
LEARNERS: dict[str, Callable[..., LearningResult]] = {
    "joint": q_learning,
    "transformed": transformed_q_learning,
    "qldt": qldt,
}
