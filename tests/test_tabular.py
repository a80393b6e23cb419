"""seqmarl.tabular: the exact optimum of seeded episodes, and the three tabular learners checked against it."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from seqmarl.envs import CLIMBING, MULTITASK_MATRICES, TABLE1, TABLE5, MatrixGame, make
from seqmarl.tabular import (
    LEARNERS,
    NonDeterministicEnvError,
    SearchLimitError,
    SequentialQTable,
    TabularEnv,
    optimal_value,
    q_learning,
    qldt,
    transformed_q_learning,
)
from tests.helpers import ToyEnv


class ChainEnv(ParallelEnv):
    """Two agents, two states, deterministic: agreeing on 0 pays 1 now, agreeing on 1 moves to a state paying 5.

    In state 0: joint ``(0, 0)`` pays 1 and stays, ``(1, 1)`` pays 0 and moves to state 1, anything
    else pays -1. In state 1: ``(1, 1)`` pays 5, anything else 0. Over 3 steps the optimum is to
    move at once (0 + 5 + 5 = 10), not the myopic 1 + 1 + 1; with ``gamma=0.5`` it is
    ``0 + 2.5 + 1.25 = 3.75``. With ``leave_after=k``, ``a1`` terminates after step ``k`` and
    ``a0`` alone gets 2 for its action 2 (else 0). Actions are ``Discrete(3, start=start)``.
    """

    metadata = {"name": "chain_v0"}

    def __init__(self, horizon: int = 3, start: int = 0, leave_after: int | None = None) -> None:
        self.possible_agents = ["a0", "a1"]
        self.horizon, self.start, self.leave_after = horizon, start, leave_after
        self._action_spaces = {a: spaces.Discrete(3, start=start) for a in self.possible_agents}
        self._observation_space = spaces.Box(0.0, 1.0, (3,), np.float32)
        self.agents: list[str] = []
        self.state, self.t = 0, 0

    def observation_space(self, agent: str) -> spaces.Space:
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Space:
        return self._action_spaces[agent]

    def _observe(self) -> dict[str, np.ndarray]:
        obs = np.zeros(3, np.float32)
        obs[self.state] = 1.0
        obs[2] = self.t / self.horizon
        return {a: obs.copy() for a in self.possible_agents}

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self.state, self.t, self.agents = 0, 0, list(self.possible_agents)
        return self._observe(), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        assert set(actions) == set(self.agents), (actions, self.agents)
        x = tuple(int(actions[a]) - self.start for a in self.agents)
        if len(x) == 1:
            reward = 2.0 if x == (2,) else 0.0
        elif self.state == 0:
            reward = {(0, 0): 1.0, (1, 1): 0.0}.get(x, -1.0)
            self.state = 1 if x == (1, 1) else 0
        else:
            reward = 5.0 if x == (1, 1) else 0.0
        self.t += 1
        done = self.t >= self.horizon
        leaving = {"a1"} if self.leave_after == self.t else set()
        terminations = {a: done or a in leaving for a in self.agents}
        rewards = dict.fromkeys(self.agents, reward)
        self.agents = [a for a in self.agents if not terminations[a]]
        return self._observe(), rewards, terminations, dict.fromkeys(terminations, False), {a: {} for a in rewards}


class LockEnv(ParallelEnv):
    """Two agents must play a secret code of joint actions; they observe the joint actions so far.

    No state repeats, so the search meets every action prefix: ``1 + 9 + ... + 9 ** (horizon - 1)``.
    """

    metadata = {"name": "lock_v0"}

    def __init__(self, horizon: int = 4) -> None:
        self.possible_agents = ["a0", "a1"]
        self.horizon = horizon
        self.code = [(t % 3, (2 * t + 1) % 3) for t in range(horizon)]
        self.agents: list[str] = []
        self.history: list[tuple[int, int]] = []

    def observation_space(self, agent: str) -> spaces.Space:
        return spaces.Box(-1.0, 2.0, (2 * self.horizon,), np.float32)

    def action_space(self, agent: str) -> spaces.Space:
        return spaces.Discrete(3)

    def _observe(self) -> dict[str, np.ndarray]:
        obs = np.full(2 * self.horizon, -1.0, np.float32)
        obs[: 2 * len(self.history)] = np.ravel(self.history)
        return dict.fromkeys(self.possible_agents, obs)

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self.history, self.agents = [], list(self.possible_agents)
        return self._observe(), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        self.history.append((int(actions["a0"]), int(actions["a1"])))
        done = len(self.history) == self.horizon
        reward = float(done and self.history == self.code)
        agents, self.agents = self.agents, [] if done else self.agents
        return (
            self._observe(),
            dict.fromkeys(agents, reward),
            dict.fromkeys(agents, done),
            dict.fromkeys(agents, False),
            {a: {} for a in agents},
        )


class UnseededGame(MatrixGame):
    """The multi-task game, ignoring the seed of reset: not deterministic given its seed."""

    def reset(self, seed: int | None = None, options: dict | None = None) -> Any:
        return super().reset(seed=None, options=options)


# ------------------------------------------------------------------ optimal_value: matrix games


@pytest.mark.parametrize(
    ("env_id", "expected"),
    [
        ("matrix-table1", 10.0),
        ("matrix-table3", 10.0),
        ("matrix-table5", 8.0),
        ("matrix-climbing", 11.0),
        ("matrix-penalty", 10.0),
        ("matrix-risky3", 10.0),
        ("matrix-hetero", 10.0),
        ("matrix-multitask", 10.0),
    ],
)
def test_optimal_value_of_the_papers_matrix_games(env_id: str, expected: float) -> None:
    assert optimal_value(lambda: make(env_id)) == expected
    assert make(env_id).optimal_value() == expected  # the game's own model agrees


def test_optimal_value_is_the_seeded_tasks_optimum() -> None:
    def game() -> MatrixGame:
        return MatrixGame([TABLE1, TABLE5, CLIMBING, -np.asarray(TABLE1)])  # maxima 10, 8, 11, 20

    values = game().optimal_task_values()
    tasks = set()
    for seed in range(12):
        _, infos = game().reset(seed=seed)
        task = infos["player_0"]["task"]
        tasks.add(task)
        assert optimal_value(game, seed=seed) == values[task]
    assert len(tasks) > 2  # the seeds met several tasks


@pytest.mark.parametrize("gamma", [1.0, 0.9])
def test_optimal_value_of_a_markov_game_follows_the_seeded_task_draws(gamma: float) -> None:
    def game() -> MatrixGame:
        return MatrixGame([TABLE1, TABLE5, CLIMBING], episode_length=4, task_transitions="uniform")

    for seed in range(4):
        env = game()
        env.reset(seed=seed)
        played = []
        while env.agents:  # the draws ignore the actions: any actions show the seeded tasks
            played.append(env.task)
            env.step({"player_0": 0, "player_1": 0})
        expected = sum(gamma**t * float(env.payoffs[m].max()) for t, m in enumerate(played))
        assert optimal_value(game, seed=seed, gamma=gamma) == pytest.approx(expected)


def test_optimal_value_of_the_papers_markov_game() -> None:
    assert optimal_value(lambda: make("matrix-markov"), seed=3) == pytest.approx(100.0)
    assert optimal_value(lambda: make("matrix-markov"), gamma=0.9) == pytest.approx(10 * (1 - 0.9**10) / 0.1)


def test_team_reward_rules() -> None:
    assert optimal_value(lambda: make("matrix-table1"), team_reward="sum") == 20.0  # both players get 10
    assert optimal_value(lambda: make("matrix-risky3"), team_reward="sum") == 30.0
    assert optimal_value(lambda: make("matrix-table1"), team_reward=lambda r: min(r.values())) == 10.0
    with pytest.raises(ValueError, match="team_reward"):
        optimal_value(lambda: make("matrix-table1"), team_reward="max")  # type: ignore[arg-type]


def test_aec_envs_are_accepted() -> None:
    assert optimal_value(lambda: parallel_to_aec(make("matrix-table1"))) == 10.0


# ------------------------------------------------------------------ optimal_value: multi-step envs


@pytest.mark.parametrize(
    ("kwargs", "gamma", "expected"),
    [
        ({}, 1.0, 10.0),
        ({}, 0.5, 3.75),
        ({"horizon": 1}, 1.0, 1.0),
        ({"horizon": 20}, 1.0, 95.0),
        ({"start": 3}, 1.0, 10.0),
        ({"leave_after": 1}, 1.0, 5.0),
    ],
)
def test_optimal_value_plans_past_the_myopic_trap(kwargs: dict[str, Any], gamma: float, expected: float) -> None:
    assert optimal_value(lambda: ChainEnv(**kwargs), gamma=gamma) == pytest.approx(expected)


def test_optimal_value_searches_every_action_sequence_when_no_state_repeats() -> None:
    assert optimal_value(LockEnv) == 1.0  # found the code among 9 ** 4 sequences


def test_optimal_value_with_seeded_observations() -> None:
    # ToyEnv's observations are seeded samples, the same whatever the actions: each depth is one state.
    def env() -> ToyEnv:
        return ToyEnv(n_agents=2, episode_length=2, reward_fn=lambda t, a: {k: float(t * v) for k, v in a.items()})

    assert optimal_value(env, seed=5) == (1 * 2 + 2 * 2)  # both play 2 each step; the mean of equal rewards


def test_search_past_max_nodes_raises_naming_the_limit() -> None:
    with pytest.raises(SearchLimitError, match=r"max_nodes=2\b.*larger max_nodes"):
        optimal_value(ChainEnv, max_nodes=2)
    with pytest.raises(ValueError, match="max_nodes=100"):  # 1 + 9 + 81 + 729 states
        optimal_value(LockEnv, max_nodes=100)
    assert optimal_value(ChainEnv, max_nodes=5) == 10.0  # 1 + 2 + 2 states: exactly enough


def test_search_refuses_an_env_that_ignores_its_seed() -> None:
    with pytest.raises(NonDeterministicEnvError, match="not deterministic given its seed"):
        optimal_value(lambda: UnseededGame(MULTITASK_MATRICES))


def test_bad_inputs_are_refused_with_what_to_do() -> None:
    box = {a: spaces.Box(-1.0, 1.0, (1,), np.float32) for a in ("a0", "a1")}
    with pytest.raises(TypeError, match=r"Discrete action spaces.*'a0'"):
        optimal_value(lambda: ToyEnv(n_agents=2, action_spaces=box))
    with pytest.raises(TypeError, match="Discrete action spaces"):
        qldt(lambda: ToyEnv(n_agents=2, action_spaces=box))
    with pytest.raises(TypeError, match="factory"):
        optimal_value(make("matrix-table1"))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="gamma"):
        optimal_value(ChainEnv, gamma=0.0)
    with pytest.raises(TypeError, match="seed"):
        optimal_value(ChainEnv, seed=None)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="budget"):
        q_learning(ChainEnv, budget=0)
    with pytest.raises(ValueError, match="epsilon"):
        q_learning(ChainEnv, epsilon=1.5)
    with pytest.raises(ValueError, match="learning_rate"):
        qldt(ChainEnv, learning_rate=0.0)
    with pytest.raises(TypeError, match="evaluation='episodes'"):
        qldt(ChainEnv, evaluation="exact")
    with pytest.raises(ValueError, match="exploration"):
        transformed_q_learning(ChainEnv, exploration="agent")  # type: ignore[arg-type]


# ------------------------------------------------------------------ learners, against optimal_value

FAST = {"epsilon": 1.0, "learning_rate": 0.5, "stop_at_optimum": True}


@pytest.mark.parametrize("learner", sorted(LEARNERS))
@pytest.mark.parametrize(
    ("env_fn", "budget"),
    [
        (lambda: make("matrix-table3"), 1000),
        (lambda: make("matrix-hetero"), 3000),
        (ChainEnv, 3000),
        (lambda: ChainEnv(start=3, leave_after=1), 3000),
        (lambda: ChainEnv(horizon=6), 8000),
    ],
    ids=["table3", "hetero", "chain", "chain-departure", "chain-6"],
)
def test_every_learner_reaches_the_optimum_on_small_games(learner: str, env_fn: Any, budget: int) -> None:
    for seed in range(5):
        result = LEARNERS[learner](env_fn, seed=seed, budget=budget, eval_every=50, **FAST)
        assert result.reached_optimum, (seed, result.evaluations[-3:])
        assert result.learner == learner and result.score == pytest.approx(result.optimum)
        assert result.steps == result.samples_to_optimal <= budget


def test_the_episodes_evaluation_compares_with_optimal_value() -> None:
    result = q_learning(ChainEnv, budget=3000, eval_every=100, **FAST)
    assert result.evaluation == "episodes" and result.optimum == optimal_value(ChainEnv) == 10.0
    exact = q_learning(lambda: make("matrix-multitask"), budget=100, eval_every=50, epsilon=1.0)
    assert exact.evaluation == "exact" and exact.optimum == 100.0  # the sum over the 10 start tasks


@pytest.mark.parametrize("learner", sorted(LEARNERS))
def test_every_learner_solves_the_multitask_game(learner: str) -> None:
    def env() -> MatrixGame:
        return make("matrix-multitask")

    for seed in range(3):
        result = LEARNERS[learner](
            env, seed=seed, budget=15_000, eval_every=250, epsilon=1.0, learning_rate=0.5, stop_at_optimum=True
        )
        assert result.score == result.optimum == 100.0, (seed, result.evaluations[-3:])
        assert env().exact_score(result.policy) == 100.0  # the policy is a plain act_fn


def test_qldt_keeps_every_intermediate_entry_at_its_successors_discounted_max() -> None:
    """Proposition A.2's "max heap": Q((s, a_1..a_{k-1}), a_k) = gamma^(1/n) max Q((s, a_1..a_k), .)."""
    for learner, exact in ((qldt, True), (transformed_q_learning, False)):
        table = learner(ChainEnv, budget=300, gamma=0.5, epsilon=1.0, learning_rate=0.3).policy.table
        assert isinstance(table, SequentialQTable)
        gaps = [
            abs(row[action] - table.gamma_sub * max(table.table[(key, (*prefix, action))]))
            for (key, prefix), row in table.table.items()
            if len(prefix) < len(key[0]) - 1
            for action in range(3)
            if (key, (*prefix, action)) in table.table
        ]
        assert gaps and (max(gaps) < 1e-12) == exact


