"""Individual credit (seqmarl.algos.individual_credit): GAE along each agent's own turns on its own reward."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from sb3_contrib import MaskablePPO
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

from seqmarl import SequentialEnv, make_sequential_vec_env
from seqmarl.algos.individual_credit import IndividualCreditCallback, IndividualCreditRolloutBuffer
from tests.helpers import TOYS, ToyEnv

GAMMA, LAMBDA = 0.9, 0.8


def own_reward_env(**kwargs):
    # agent i earns (i + 1) * (its action + 1) * 10^t at real step t = 1, 2, ...: every share is tellable apart
    return ToyEnv(
        n_agents=2,
        reward_fn=lambda t, actions: {a: (int(a[1]) + 1) * (int(actions[a]) + 1) * 10.0**t for a in actions},
        **kwargs,
    )


def hand_buffer(episode_starts, dones=False, terminated=()):
    """Two agents taking turns 0, 1, 0, 1 in one env (rounds 0, 0, 1, 1); known values and own rewards."""
    buffer = IndividualCreditRolloutBuffer(
        4, spaces.Box(-1, 1, (2,)), spaces.Box(-1, 1, (1,)), gamma=GAMMA, gae_lambda=LAMBDA, n_envs=1
    )
    buffer.round_length = 2
    buffer.reset()  # SB3 resets the buffer at every rollout's start: the round length stays
    values = [1.0, 2.0, 3.0, 4.0]
    for t in range(4):
        buffer.add(
            np.zeros((1, 2), np.float32),
            np.zeros((1, 1), np.float32),
            np.array([99.0]),
            np.array([episode_starts[t]]),
            th.tensor([[values[t]]]),
            th.zeros(1),
        )
    buffer.agents[:, 0] = [0, 1, 0, 1]
    buffer.rounds[:, 0] = [0, 0, 1, 1]
    buffer.own_rewards[:, 0] = [10.0, 20.0, 30.0, 40.0]
    buffer.next_agents[:], buffer.next_rounds[:] = 0, 2
    buffer.terminated[list(terminated), 0] = True
    buffer.compute_returns_and_advantage(th.tensor([[5.0]]), np.array([dones]))
    return buffer


def test_each_agent_is_credited_along_its_own_turns():
    buffer = hand_buffer([False, False, False, False])
    g, gl = GAMMA**2, GAMMA**2 * LAMBDA**2  # one real step = two sub-steps
    # agent 0 acts next (last_values 5, one real step after t=2); agent 1 is bootstrapped on its own value
    a2 = 30 + g * 5.0 - 3.0
    a3 = 40 + g * 4.0 - 4.0
    a0 = 10 + g * 3.0 - 1.0 + gl * a2
    a1 = 20 + g * 4.0 - 2.0 + gl * a3
    np.testing.assert_allclose(buffer.advantages[:, 0], [a0, a1, a2, a3], rtol=1e-6)
    np.testing.assert_allclose(buffer.returns, buffer.advantages + buffer.values)  # not SB3's reward 99


def test_terminations_end_every_chain():
    buffer = hand_buffer([False, False, True, False], dones=True, terminated=[0, 1, 2, 3])
    # t=0, 1: the episode ended (terminated) before the agents' next turns; t=2, 3: it ended after the rollout
    np.testing.assert_allclose(buffer.advantages[:, 0], [10 - 1.0, 20 - 2.0, 30 - 3.0, 40 - 4.0], rtol=1e-6)


def test_a_time_limit_bootstraps_each_agent_on_its_last_turn():
    buffer = hand_buffer([False, False, True, False])  # the episode ended at sample 1's step, nobody terminated
    g = GAMMA**2
    a2, a3 = 30 + g * 5.0 - 3.0, 40 + g * 4.0 - 4.0  # the next episode, as without a time limit
    # the agents' last turns of the first episode: their own values stand in, the trace stops
    np.testing.assert_allclose(buffer.advantages[:, 0], [10 + g * 1.0 - 1.0, 20 + g * 2.0 - 2.0, a2, a3], rtol=1e-6)


def test_the_callback_marks_terminations_and_counts_rounds():
    # a1 terminates at real step 1; a0 ends the episode at real step 2, terminated or truncated
    for truncate, a0_ends in ((False, 1), (True, 0)):
        model = ppo(SequentialEnv(own_reward_env(episode_length=2, departures={"a1": 1}, truncate=truncate)), n_steps=6)
        model.learn(6, callback=IndividualCreditCallback())
        buffer = model.rollout_buffer
        np.testing.assert_array_equal(buffer.agents[:, 0], [0, 1, 0] * 2)
        np.testing.assert_array_equal(buffer.terminated[:, 0], [0, 1, a0_ends] * 2)
        np.testing.assert_array_equal(buffer.rounds[:, 0], [0, 0, 1, 2, 2, 3])
        assert buffer.next_rounds[0] == 4 and buffer.round_length == 2


def test_with_teams_a_round_is_the_learners_turns():
    env = SequentialEnv(ToyEnv(n_agents=3, episode_length=2), learners=["a0", "a2"])
    model = ppo(env)
    model.learn(16, callback=IndividualCreditCallback())  # two rollouts: the buffer was reset in between
    assert model.rollout_buffer.round_length == 2


def ppo(env, buffer_kwargs=None, n_steps=8, seed=0):
    return PPO(
        "MlpPolicy",
        env,
        n_steps=n_steps,
        batch_size=n_steps,
        n_epochs=1,
        gamma=GAMMA,
        gae_lambda=LAMBDA,
        seed=seed,
        device="cpu",
        rollout_buffer_class=IndividualCreditRolloutBuffer,
        rollout_buffer_kwargs=buffer_kwargs or {},
    )


def test_the_callback_gives_each_sample_its_agents_reward():
    env = make_vec_env(
        lambda: SequentialEnv(own_reward_env(episode_length=3), order="random", team_reward="sum"), n_envs=2, seed=0
    )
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
        model = PPO(
            "MlpPolicy",
            env,
            n_steps=8,
            batch_size=8,
            n_epochs=2,
            seed=0,
            device="cpu",
            rollout_buffer_class=buffer_class,
            rollout_buffer_kwargs=kwargs,
        )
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
    model = MaskablePPO(
        "MultiInputPolicy",
        env,
        n_steps=9,
        batch_size=9,
        n_epochs=1,
        seed=0,
        device="cpu",
        rollout_buffer_class=IndividualCreditRolloutBuffer,
    )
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


# ---------------------------------------------------------------- through model.learn, against hand computations
def small_reward(agent, action, t):
    """Agent ``a{i}``'s own reward for ``action`` at real step ``t`` (1, 2, ... in each episode): order 1."""
    return (int(agent[1]) + 1) * (int(action) + 1) / 10 + t


