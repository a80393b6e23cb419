"""Tests for seqmarl.envs: the matrix games, their exact analysis, presets and the id registry."""

from __future__ import annotations

import itertools
import sys
import warnings
from typing import Any

import numpy as np
import pytest

from seqmarl.envs import (
    CLIMBING,
    HETERO,
    MULTITASK_MATRICES,
    RISKY3,
    TABLE1,
    TABLE3,
    TABLE5,
    MatrixGame,
    make,
    penalty,
    register,
    registered_ids,
)
from seqmarl.envs import registry as registry_module

with warnings.catch_warnings():
    # Importing pettingzoo.test loads PettingZoo's deprecated env-creation shims, which warn.
    warnings.simplefilter("ignore", DeprecationWarning)
    from pettingzoo.test import parallel_api_test, parallel_seed_test

MATRIX_IDS = [
    "matrix-multitask",
    "matrix-table1",
    "matrix-table3",
    "matrix-table5",
    "matrix-climbing",
    "matrix-penalty",
    "matrix-risky3",
    "matrix-hetero",
    "matrix-markov",
]

# A small Markov instance whose best joint action differs per task and whose transitions are
# asymmetric, so a wrong backward induction (or a transposed matrix) gives a different number.
SMALL_PAYOFFS = [np.array([[3.0, -1.0], [0.0, 1.0]]), np.array([[0.0, 2.0], [5.0, -4.0]])]
SMALL_TRANSITIONS = np.array([[0.7, 0.3], [0.2, 0.8]])


def small_markov(**kwargs: Any) -> MatrixGame:
    return MatrixGame(SMALL_PAYOFFS, episode_length=2, task_transitions=SMALL_TRANSITIONS, **kwargs)


def constant_policy(env: MatrixGame, joint: tuple[int, ...]) -> Any:
    return lambda obs: dict(zip(env.possible_agents, joint, strict=True))


def greedy_policy(env: MatrixGame) -> Any:
    """Reads the task off the one-hot observation and plays that task's best joint action."""

    def act(obs: dict[str, np.ndarray]) -> dict[str, int]:
        task = int(np.argmax(obs["player_0"][: env.n_tasks]))
        joint = env.optimal_joint_actions(task)[0]
        return dict(zip(env.possible_agents, joint, strict=True))

    return act


# ---------------------------------------------------------------------------- PettingZoo API
def test_builtin_ids_registered() -> None:
    assert set(MATRIX_IDS) <= set(registered_ids())


@pytest.mark.parametrize("env_id", MATRIX_IDS)
def test_parallel_api(env_id: str) -> None:
    parallel_api_test(make(env_id), num_cycles=50)
    parallel_seed_test(lambda: make(env_id))


def test_parallel_api_custom_markov() -> None:
    parallel_api_test(small_markov(), num_cycles=10)
    parallel_seed_test(small_markov)


def test_spaces() -> None:
    env = make("matrix-hetero")
    assert [env.action_space(a).n for a in env.possible_agents] == [3, 5]
    assert env.action_space("player_0") is env.action_space("player_0")
    assert env.observation_space("player_1").shape == (1,)
    markov = make("matrix-markov")
    assert markov.observation_space("player_0").shape == (11,)  # 10 tasks + time feature
    assert markov.state_space.shape == (11,)
    assert make("matrix-risky3").possible_agents == ["player_0", "player_1", "player_2"]


def test_reset_pins_task_and_reports_it() -> None:
    env = make("matrix-multitask")
    for task in range(10):
        obs, infos = env.reset(options={"task": task})
        for agent in env.possible_agents:
            assert np.array_equal(obs[agent], np.eye(10, dtype=np.float32)[task])
            assert infos[agent] == {"task": task}
        assert np.array_equal(env.state(), obs["player_0"])
    with pytest.raises(ValueError, match=r"options\['task'\] is 10, out of range"):
        env.reset(options={"task": 10})
    with pytest.raises(TypeError, match="options must be a dict"):
        env.reset(options=3)


def test_seeding_reproduces_and_unseeded_reset_continues() -> None:
    def tasks(seed: int) -> list[int]:
        env = make("matrix-multitask")
        first = env.reset(seed=seed)[1]["player_0"]["task"]
        return [first] + [env.reset()[1]["player_0"]["task"] for _ in range(20)]

    assert tasks(3) == tasks(3)
    assert len(set(tasks(3))) > 1  # unseeded resets keep drawing, not restarting the stream


def test_rewards_equal_payoffs() -> None:
    for env_id, table in [
        ("matrix-hetero", HETERO),
        ("matrix-risky3", RISKY3),
        ("matrix-climbing", CLIMBING),
    ]:
        env = make(env_id)
        for joint in itertools.product(*(range(k) for k in table.shape)):
            env.reset(seed=0)
            _, rewards, terms, truncs, infos = env.step(dict(zip(env.possible_agents, joint, strict=True)))
            assert set(rewards.values()) == {table[joint]}
            assert all(terms.values()) and not any(truncs.values())
            assert infos["player_0"] == {"task": 0}
            assert env.agents == []


