"""The round engine (:mod:`seqmarl.sequential.engine`): rounds of sub-steps around the real env steps.

The rules exist once, in :class:`~seqmarl.sequential.engine.RoundEngine`; the tests over
:class:`~seqmarl.SequentialEnv` check them on one copy, the direct ones on a
:class:`~seqmarl.sequential.backends.LocalEnvBatch` of several.
"""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils import seeding

from seqmarl import EpisodeOverError, SequentialEnv, SequentialOptions, SequentialVecEnv
from seqmarl.sequential.backends import LocalEnvBatch
from seqmarl.sequential.engine import RoundEngine, final_observation, probe_state_space
from tests.helpers import ToyEnv


class RecordingBatch(LocalEnvBatch):
    """A local batch that keeps the results of its latest real step (:attr:`last`, by copy)."""

    def step(self, indices, joint_actions, with_state):
        results = super().step(indices, joint_actions, with_state)
        self.last = dict(zip(indices, results, strict=True))
        return results


class StateOnlyToy(ToyEnv):
    """A toy env with ``state()`` but no ``state_space`` (as MaMuJoCo): the engine probes it."""

    def __init__(self, **kwargs) -> None:
        super().__init__(with_state=True, **kwargs)
        del self.state_space

    def state(self) -> np.ndarray:
        return np.array([self.t, -self.t], dtype=np.float32)


TEAM_REWARDS = {"a0": 1.0, "a1": 2.0, "a2": 6.0}


def two_copies(**options) -> tuple[RoundEngine, RecordingBatch]:
    """Copy 0 ends by termination, copy 1 by a time limit (a1 terminated at the same step); both
    after 2 real steps of 3 agents."""
    batch = RecordingBatch(
        [
            lambda: ToyEnv(episode_length=2),
            lambda: ToyEnv(episode_length=2, truncate=True, departures={"a1": 2}, reward_fn=lambda t, a: TEAM_REWARDS),
        ]
    )
    engine = RoundEngine(batch, SequentialOptions(**options))
    return engine, batch


# ---------------------------------------------------------------------- over SequentialEnv (one copy)
def test_round_has_one_sub_step_per_agent_and_steps_the_env_once():
    par_env = ToyEnv(n_agents=3, episode_length=2)
    env = SequentialEnv(par_env)
    _, info = env.reset(seed=0)
    assert info["acting_agent"] == "a0"
    acting = []
    for action in [0, 1, 2]:
        assert par_env.received == []
        acting.append(env.acting_agent)
        _, reward, terminated, truncated, info = env.step(action)
    assert acting == ["a0", "a1", "a2"]
    # only the last sub-step stepped the PettingZoo env, with the joint action in full
    assert par_env.received == [{"a0": 0, "a1": 1, "a2": 2}]
    assert info["round_end"] and info["joint_action"] == {"a0": 0, "a1": 1, "a2": 2}
    assert reward == 1.0 and not terminated and not truncated
    assert env.real_steps == 1


def test_intermediate_rewards_are_zero_and_last_is_team_mean():
    reward_fn = lambda t, actions: {"a0": 1.0, "a1": 2.0, "a2": 6.0}  # noqa: E731
    env = SequentialEnv(ToyEnv(reward_fn=reward_fn))
    env.reset(seed=0)
    rewards = [env.step(0)[1] for _ in range(3)]
    assert rewards == [0.0, 0.0, 3.0]


@pytest.mark.parametrize("team_reward, expected", [("sum", 9.0), (lambda r: max(r.values()), 6.0)])
def test_team_reward_options(team_reward, expected):
    reward_fn = lambda t, actions: {"a0": 1.0, "a1": 2.0, "a2": 6.0}  # noqa: E731
    env = SequentialEnv(ToyEnv(reward_fn=reward_fn), team_reward=team_reward)
    env.reset(seed=0)
    assert [env.step(0)[1] for _ in range(3)][-1] == expected


def test_departed_agents_are_skipped():
    par_env = ToyEnv(n_agents=3, departures={"a1": 1}, episode_length=3)
    env = SequentialEnv(par_env)
    env.reset(seed=0)
    for _ in range(3):
        env.step(0)
    # a1 left after the first real step: rounds now have two sub-steps and never ask a1
    seen = []
    for _ in range(2):
        seen.append(env.acting_agent)
        obs, *_ = env.step(1)
    assert seen == ["a0", "a2"]
    assert par_env.received[1] == {"a0": 1, "a2": 1}
    assert env.encoder.split(obs)["slots"][1, 0] == 0  # the departed agent's slot stays empty