def credit_env(n_agents=2, **kwargs):
    return ToyEnv(
        n_agents=n_agents, reward_fn=lambda t, actions: {a: small_reward(a, actions[a], t) for a in actions}, **kwargs
    )


class SecondRollout(BaseCallback):
    """Copies the buffer at the second rollout's end (after SB3's compute_returns_and_advantage) and
    records who acted at each of its samples, asking the env, independently of IndividualCreditCallback."""

    def _on_training_start(self):
        self.rollouts, self.captured = 0, None

    def _on_rollout_start(self):
        self.rollouts += 1
        self.acting, self.next = [], self.training_env.get_attr("acting_agent")

    def _on_step(self):
        self.acting.append(self.next)
        self.next = self.training_env.get_attr("acting_agent")
        return True

    def _on_rollout_end(self):
        if self.rollouts != 2:
            return
        buffer = self.model.rollout_buffer
        self.captured = {
            "advantages": buffer.advantages.copy(),
            "values": buffer.values.copy(),
            "actions": buffer.actions.reshape(buffer.buffer_size, buffer.n_envs).astype(int),
            "episode_starts": buffer.episode_starts.copy(),
            "last_values": self.locals["values"].numpy().ravel(),
            "acting": np.array(self.acting),
            "next_acting": list(self.next),
        }


def second_rollout(env, n_steps, n_envs=1, seed=0):
    model = ppo(env, n_steps=n_steps, seed=seed)
    with th.no_grad():  # values of about 5 next to rewards of about 1: the bootstraps weigh in the advantages
        model.policy.value_net.bias.fill_(5.0)
    capture = SecondRollout()
    model.learn(2 * n_steps * n_envs, callback=[IndividualCreditCallback(), capture])
    assert capture.captured is not None
    return capture.captured