def test_accepts_numpy_actions() -> None:
    env = make("matrix-table1")
    for action in (np.int64(0), np.array(0), np.array([0])):
        env.reset()
        assert env.step({"player_0": action, "player_1": 0})[1]["player_0"] == 10.0


def test_episode_length_and_termination() -> None:
    env = MatrixGame(TABLE1, episode_length=3)
    obs, _ = env.reset(seed=0)
    assert obs["player_0"][-1] == 0.0
    for t in range(1, 4):
        obs, rewards, terms, truncs, _ = env.step({"player_0": 0, "player_1": 0})
        assert rewards == {"player_0": 10.0, "player_1": 10.0}
        assert np.isclose(obs["player_0"][-1], t / 3)
        assert all(terms.values()) == (t == 3)
        assert not any(truncs.values())
        assert env.agents == ([] if t == 3 else env.possible_agents)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step({"player_0": 0, "player_1": 0})


def test_fixed_task_stays_fixed() -> None:
    env = MatrixGame(MULTITASK_MATRICES, episode_length=5)
    env.reset(seed=1, options={"task": 4})
    for _ in range(5):
        infos = env.step({"player_0": 4, "player_1": 0})[4]
        assert infos["player_0"] == {"task": 4}


def test_render_modes(capsys: pytest.CaptureFixture[str]) -> None:
    env = make("matrix-table1", render_mode="ansi")
    env.reset(seed=0)
    env.step({"player_0": 0, "player_1": 1})
    text = env.render()
    assert isinstance(text, str) and "-20" in text and "last joint action (0, 1)" in text
    human = make("matrix-risky3", render_mode="human")
    human.reset(seed=0)
    assert human.render() is None
    assert "shape (3, 3, 3)" in capsys.readouterr().out
    with pytest.warns(UserWarning, match="render_mode"):
        assert make("matrix-table1").render() is None


# ---------------------------------------------------------------------------- presets
def test_multitask_matrices() -> None:
    assert len(MULTITASK_MATRICES) == 10
    for matrix in MULTITASK_MATRICES:
        assert matrix.shape == (5, 5)
        assert matrix.max() == 10.0
    # Printed that way in the paper's Table 4; kept as printed.
    assert np.array_equal(MULTITASK_MATRICES[9][3], MULTITASK_MATRICES[7][3])
    env = make("matrix-multitask")
    assert env.optimal_task_values().sum() == 100.0
    assert env.optimal_value() == 10.0


def test_small_presets() -> None:
    assert TABLE1.max() == 10 and TABLE3.max() == 10 and TABLE5.max() == 8 and CLIMBING.max() == 11
    assert np.array_equal(penalty(-50), [[-50, 0, 10], [0, 2, 0], [10, 0, -50]])
    assert make("matrix-penalty").payoffs[0, 0, 0] == -100
    assert make("matrix-penalty", k=-25).payoffs[0, 0, 0] == -25
    with pytest.raises(ValueError, match="k <= 0"):
        penalty(5)
    with pytest.raises(ValueError, match="read-only"):
        TABLE1[0, 0] = 0.0


def test_risky3_definition() -> None:
    for joint in itertools.product(range(3), repeat=3):
        zeros = joint.count(0)
        expected = 10 if zeros == 3 else -20 if zeros else 8 if len(set(joint)) == 1 else 0
        assert RISKY3[joint] == expected


def test_hetero_has_risky_optimum() -> None:
    env = make("matrix-hetero")
    assert env.optimal_joint_actions(0) == [(0, 0)]
    # Against a uniformly random partner, action 0 is each player's worst choice.
    assert np.argmin(HETERO.mean(axis=1)) == 0 and np.argmin(HETERO.mean(axis=0)) == 0


# ---------------------------------------------------------------------------- exact analysis
def brute_force_value(policy: dict[tuple[int, int], tuple[int, ...]], start: int, gamma: float) -> float:
    """Enumerates both moves' task paths of the small instance by hand."""
    first = SMALL_PAYOFFS[start][policy[start, 0]]
    second = sum(SMALL_TRANSITIONS[start, m] * SMALL_PAYOFFS[m][policy[m, 1]] for m in range(2))
    return float(first + gamma * second)