@pytest.mark.parametrize("epsilon", [1.0, 0.3])
@pytest.mark.parametrize(("env_id", "budget", "every"), [("matrix-multitask", 1500, 100), ("matrix-markov", 2500, 250)])
def test_qldt_learns_exactly_like_joint_q_learning(env_id: str, budget: int, every: int, epsilon: float) -> None:
    """Proposition A.2, to the bit: QLDT takes joint Q-learning's actions and has its greedy policy.

    Naive Q-learning on the transformed MDP averages its intermediate backups instead, and its
    greedy policy differs along the way (with ``epsilon=1`` it even sees the same samples).
    """
    evaluations = {
        name: [
            learner(
                lambda: make(env_id), seed=seed, budget=budget, epsilon=epsilon, learning_rate=0.5, eval_every=every
            ).evaluations
            for seed in range(2)
        ]
        for name, learner in LEARNERS.items()
    }
    assert evaluations["qldt"] == evaluations["joint"]
    assert evaluations["transformed"] != evaluations["joint"]


def test_learned_values_carry_the_transformed_discount() -> None:
    # Theorem A.1: the transformed MDP's value is gamma^((n-1)/n) times the joint one (here 3.75).
    joint = q_learning(ChainEnv, budget=3000, gamma=0.5, epsilon=1.0, learning_rate=1.0).policy.table
    sequential = qldt(ChainEnv, budget=3000, gamma=0.5, epsilon=1.0, learning_rate=1.0).policy.table
    root = TabularEnv.key(ChainEnv().reset()[0], ["a0", "a1"])
    assert max(joint.table[root]) == pytest.approx(3.75)
    assert max(sequential.table[(root, ())]) == pytest.approx(0.5**0.5 * 3.75)