@pytest.mark.parametrize("truncate", [False, True])
def test_episode_end_terminated_or_truncated(truncate):
    env = SequentialEnv(ToyEnv(n_agents=2, episode_length=2, truncate=truncate))
    env.reset(seed=0)
    flags = [env.step(0)[2:4] for _ in range(4)]
    assert flags[:3] == [(False, False)] * 3
    assert flags[3] == (not truncate, truncate)
    with pytest.raises(EpisodeOverError, match=r"call env\.reset"):
        env.step(0)
    with pytest.raises(ValueError):  # also a ValueError, as the wrapper's other input errors
        env.step(0)


def test_infos_carry_acting_agent_and_pettingzoo_infos():
    env = SequentialEnv(ToyEnv(n_agents=2, reward_fn=lambda t, a: {"a0": 1.0, "a1": 3.0}))
    _, info = env.reset(seed=0)
    assert info["pettingzoo_infos"]["a0"] == {"t": 0}
    _, _, _, _, info = env.step(0)
    assert info == {"acting_agent": "a1"}
    _, _, _, _, info = env.step(0)
    assert info["acting_agent"] == "a0"
    assert info["pettingzoo_infos"]["a1"] == {"t": 1}
    assert info["agent_rewards"] == {"a0": 1.0, "a1": 3.0}


# ---------------------------------------------------------------------- over SequentialVecEnv (n copies)
def test_envs_with_different_round_lengths_stay_correct():
    # copy 0 loses an agent at real step 1, copy 1 never: rounds of length 2 and 3 side by side
    fns = [lambda: ToyEnv(departures={"a1": 1}, episode_length=6), lambda: ToyEnv(episode_length=6)]
    vec_env = SequentialVecEnv(fns)
    vec_env.seed(0)
    vec_env.reset()
    acting = []
    for _ in range(9):
        acting.append(vec_env.get_attr("acting_agent"))
        vec_env.step(np.zeros(2, dtype=np.int64))
    column0 = [a[0] for a in acting]
    column1 = [a[1] for a in acting]
    assert column0 == ["a0", "a1", "a2", "a0", "a2", "a0", "a2", "a0", "a2"]
    assert column1 == ["a0", "a1", "a2"] * 3
    assert vec_env.get_attr("real_steps") == [4, 3]


# ---------------------------------------------------------------------- RoundEngine over a LocalEnvBatch
def test_a_round_gives_zero_until_its_last_sub_step_which_steps_the_envs_with_the_team_reward():
    engine, batch = two_copies()
    infos = engine.reset([0, 1], [0, 1], [None, None])
    assert [info["acting_agent"] for info in infos] == ["a0", "a0"]
    assert infos[1]["pettingzoo_infos"] == {"a0": {"t": 0}, "a1": {"t": 0}, "a2": {"t": 0}}
    for action, next_agent in ((0, "a1"), (1, "a2")):
        outcome = engine.step(np.array([action, action]))
        assert outcome.rewards.tolist() == [0.0, 0.0]
        assert outcome.infos == [{"acting_agent": next_agent}] * 2
        assert (outcome.ended, outcome.terminated, outcome.final_observations) == ([], {}, {})
        assert engine.real_steps.tolist() == [0, 0] and all(env.received == [] for env in batch.envs)
    outcome = engine.step(np.array([2, 0]))
    assert outcome.rewards.dtype == np.float64
    assert outcome.rewards.tolist() == [1.0, 3.0]  # the mean of each copy's rewards of the real step
    assert [env.received for env in batch.envs] == [[{"a0": 0, "a1": 1, "a2": 2}], [{"a0": 0, "a1": 1, "a2": 0}]]
    assert engine.real_steps.tolist() == [1, 1]
    assert outcome.ended == [] and outcome.terminated == {} and outcome.final_observations == {}
    assert outcome.infos[1] == {
        "round_end": True,
        "joint_action": {"a0": 0, "a1": 1, "a2": 0},
        "agent_rewards": TEAM_REWARDS,
        "agent_terminations": {"a0": False, "a1": False, "a2": False},
        "pettingzoo_infos": {"a0": {"t": 1}, "a1": {"t": 1}, "a2": {"t": 1}},
        "acting_agent": "a0",  # the first of the next round
    }


def test_the_episode_ends_terminated_only_if_every_agent_of_the_last_round_was_terminated():
    engine, batch = two_copies()
    engine.reset([0, 1], [0, 1], [None, None])
    for _ in range(5):
        outcome = engine.step(np.zeros(2, dtype=np.int64))
        assert outcome.ended == []
    outcome = engine.step(np.zeros(2, dtype=np.int64))
    assert outcome.ended == [0, 1] and outcome.terminated == {0: True, 1: False}  # a0, a2 of copy 1: time limit
    assert outcome.rewards.tolist() == [2.0, 3.0] and engine.real_steps.tolist() == [2, 2]
    assert [info["acting_agent"] for info in outcome.infos] == [None, None]
    assert outcome.infos[0]["agent_terminations"] == {"a0": True, "a1": True, "a2": True}
    assert outcome.infos[1]["agent_terminations"] == {"a0": False, "a1": True, "a2": False}
    for i in (0, 1):  # after the last round: its first agent to act, no action chosen yet
        parts = engine.encoder.split(outcome.final_observations[i])
        np.testing.assert_array_equal(parts["agent_id"], [1, 0, 0])
        np.testing.assert_array_equal(parts["slots"], 0)
        np.testing.assert_array_equal(parts["observation"], batch.last[i].observations["a0"])
        assert engine.encoder.observation_space.contains(outcome.final_observations[i])


