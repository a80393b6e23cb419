import numpy as np
import pytest
from gymnasium import spaces
from sb3_contrib import MaskablePPO
from stable_baselines3 import DQN, PPO

from seqmarl import JointPolicy, SequentialEnv, evaluate_joint
from tests.toy_envs import ToyEnv


def hetero_toy(**kwargs):
    return ToyEnv(n_agents=2, action_spaces={"a0": spaces.Discrete(2), "a1": spaces.Discrete(3)}, **kwargs)


@pytest.mark.parametrize("order", ["fixed", "random"])
def test_joint_policy_acts_exactly_as_the_wrapper(order):
    """Round by round, the joint policy picks what the model picked inside the wrapper."""
    model = PPO("MlpPolicy", SequentialEnv(ToyEnv(), order=order), seed=0, device="cpu")
    raw = ToyEnv(episode_length=6)
    wrapped = SequentialEnv(ToyEnv(episode_length=6), order=order)
    obs, _ = wrapped.reset(seed=3)
    raw_obs, raw_infos = raw.reset(seed=3)
    policy = JointPolicy(model, SequentialEnv(ToyEnv(episode_length=6)), seed=None)
    for _ in range(6):
        order_this_round = []
        while True:
            order_this_round.append(wrapped.acting_agent)
            action, _ = model.predict(obs, deterministic=True)
            obs, _, _terminated, _truncated, info = wrapped.step(action)
            if info.get("round_end"):
                break
        expected = info["joint_action"]
        rounds = policy.new_rounds([raw_obs], [raw_infos], orders=[order_this_round])
        while not rounds.complete.all():
            rounds.act(model.predict(rounds.observe(), deterministic=True)[0])
        assert rounds.joint_actions()[0] == expected
        raw_obs, _, _, _, raw_infos = raw.step(expected)


def test_predict_returns_actions_for_live_agents():
    model = PPO("MlpPolicy", SequentialEnv(ToyEnv()), seed=0, device="cpu")
    policy = JointPolicy(model, ToyEnv())  # a PettingZoo env is wrapped with default options
    observations, infos = ToyEnv().reset(seed=0)
    del observations["a1"]
    actions = policy.predict(observations, infos=infos)
    assert sorted(actions) == ["a0", "a2"]
    assert all(ToyEnv().action_space(a).contains(actions[a]) for a in actions)


def test_evaluate_joint_sums_team_rewards_per_episode():
    model = PPO("MlpPolicy", SequentialEnv(ToyEnv()), seed=0, device="cpu")
    mean, std = evaluate_joint(model, ToyEnv(episode_length=4), n_eval_episodes=3, seed=0)
    assert (mean, std) == (10.0, 0.0)  # rewards 1 + 2 + 3 + 4, whatever the actions
    returns, lengths = evaluate_joint(
        model,
        ToyEnv(episode_length=3, departures={"a2": 1}, truncate=True),
        n_eval_episodes=2,
        return_episode_rewards=True,
    )
    assert returns == [6.0, 6.0] and lengths == [3, 3]


def test_evaluate_joint_uses_the_sequential_env_options():
    model = PPO("MlpPolicy", SequentialEnv(ToyEnv(), team_reward="sum"), seed=0, device="cpu")
    mean, _ = evaluate_joint(model, SequentialEnv(ToyEnv(episode_length=2), team_reward="sum"), n_eval_episodes=1)
    assert mean == 3 * (1.0 + 2.0)


def test_joint_action_probabilities_match_sampling():
    model = PPO("MlpPolicy", SequentialEnv(hetero_toy()), seed=1, device="cpu")
    policy = JointPolicy(model, hetero_toy(), seed=0)
    observations, infos = hetero_toy().reset(seed=0)
    probs = policy.joint_action_probabilities(observations, infos)
    assert probs.shape == (2, 3)
    assert probs.sum() == pytest.approx(1.0)
    counts = np.zeros((2, 3))
    n = 3000
    for _ in range(n):
        actions = policy.predict(observations, deterministic=False, infos=infos)
        counts[actions["a0"], actions["a1"]] += 1
    np.testing.assert_allclose(counts / n, probs, atol=0.04)


