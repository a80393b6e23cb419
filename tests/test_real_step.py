"""The real step between rounds (:mod:`seqmarl.sequential.real_step`): one place for every path."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

from seqmarl import SequentialOptions
from seqmarl.evaluation import play_batch_episodes, play_episodes
from seqmarl.sequential.backends import LocalEnvBatch
from seqmarl.sequential.real_step import RealStepper, ended_by_termination
from seqmarl.sequential.teams import env_action_mask, others_generator, sample_action
from tests.helpers import ToyEnv


def batch_of(*envs) -> LocalEnvBatch:
    return LocalEnvBatch([lambda env=env: env for env in envs])


def test_team_reward_is_over_the_learners_and_the_others_act_on_what_they_saw():
    rewards = {"a0": 1.0, "a1": 10.0, "a2": 100.0}
    env = ToyEnv(
        reward_fn=lambda t, actions: dict(rewards), action_spaces={a: spaces.Discrete(5) for a in ("a0", "a1", "a2")}
    )
    options = SequentialOptions(team_reward="sum", learners=["a0", "a2"], others="random")
    stepper = RealStepper(batch_of(env), options, ["a0", "a2"])
    _, lives = stepper.reset([0], [7])
    assert lives == [["a0", "a2"]]
    steps = stepper.step([0], [{"a0": 1, "a2": 2}])
    assert steps[0].team_reward == 101.0  # a1's reward is not the team's
    # the other agent's action is the seeded stream of the episode's reset seed
    expected = sample_action(spaces.Discrete(5), others_generator(7))
    assert env.received[-1] == {"a0": 1, "a2": 2, "a1": expected}


def test_the_others_honour_their_masks_and_replay_with_the_reset_seed():
    def mask(agent, t):
        return np.array([0, 0, 1, 0, 1], dtype=np.int8)

    actions = {a: spaces.Discrete(5) for a in ("a0", "a1", "a2")}
    options = SequentialOptions(learners=["a0"], others="random")
    played = []
    for _ in range(2):
        env = ToyEnv(action_spaces=dict(actions), mask_fn=mask, episode_length=30)
        stepper = RealStepper(batch_of(env), options, ["a0"])
        stepper.reset([0], [3])
        for _ in range(20):
            stepper.step([0], [{"a0": 0}])
        played.append([(r["a1"], r["a2"]) for r in env.received])
    assert played[0] == played[1]  # one seeding rule: the same reset seed, the same others
    assert {a for pair in played[0] for a in pair} <= {2, 4}  # valid actions only
    assert len(set(played[0])) > 1


def test_ended_copies_and_the_episode_end_rule():
    done = ToyEnv(episode_length=2)
    cut = ToyEnv(episode_length=2, truncate=True)
    stepper = RealStepper(batch_of(done, cut), SequentialOptions(), ["a0", "a1", "a2"])
    stepper.reset([0, 1], [0, 1])
    joint = {"a0": 0, "a1": 0, "a2": 0}
    first = stepper.step([0, 1], [dict(joint), dict(joint)])
    assert [s.ended for s in first] == [False, False] and [s.live for s in first] == [["a0", "a1", "a2"]] * 2
    last = stepper.step([1, 0], [dict(joint), dict(joint)])  # results come in the order of the rows
    assert [s.ended for s in last] == [True, True]
    assert [s.terminated for s in last] == [False, True]  # a time limit is a truncation
    assert stepper.episode_steps == [2, 2] and stepper.real_steps.tolist() == [2, 2]
    stepper.reset([0], [5])
    assert stepper.episode_steps == [0, 2] and stepper.real_steps.tolist() == [2, 2]


def test_a_departed_agent_is_not_live_and_a_partial_termination_is_no_episode_end():
    env = ToyEnv(episode_length=3, departures={"a1": 1})
    stepper = RealStepper(batch_of(env), SequentialOptions(), ["a0", "a1", "a2"])
    stepper.reset([0], [0])
    step = stepper.step([0], [{"a0": 0, "a1": 0, "a2": 0}])[0]
    assert step.live == ["a0", "a2"] and not step.ended and not step.terminated
    assert stepper.lives[0] == ["a0", "a2"]


def test_ended_by_termination():
    assert ended_by_termination(["a0", "a1"], {"a0": True, "a1": True})
    assert not ended_by_termination(["a0", "a1"], {"a0": True, "a1": False})
    assert not ended_by_termination(["a0", "a1"], {"a0": True})  # a missing key: not terminated
    assert ended_by_termination(["a0"], {"a0": True, "a1": False})  # only the agents of the last round count


def test_no_live_agent_after_reset_is_refused():
    env = ToyEnv()
    env.reset = lambda seed=None, options=None: ({}, {})  # agents stays empty
    with pytest.raises(ValueError, match=r"no live agents right after reset\(\) \(env copy 0\)"):
        RealStepper(batch_of(env), SequentialOptions(), ["a0", "a1", "a2"]).reset([0], [0])


def test_non_finite_rewards_are_refused_naming_the_real_step():
    env = ToyEnv(reward_fn=lambda t, actions: {"a0": 0.0, "a1": float("nan") if t == 2 else 0.0, "a2": 0.0})
    stepper = RealStepper(batch_of(env), SequentialOptions(), ["a0", "a1", "a2"])
    stepper.reset([0], [0])
    stepper.step([0], [{"a0": 0, "a1": 0, "a2": 0}])
    with pytest.raises(ValueError, match=r"'a1' received a non-finite reward \(nan\) at real env step 2"):
        stepper.step([0], [{"a0": 0, "a1": 0, "a2": 0}])


def test_one_env_and_a_batch_play_the_same_episodes():
    """Evaluation is one loop: a PettingZoo env is a batch of one, episode k is reset with seed + k."""
    options = SequentialOptions(learners=["a0", "a1"], others="random")

    def rewards(t, actions):
        return {a: float(t * (int(actions[a]) + 1)) for a in actions}

    def act(observations, infos, live):  # depends on the observation, so the seeds matter
        return {a: int(observations[a][0] > 0) + int(observations[a][1] > 0) for a in live}

    def act_batch(results, lives):
        return [act(r.observations, r.infos, live) for r, live in zip(results, lives, strict=True)]

    one = play_episodes(ToyEnv(reward_fn=rewards, episode_length=3), ["a0", "a1"], act, options, 5, seed=10)
    batch = batch_of(*(ToyEnv(reward_fn=rewards, episode_length=3) for _ in range(3)))
    side_by_side = play_batch_episodes(batch, ["a0", "a1"], act_batch, options, 5, seed=10)
    assert one == side_by_side
    assert len(set(one[0])) > 1  # the episodes differ: the comparison is not trivial
    assert one[1] == [3] * 5


def test_the_others_of_an_evaluation_episode_follow_its_reset_seed():
    masks = {a: spaces.Discrete(4) for a in ("a0", "a1", "a2")}
    options = SequentialOptions(learners=["a0"], others="random")
    env = ToyEnv(action_spaces=masks, episode_length=6)
    play_episodes(env, ["a0"], lambda o, i, live: {"a0": 0}, options, 2, seed=20)
    for episode, seed in enumerate((20, 21)):
        rng = others_generator(seed)
        expected = [
            (sample_action(masks["a1"], rng, env_action_mask(None, None)), sample_action(masks["a2"], rng))
            for _ in range(6)
        ]
        got = [(r["a1"], r["a2"]) for r in env.received[6 * episode : 6 * episode + 6]]
        assert got == expected