def test_a_departure_is_a_termination_in_the_round_end_info_and_the_episode_end_rule():
    engine, _ = two_copies()
    engine.batch.envs[0].departures = {"a1": 1}
    engine.reset([0, 1], [0, 1], [None, None])
    for _ in range(2):
        engine.step(np.zeros(2, dtype=np.int64))
    outcome = engine.step(np.zeros(2, dtype=np.int64))
    assert outcome.infos[0]["agent_terminations"] == {"a0": False, "a1": True, "a2": False}
    assert outcome.infos[0]["acting_agent"] == "a0" and outcome.ended == []
    outcome = engine.step(np.zeros(2, dtype=np.int64))  # copy 0's round is a0, a2 now; copy 1's goes on
    assert outcome.infos == [{"acting_agent": "a2"}, {"acting_agent": "a1"}]
    outcome = engine.step(np.zeros(2, dtype=np.int64))
    assert outcome.ended == [0] and outcome.terminated == {0: True} and list(outcome.final_observations) == [0]
    assert outcome.rewards[0] == 2.0 and outcome.infos[1] == {"acting_agent": "a2"}
    assert engine.real_steps.tolist() == [2, 1]


def test_the_final_observation_of_an_agent_the_env_omitted_is_zero_clipped_into_its_bounds():
    toy = ToyEnv(n_agents=2, observation_spaces={a: spaces.Box(0.5, 1.0, (2,), np.float32) for a in ("a0", "a1")})
    encoder = RoundEngine(LocalEnvBatch([lambda: toy]), SequentialOptions()).encoder
    parts = encoder.split(final_observation(encoder, "a1", {}))
    np.testing.assert_array_equal(parts["observation"], [0.5, 0.5])
    np.testing.assert_array_equal(parts["agent_id"], [0, 1])
    np.testing.assert_array_equal(parts["slots"], 0)
    given = np.array([0.75, 1.0], dtype=np.float32)
    np.testing.assert_array_equal(encoder.split(final_observation(encoder, "a0", {"a0": given}))["observation"], given)


def test_the_state_space_is_probed_from_a_first_state_when_the_env_declares_none():
    assert probe_state_space(LocalEnvBatch([ToyEnv])) is None  # no state() at all
    probed = probe_state_space(LocalEnvBatch([StateOnlyToy]))
    assert probed == spaces.Box(-np.inf, np.inf, (2,), np.float32)
    engine = RoundEngine(LocalEnvBatch([lambda: StateOnlyToy(n_agents=2)]), SequentialOptions(include_state=True))
    engine.reset([0], [0], [None])
    np.testing.assert_array_equal(engine.encoder.split(engine.observe()[0])["state"], [0.0, 0.0])
    engine.step(np.array([0]))
    outcome = engine.step(np.array([0]))
    assert outcome.infos[0]["round_end"]
    np.testing.assert_array_equal(engine.encoder.split(engine.observe()[0])["state"], [1.0, -1.0])


def test_a_seeded_reset_seeds_the_acting_orders_as_gymnasium_seeds_np_random():
    """The engine owns each copy's order generator: a seeded reset seeds it with seeding.np_random(seed)."""
    agents = ["a0", "a1", "a2", "a3"]
    engine = RoundEngine(LocalEnvBatch([lambda: ToyEnv(n_agents=4)] * 2), SequentialOptions(order="random"))
    engine.reset([0, 1], [5, 6], [None, None])
    first = [seeding.np_random(seed)[0].permutation(4)[0] for seed in (5, 6)]
    assert engine.acting_agents() == [agents[i] for i in first]
    # an unseeded reset goes on with the copy's stream
    rng = seeding.np_random(5)[0]
    rng.permutation(4)
    engine.reset([0], [None], [None])
    assert engine.acting_agents([0]) == [agents[rng.permutation(4)[0]]]


def test_the_env_np_random_is_its_order_generator():
    agents = ["a0", "a1", "a2", "a3"]
    env = SequentialEnv(ToyEnv(n_agents=4), order="random")
    env.reset(seed=3)
    assert env.acting_agent == agents[seeding.np_random(3)[0].permutation(4)[0]]
    env.np_random = np.random.default_rng(0)  # a generator given to the env draws its next orders
    env.reset()
    assert env.acting_agent == agents[np.random.default_rng(0).permutation(4)[0]]
    assert env.np_random is env.np_random  # one generator, not a fresh one per access
