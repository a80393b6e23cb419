"""Individual credit (seqmarl.algos.individual_credit): GAE along each agent's own turns on its own reward."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from sb3_contrib import MaskablePPO
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.env_util import make_vec_env

from seqmarl import SequentialEnv
from seqmarl.algos.individual_credit import IndividualCreditCallback, IndividualCreditRolloutBuffer
from tests.toy_envs import TOYS, ToyEnv

GAMMA, LAMBDA = 0.9, 0.8


def own_reward_env(**kwargs):
    # agent i earns (i + 1) * (its action + 1) * 10^t at real step t = 1, 2, ...: every share is tellable apart
    return ToyEnv(n_agents=2, reward_fn=lambda t, actions: {a: (int(a[1]) + 1) * (int(actions[a]) + 1) * 10.0**t
                                                             for a in actions}, **kwargs)  # fmt: skip


def hand_buffer(episode_starts, dones=False, time_limit_at=None):
    """Two agents taking turns 0, 1, 0, 1 in one env; known values and own rewards."""
    buffer = IndividualCreditRolloutBuffer(4, spaces.Box(-1, 1, (2,)), spaces.Box(-1, 1, (1,)), gamma=GAMMA,
                                           gae_lambda=LAMBDA, n_envs=1)  # fmt: skip
    values = [1.0, 2.0, 3.0, 4.0]
    for t in range(4):
        buffer.add(np.zeros((1, 2), np.float32), np.zeros((1, 1), np.float32), np.array([99.0]),
                   np.array([episode_starts[t]]), th.tensor([[values[t]]]), th.zeros(1))  # fmt: skip
    buffer.agents[:, 0] = [0, 1, 0, 1]
    buffer.own_rewards[:, 0] = [10.0, 20.0, 30.0, 40.0]
    buffer.next_agents[:] = 0
    buffer.round_length = 2
    if time_limit_at is not None:
        buffer.time_limit_ends[time_limit_at, 0] = True
    buffer.compute_returns_and_advantage(th.tensor([[5.0]]), np.array([dones]))
    return buffer


def test_each_agent_is_credited_along_its_own_turns():
    buffer = hand_buffer([False, False, False, False])
    g, gl = GAMMA**2, GAMMA**2 * LAMBDA**2  # one real step = two sub-steps
    # agent 0 acts next (last_values 5, two sub-steps after t=2); agent 1 is bootstrapped on its own value
    a2 = 30 + g * 5.0 - 3.0
    a3 = 40 + g * 4.0 - 4.0
    a0 = 10 + g * 3.0 - 1.0 + gl * a2
    a1 = 20 + g * 4.0 - 2.0 + gl * a3
    np.testing.assert_allclose(buffer.advantages[:, 0], [a0, a1, a2, a3], rtol=1e-6)
    np.testing.assert_allclose(buffer.returns, buffer.advantages + buffer.values)  # not SB3's reward 99


def test_an_episode_start_ends_every_chain():
    buffer = hand_buffer([False, False, True, False], dones=True)
    # t=0, 1: the episode ended before the agents' next turns; t=2, 3: it ended after the rollout
    np.testing.assert_allclose(buffer.advantages[:, 0], [10 - 1.0, 20 - 2.0, 30 - 3.0, 40 - 4.0], rtol=1e-6)


def test_a_time_limit_bootstraps_each_agent_on_its_last_turn():
    buffer = hand_buffer([False, False, True, False], time_limit_at=1)  # the step of sample 1 hit the limit
    g = GAMMA**2
    a2, a3 = 30 + g * 5.0 - 3.0, 40 + g * 4.0 - 4.0  # the next episode, as without a time limit
    # the agents' last turns of the first episode: their own values stand in, the trace stops
    np.testing.assert_allclose(buffer.advantages[:, 0], [10 + g * 1.0 - 1.0, 20 + g * 2.0 - 2.0, a2, a3], rtol=1e-6)


def test_the_callback_marks_time_limits():
    env = SequentialEnv(own_reward_env(episode_length=2, truncate=True))
    model = ppo(env)
    model.learn(8, callback=IndividualCreditCallback())
    # two-agent rounds, two rounds an episode: the episode's last sub-step is every fourth
    np.testing.assert_array_equal(model.rollout_buffer.time_limit_ends[:, 0], [0, 0, 0, 1, 0, 0, 0, 1])
    terminated = ppo(SequentialEnv(own_reward_env(episode_length=2)))
    terminated.learn(8, callback=IndividualCreditCallback())
    assert not terminated.rollout_buffer.time_limit_ends.any()


def ppo(env, buffer_kwargs=None, n_steps=8):
    return PPO("MlpPolicy", env, n_steps=n_steps, batch_size=n_steps, n_epochs=1, gamma=GAMMA, gae_lambda=LAMBDA,
               seed=0, device="cpu", rollout_buffer_class=IndividualCreditRolloutBuffer,
               rollout_buffer_kwargs=buffer_kwargs or {})  # fmt: skip


def test_the_callback_gives_each_sample_its_agents_reward():
    env = make_vec_env(lambda: SequentialEnv(own_reward_env(episode_length=3), order="random", team_reward="sum"),
                       n_envs=2, seed=0)  # fmt: skip
    model = ppo(env)
    model.learn(16, callback=IndividualCreditCallback())
    buffer = model.rollout_buffer
    assert isinstance(buffer, IndividualCreditRolloutBuffer)
    # after training SB3 keeps its training arrays flattened env by env: back to (sub-step, env)
    actions = buffer.actions.reshape(2, -1).T.astype(int)
    for t in range(buffer.buffer_size):
        for e in range(2):
            agent = int(buffer.agents[t, e])
            t_real = t // 2 % 3 + 1  # a round is two sub-steps; episodes are three rounds, from t = 1
            assert buffer.own_rewards[t, e] == (agent + 1) * (actions[t, e] + 1) * 10.0**t_real
    # each round's own rewards add up to the team reward SB3 stored at the round's last sub-step
    np.testing.assert_allclose(buffer.own_rewards.reshape(4, 2, 2).sum(1), buffer.rewards[1::2], rtol=1e-6)
    assert (buffer.agents[0::2] == 1).any() and (buffer.agents[0::2] == 0).any()  # random order


def test_team_credit_is_plain_ppo():
    def trained(buffer_class, **kwargs):
        env = SequentialEnv(own_reward_env())
        model = PPO("MlpPolicy", env, n_steps=8, batch_size=8, n_epochs=2, seed=0, device="cpu",
                    rollout_buffer_class=buffer_class, rollout_buffer_kwargs=kwargs)  # fmt: skip
        model.learn(32, callback=IndividualCreditCallback() if buffer_class is not RolloutBuffer else None)
        return model

    plain, team = trained(RolloutBuffer), trained(IndividualCreditRolloutBuffer, credit="team")
    np.testing.assert_allclose(team.rollout_buffer.advantages, plain.rollout_buffer.advantages)
    for p, q in zip(plain.policy.parameters(), team.policy.parameters(), strict=True):
        assert th.equal(p, q)
    individual = trained(IndividualCreditRolloutBuffer)
    assert not np.allclose(individual.rollout_buffer.advantages, plain.rollout_buffer.advantages)


def test_maskable_ppo_and_dict_observations():
    env = SequentialEnv(TOYS["masks_in_infos"](), observation_mode="dict")
    model = MaskablePPO("MultiInputPolicy", env, n_steps=9, batch_size=9, n_epochs=1, seed=0, device="cpu",
                        rollout_buffer_class=IndividualCreditRolloutBuffer)  # fmt: skip
    model.learn(18, callback=IndividualCreditCallback())
    assert sorted(set(model.rollout_buffer.agents.ravel())) == [0, 1, 2]
    assert np.isfinite(model.rollout_buffer.advantages).all()


def test_rounds_across_rollouts_are_warned_about():
    with pytest.warns(UserWarning, match="multiple of the number of agents"):
        ppo(SequentialEnv(own_reward_env()), n_steps=7).learn(7, callback=IndividualCreditCallback())


def test_errors_say_what_is_missing():
    with pytest.raises(ValueError, match="credit must be"):
        ppo(SequentialEnv(own_reward_env()), {"credit": "selfish"})
    with pytest.raises(RuntimeError, match="IndividualCreditCallback"):
        ppo(SequentialEnv(own_reward_env())).learn(8)
    with pytest.raises(TypeError, match="rollout_buffer_class"):
        PPO("MlpPolicy", SequentialEnv(own_reward_env()), n_steps=8, batch_size=8, device="cpu").learn(
            8, callback=IndividualCreditCallback()
        )
    with pytest.raises(TypeError, match="sequential env"):
        ppo("CartPole-v1").learn(8, callback=IndividualCreditCallback())