def test_results_are_reproducible_and_json_ready() -> None:
    first = transformed_q_learning(lambda: make("matrix-table1"), seed=3, budget=400, eval_every=100)
    again = transformed_q_learning(lambda: make("matrix-table1"), seed=3, budget=400, eval_every=100)
    assert first == again and [s for s, _ in first.evaluations] == [100, 200, 300, 400]
    data = json.loads(json.dumps(first.to_dict()))
    assert data["learner"] == "transformed" and data["budget"] == 400 and "policy" not in data
    assert math.isfinite(data["score"]) and data["steps"] == 400


def test_sub_step_exploration_learns_too() -> None:
    result = qldt(ChainEnv, budget=3000, eval_every=50, exploration="sub_step", **FAST)
    assert result.reached_optimum


def test_the_learners_share_one_signature_and_name_themselves_in_errors():
    import inspect

    from seqmarl.tabular import q_learning, qldt, transformed_q_learning

    signatures = [inspect.signature(fn) for fn in (q_learning, transformed_q_learning, qldt)]
    assert signatures[0] == signatures[1] == signatures[2]
    assert list(signatures[0].parameters)[:3] == ["env_fn", "seed", "budget"]
    with pytest.raises(TypeError, match=r"qldt\(\) got an unexpected keyword argument 'foo'"):
        qldt(lambda: None, foo=1)
    with pytest.raises(ValueError, match="exploration must be 'round' for q_learning"):
        q_learning(lambda: make("matrix-table1"), budget=2, exploration="sub_step")