@pytest.mark.parametrize("gamma", [1.0, 0.9, 0.0])
def test_value_iteration_matches_brute_force(gamma: float) -> None:
    env = small_markov()
    situations = [(m, t) for m in range(2) for t in range(2)]
    joints = list(itertools.product(range(2), repeat=2))
    best = np.full(2, -np.inf)
    for choice in itertools.product(joints, repeat=len(situations)):  # all 4**4 policies
        policy = dict(zip(situations, choice, strict=True))

        def act(obs: dict[str, np.ndarray], policy: dict[Any, Any] = policy) -> dict[str, int]:
            task, t = int(np.argmax(obs["player_0"][:2])), int(np.rint(obs["player_0"][2] * 2))
            return dict(zip(env.possible_agents, policy[task, t], strict=True))

        values = np.array([brute_force_value(policy, m, gamma) for m in range(2)])
        np.testing.assert_allclose(env.score_deterministic(act, gamma), values)
        best = np.maximum(best, values)
    np.testing.assert_allclose(env.optimal_task_values(gamma), best)
    np.testing.assert_allclose(env.optimal_value(gamma), best.mean())


def test_analysis_matches_simulation() -> None:
    env = small_markov()
    policy = constant_policy(env, (1, 0))
    exact = env.score_deterministic(policy)
    returns = []
    env.reset(seed=0)
    for _ in range(4000):
        obs, _ = env.reset(options={"task": 0})
        total = 0.0
        while env.agents:
            obs, rewards, *_ = env.step(policy(obs))
            total += rewards["player_0"]
        returns.append(total)
    assert abs(np.mean(returns) - exact[0]) < 4 * np.std(returns) / np.sqrt(len(returns))


def test_score_deterministic_hand_computed() -> None:
    env = make("matrix-table1")
    assert env.score_deterministic(constant_policy(env, (1, 1))).tolist() == [5.0]
    repeated = MatrixGame(TABLE1, episode_length=2)
    assert repeated.score_deterministic(constant_policy(repeated, (0, 0)), gamma=0.5).tolist() == [15.0]
    multi = make("matrix-multitask")
    corner = [10, 10, -20, -20, -20, 0.8, -14.4, -1.4, -4.5, -8.4]
    np.testing.assert_allclose(multi.score_deterministic(constant_policy(multi, (0, 0))), corner)
    assert multi.score_deterministic(greedy_policy(multi)).sum() == 100.0
    markov = make("matrix-markov")
    np.testing.assert_allclose(markov.score_deterministic(greedy_policy(markov)), markov.optimal_task_values())


def test_score_stochastic_hand_computed() -> None:
    env = make("matrix-table1")
    uniform = env.score_stochastic(lambda obs: np.full((3, 3), 1 / 9))
    np.testing.assert_allclose(uniform, [TABLE1.mean()])
    mixed = env.score_stochastic(lambda obs: np.outer([0.5, 0.5, 0.0], [1.0, 0.0, 0.0]))
    np.testing.assert_allclose(mixed, [0.5 * 10 + 0.5 * -20])
    markov = small_markov()
    point = np.zeros((2, 2))
    point[1, 0] = 1.0
    np.testing.assert_allclose(
        markov.score_stochastic(lambda obs: point, 0.9),
        markov.score_deterministic(constant_policy(markov, (1, 0)), 0.9),
    )
    with pytest.raises(ValueError, match="sum to 1"):
        env.score_stochastic(lambda obs: np.full((3, 3), 0.1))
    with pytest.raises(ValueError, match=r"shape \(3, 3\)"):
        env.score_stochastic(lambda obs: np.full(9, 1 / 9))


def test_optimal_joint_actions_and_observation_for() -> None:
    env = make("matrix-table3")
    assert env.optimal_joint_actions(0) == [(0, 1), (1, 0)]
    assert env.is_optimal_joint_action(0, (1, 0))
    assert not env.is_optimal_joint_action(0, {"player_0": 1, "player_1": 1})
    markov = make("matrix-markov")
    obs = markov.observation_for(3, t=5)
    assert obs["player_0"][3] == 1.0 and np.isclose(obs["player_1"][-1], 0.5)
    assert obs["player_0"] is not obs["player_1"]
    with pytest.raises(ValueError, match="t is 11, out of range"):
        markov.observation_for(0, t=11)


# ---------------------------------------------------------------------------- bad inputs
@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"payoffs": [[1.0, np.nan], [0.0, 1.0]]}, ValueError, r"non-finite entry at joint action \(0, 1\)"),
        ({"payoffs": 3.0}, ValueError, "one axis per agent"),
        ({"payoffs": []}, ValueError, "payoffs is empty"),
        ({"payoffs": np.zeros((2, 0))}, ValueError, "at least one action"),
        ({"payoffs": [[1, 2], [3]]}, TypeError, "rectangular numeric array"),
        ({"payoffs": [np.zeros((2, 2)), np.zeros((2, 3))]}, ValueError, "of one shape"),
        ({"episode_length": 0}, ValueError, "episode_length must be >= 1"),
        ({"episode_length": 1.5}, TypeError, "episode_length must be an integer"),
        ({"task_transitions": "random"}, ValueError, "use None, 'uniform'"),
        ({"task_transitions": [[0.5, 0.6], [0.5, 0.5]]}, ValueError, "sum to 1"),
        ({"task_transitions": np.eye(3)}, ValueError, r"shape \(2, 2\)"),
        ({"task_probs": [1.5, -0.5]}, ValueError, "non-negative"),
        ({"render_mode": "rgb_array"}, ValueError, "use None, 'ansi' or 'human'"),
    ],
)
def test_bad_construction(kwargs: dict[str, Any], error: type[Exception], match: str) -> None:
    full = {"payoffs": SMALL_PAYOFFS, **kwargs}
    with pytest.raises(error, match=match):
        MatrixGame(**full)