def test_joint_action_probabilities_with_masks_and_greedy_models():
    masked = MaskablePPO("MlpPolicy", SequentialEnv(hetero_toy()), seed=0, device="cpu")
    policy = JointPolicy(masked, hetero_toy())
    observations, infos = hetero_toy().reset(seed=0)
    probs = policy.joint_action_probabilities(observations, infos)
    assert probs.shape == (2, 3) and probs.sum() == pytest.approx(1.0)
    greedy = DQN("MlpPolicy", SequentialEnv(hetero_toy()), seed=0, device="cpu")
    probs = JointPolicy(greedy, hetero_toy()).joint_action_probabilities(observations, infos)
    assert sorted(probs.ravel().tolist())[-1] == 1.0 and probs.sum() == 1.0


def test_mismatched_model_is_refused():
    model = PPO("MlpPolicy", SequentialEnv(ToyEnv(n_agents=2)), device="cpu")
    with pytest.raises(ValueError, match="do not match this SequentialEnv"):
        JointPolicy(model, ToyEnv(n_agents=3))
    with pytest.raises(ValueError, match="do not match"):
        JointPolicy(model, ToyEnv(n_agents=2), share_actions=False)
    with pytest.raises(TypeError, match="Stable-Baselines3 algorithm"):
        JointPolicy(object(), ToyEnv(n_agents=2))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="already built SequentialEnv"):
        JointPolicy(model, SequentialEnv(ToyEnv(n_agents=2)), order="random")


def test_evaluate_in_wrong_env_is_refused():
    model = PPO("MlpPolicy", SequentialEnv(ToyEnv(n_agents=2)), device="cpu")
    policy = JointPolicy(model, ToyEnv(n_agents=2))
    other = ToyEnv(n_agents=2)
    other.possible_agents = ["x", "y"]
    with pytest.raises(ValueError, match="differ from the policy's"):
        evaluate_joint(policy, other)
    with pytest.raises(ValueError, match="n_eval_episodes"):
        evaluate_joint(policy, ToyEnv(n_agents=2), n_eval_episodes=0)


def test_state_must_be_given_when_observed():
    model = PPO("MlpPolicy", SequentialEnv(ToyEnv(with_state=True), include_state=True), device="cpu")
    policy = JointPolicy(model, ToyEnv(with_state=True), include_state=True)
    env = ToyEnv(with_state=True)
    observations, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match=r"pass state=env\.state"):
        policy.predict(observations)
    assert sorted(policy.predict(observations, state=env.state())) == ["a0", "a1", "a2"]
    mean, _ = evaluate_joint(policy, ToyEnv(with_state=True, episode_length=2), n_eval_episodes=1)
    assert mean == 3.0


@pytest.mark.parametrize("order", ["fixed", "random"])
def test_predict_batch_is_predict_row_by_row(order):
    """One model query per sub-step for all rows gives each row what predict gives it alone."""
    model = PPO("MlpPolicy", SequentialEnv(ToyEnv(departures={"a2": 2})), seed=0, device="cpu")
    envs = [ToyEnv(departures={"a2": 1 + i % 2}) for i in range(4)]
    steps = [env.reset(seed=i) for i, env in enumerate(envs)]
    for _ in range(3):  # a2 departs after 1 or 2 steps: rows of different round lengths
        observations = [obs for obs, _ in steps]
        infos = [info for _, info in steps]
        live = [list(env.agents) for env in envs]
        batched = JointPolicy(model, ToyEnv(), order=order, seed=7).predict_batch(
            observations, infos=infos, agents=live
        )
        single = JointPolicy(model, ToyEnv(), order=order, seed=7)
        expected = [single.predict(o, infos=i, agents=a) for o, i, a in zip(observations, infos, live, strict=True)]
        assert batched == expected
        steps = [env.step(actions)[0::4] for env, actions in zip(envs, batched, strict=True)]


def test_predict_batch_checks_its_lengths():
    model = PPO("MlpPolicy", SequentialEnv(ToyEnv()), seed=0, device="cpu")
    observations, infos = ToyEnv().reset(seed=0)
    with pytest.raises(ValueError, match="infos has 1 entries for 2 observation dicts"):
        JointPolicy(model, ToyEnv()).predict_batch([observations, observations], infos=[infos])