def test_learn_bootstraps_time_limits_and_next_rollout_turns_by_one_real_step():
    # two agents in a fixed order, episodes of three rounds cut by a time limit; rollouts of four rounds
    c = second_rollout(SequentialEnv(credit_env(episode_length=3, truncate=True)), n_steps=8)
    V, L, act = c["values"][:, 0], c["last_values"][0], c["actions"][:, 0]
    # sub-step s = 8 + t of the agents' lives: agent s % 2, real step s // 2 % 3 + 1 of its episode
    R = [small_reward(f"a{s % 2}", act[s - 8], s // 2 % 3 + 1) for s in range(8, 16)]
    g, gl = GAMMA**2, (GAMMA * LAMBDA) ** 2  # one real step = two sub-steps
    A = [0.0] * 8
    A[2], A[3] = R[2] + g * V[2] - V[2], R[3] + g * V[3] - V[3]  # the time limit: own value, one real step
    A[0], A[1] = R[0] + g * V[2] - V[0] + gl * A[2], R[1] + g * V[3] - V[1] + gl * A[3]
    A[6] = R[6] + g * L - V[6]  # a0 acts at the observation after the rollout
    A[7] = R[7] + g * V[7] - V[7]  # a1's next turn is in the next rollout: own value, one real step
    A[4], A[5] = R[4] + g * V[6] - V[4] + gl * A[6], R[5] + g * V[7] - V[5] + gl * A[7]
    assert list(c["acting"][:, 0]) == ["a0", "a1"] * 4 and c["next_acting"] == ["a0"]
    np.testing.assert_allclose(c["advantages"][:, 0], A, rtol=1e-5, atol=1e-5)


def test_learn_with_a_random_order_discounts_one_real_step_between_turns():
    # three agents in a random order, episodes of four rounds cut by a time limit, rollouts of three rounds
    # in two copies: the second rollout holds rounds 3 (the first episode's last), 4 and 5 (the next's first two)
    env = make_sequential_vec_env(
        lambda: credit_env(3, episode_length=4, truncate=True), n_envs=2, options={"order": "random"}
    )
    c = second_rollout(env, n_steps=9, n_envs=2, seed=3)  # PPO's seed seeds the copies' orders
    g, gl = GAMMA**3, (GAMMA * LAMBDA) ** 3  # one real step = three sub-steps
    gaps = set()
    for e in range(2):
        V, L, act, acting = c["values"][:, e], c["last_values"][e], c["actions"][:, e], c["acting"][:, e]
        R = [small_reward(acting[t], act[t], (3 + t // 3) % 4 + 1) for t in range(9)]
        A = [0.0] * 9
        for t in range(9):  # round 3: the time limit; bootstraps on the agent's own value
            if t // 3 != 1:
                A[t] = R[t] + g * (L if t // 3 == 2 and acting[t] == c["next_acting"][e] else V[t]) - V[t]
        for t in range(3, 6):  # round 4: the agent's next turn is in round 5, one real step later
            following = 6 + list(acting[6:]).index(acting[t])
            A[t] = R[t] + g * V[following] - V[t] + gl * A[following]
            gaps.add(following - t)
        np.testing.assert_allclose(c["advantages"][:, e], A, rtol=1e-5, atol=1e-5)
    assert gaps - {3}, "the random orders should put some turns of an agent other than n sub-steps apart"


def test_learn_ends_the_chain_of_an_agent_that_terminates():
    # a1 terminates at real step 1, a0 plays on alone until the time limit at real step 4: episodes of
    # five sub-steps a0, a1, a0, a0, a0; the second rollout of nine: sub-steps 4 | 0 1 2 3 4 | 0 1 2
    c = second_rollout(SequentialEnv(credit_env(departures={"a1": 1}, episode_length=4, truncate=True)), n_steps=9)
    V, L, act = c["values"][:, 0], c["last_values"][0], c["actions"][:, 0]
    j = [(9 + t) % 5 for t in range(9)]  # sub-step of its episode
    agents = ["a1" if k == 1 else "a0" for k in j]
    R = [small_reward(agents[t], act[t], max(j[t], 1)) for t in range(9)]
    assert list(c["acting"][:, 0]) == agents and c["next_acting"] == ["a0"]
    g, gl = GAMMA**2, (GAMMA * LAMBDA) ** 2  # one real step's discount (n = 2), also where a0 acts alone

    def link(t, u):  # t's agent acts next at u, one real step later
        return R[t] + g * V[u] - V[t] + gl * A[u]

    A = [0.0] * 9
    A[0] = R[0] + g * V[0] - V[0]  # the time limit: own value
    A[8] = R[8] + g * L - V[8]  # a0 acts at the observation after the rollout
    A[6] = link(6, 8)
    A[7] = R[7] - V[7]  # a1 left: no bootstrap, though its episode outlives the rollout
    A[5] = R[5] + g * V[5] - V[5]  # the time limit
    A[4] = link(4, 5)
    A[3] = link(3, 4)
    A[1] = link(1, 3)
    A[2] = R[2] - V[2]  # a1 left: no bootstrap, though its episode ends later by a time limit
    np.testing.assert_allclose(c["advantages"][:, 0], A, rtol=1e-5, atol=1e-5)