def test_bad_actions_and_gamma() -> None:
    env = make("matrix-hetero")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"No action for \['player_1'\]"):
        env.step({"player_0": 0})
    with pytest.raises(ValueError, match="not live agents"):
        env.step({"player_0": 0, "player_1": 0, "player_2": 0})
    with pytest.raises(ValueError, match=r"action of player_1 is 5, out of range; use an integer in \[0, 5\)"):
        env.step({"player_0": 0, "player_1": 5})
    with pytest.raises(TypeError, match="must be an integer"):
        env.step({"player_0": 0.0, "player_1": 0})
    with pytest.raises(TypeError, match="actions must be a dict"):
        env.step([0, 0])
    with pytest.raises(ValueError, match=r"gamma must be a number in \[0, 1\]"):
        env.optimal_task_values(gamma=1.5)
    with pytest.raises(RuntimeError, match="call reset"):
        MatrixGame(TABLE1).state()


# ---------------------------------------------------------------------------- registry
@pytest.fixture
def scratch_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    # Registrations in one test must not leak into the global registry other tests see.
    monkeypatch.setattr(registry_module, "_REGISTRY", dict(registry_module._REGISTRY))


def test_make_passes_kwargs() -> None:
    env = make("matrix-table5", episode_length=4, render_mode="ansi")
    assert env.episode_length == 4 and env.render_mode == "ansi"
    assert env.metadata["name"] == "matrix-table5"
    markov = make("matrix-markov")
    assert markov.episode_length == 10 and markov.n_tasks == 10
    np.testing.assert_allclose(markov.transition_matrix, np.full((10, 10), 0.1))
    assert make("matrix-markov", episode_length=3).episode_length == 3


@pytest.mark.usefixtures("scratch_registry")
def test_register() -> None:
    register("test-custom", lambda **kw: MatrixGame([[1.0, 0.0], [0.0, 2.0]], **kw))
    assert "test-custom" in registered_ids()
    assert make("test-custom", episode_length=2).optimal_value() == 4.0
    with pytest.raises(ValueError, match="overwrite=True"):
        register("test-custom", MatrixGame)
    register("test-custom", lambda **kw: MatrixGame(TABLE1, **kw), overwrite=True)
    assert make("test-custom").optimal_value() == 10.0
    with pytest.raises(TypeError, match="must be callable"):
        register("test-bad", 3)  # type: ignore[arg-type]


def test_unknown_id_suggests_close_match() -> None:
    with pytest.raises(ValueError, match=r"Did you mean 'matrix-table1'.*Registered ids: .*matrix-climbing"):
        make("matrix-tabel1")


def test_mpe2_env() -> None:
    pytest.importorskip("mpe2")
    env = make("mpe2/simple_spread_v3", N=3)  # mpe2 >= 1.2 names it simple_spread_v4: built with a warning
    assert len(env.possible_agents) == 3
    spread = next(i for i in registered_ids() if i.startswith("mpe2/simple_spread_v"))
    assert make(spread, N=2).possible_agents == ["agent_0", "agent_1"]
    with pytest.raises(ValueError, match=f"Did you mean '{spread}'"):
        make(spread.replace("spread", "sprad"))


def test_missing_mpe2_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "mpe2", None)  # makes `import mpe2` fail as if absent
    with pytest.raises(ImportError, match=r'pip install "seqmarl\[mpe2\]"'):
        make("mpe2/simple_spread_v3")
    assert not any(env_id.startswith("mpe2/") for env_id in registered_ids())


def test_make_takes_the_import_paths_of_the_cli() -> None:
    # as `seqmarl train --env package.module:factory`
    assert make("tests.helpers:ToyEnv", n_agents=2).possible_agents == ["a0", "a1"]
    with pytest.raises(ValueError, match=r"tests\.helpers"):
        make("tests.helpers:NoSuchFactory")
    pytest.importorskip("pettingzoo.classic.tictactoe_v3")
    with pytest.raises(ValueError, match="is a turn-based PettingZoo AEC env"):  # AEC envs go by aec_to_parallel
        make("pettingzoo.classic.tictactoe_v3:env")
