"""distill() and DecentralizedPolicy: exact reproduction, own-observation-only execution, persistence, errors."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from sb3_contrib import MaskablePPO
from stable_baselines3 import DQN, PPO

from seqmarl import DecentralizedPolicy, JointPolicy, SequentialEnv, distill, evaluate_decentralized, evaluate_joint
from seqmarl.envs import make
from tests.helpers import ToyEnv

FAST = dict(progress_bar=False, n_envs=4)


def untrained(algo, env, **kwargs):
    return algo("MlpPolicy", env, seed=0, device="cpu", **kwargs)


@pytest.fixture(scope="module")
def multitask_ppo():
    return untrained(PPO, SequentialEnv(make("matrix-multitask")), n_steps=32, batch_size=32)


def greedy_score(game, act):
    return float(game.score_deterministic(act).sum())


@pytest.mark.parametrize("shared", [True, False])
def test_distill_reproduces_the_greedy_joint_policy_exactly(multitask_ppo, shared):
    game = make("matrix-multitask")
    joint = JointPolicy(multitask_ppo, game)
    policy = distill(multitask_ppo, lambda: make("matrix-multitask"), n_samples=2000, shared=shared, seed=0, **FAST)
    for task in range(game.n_tasks):
        observations = game.observation_for(task)
        assert policy.predict(observations) == joint.predict(observations), task
    assert greedy_score(game, policy.predict) == greedy_score(game, joint.predict)
    assert policy.info.agreement == 1.0 and policy.info.joint_agreement == 1.0
    assert policy.info.curve and policy.info.curve[-1]["phase"] == "bc"
    assert policy.info.n_train + policy.info.n_valid == policy.info.n_samples >= 2000


def test_stochastic_rollouts_with_greedy_labels_and_dqn():
    """DQN is greedy; stochastic rollouts visit the same tasks, greedy labels keep the targets exact."""
    model = untrained(DQN, SequentialEnv(make("matrix-table1")), learning_starts=10)
    game = make("matrix-table1")
    policy = distill(model, lambda: make("matrix-table1"), n_samples=400, rollout="stochastic", labels="greedy", **FAST)
    assert policy.predict(game.observation_for(0)) == JointPolicy(model, game).predict(game.observation_for(0))


def test_sampled_labels_fit_the_marginals():
    """labels='sampled' is the paper's KL objective: the agent's marginal of the joint policy."""
    model = untrained(PPO, SequentialEnv(make("matrix-table1")), n_steps=32, batch_size=32)
    game = make("matrix-table1")
    joint = JointPolicy(model, game).joint_action_probabilities(game.observation_for(0))
    policy = distill(model, lambda: make("matrix-table1"), n_samples=6000, rollout="stochastic", epochs=200, **FAST)
    counts = np.zeros(3)
    for _ in range(600):
        counts[int(policy.predict(game.observation_for(0), deterministic=False)["player_0"])] += 1
    np.testing.assert_allclose(counts / counts.sum(), joint.sum(axis=1), atol=0.08)


def test_predict_reads_only_each_agents_own_data():
    env = SequentialEnv(ToyEnv(n_agents=3))
    model = untrained(PPO, env, n_steps=32, batch_size=32)
    policy = distill(model, lambda: ToyEnv(n_agents=3), n_samples=600, epochs=5, **FAST)
    observations, infos = ToyEnv(n_agents=3).reset(seed=1)
    full = policy.predict(observations, infos=infos)
    rng = np.random.default_rng(0)
    for agent in observations:
        alone = policy.predict({agent: observations[agent]}, infos={agent: infos[agent]})
        assert alone == {agent: full[agent]}
        for _ in range(5):  # anything in the other agents' entries leaves this agent's action alone
            others = {a: (rng.normal(size=2) * 50).astype(np.float32) for a in observations if a != agent}
            other_infos = {a: {"action_mask": np.array([1, 0, 0])} for a in others}
            mixed = policy.predict({agent: observations[agent], **others}, infos={agent: infos[agent], **other_infos})
            assert mixed[agent] == full[agent]
            assert all(mixed[a] == 0 for a in others)  # their own masks are honoured


def test_predict_batch_is_predict_per_dict():
    """Many dicts in one network call: each dict's greedy actions are predict's, empty dicts stay empty."""
    env = SequentialEnv(ToyEnv(n_agents=3))
    policy = distill(
        untrained(PPO, env, n_steps=32, batch_size=32), lambda: ToyEnv(n_agents=3), n_samples=300, epochs=3, **FAST
    )
    dicts, infos = [], []
    for seed in range(4):
        observations, info = ToyEnv(n_agents=3).reset(seed=seed)
        if seed == 2:  # a departed agent and an env mask
            del observations["a1"]
            info["a0"] = {"action_mask": np.array([0, 1, 0])}
        dicts.append(observations)
        infos.append(info)
    dicts.append({})
    infos.append({})
    batched = policy.predict_batch(dicts, infos=infos)
    assert batched == [policy.predict(o, infos=i) for o, i in zip(dicts, infos, strict=True)]
    assert batched[2]["a0"] == 1 and "a1" not in batched[2] and batched[4] == {}
    with pytest.raises(ValueError, match="infos has 1 entries for 5 observation dicts"):
        policy.predict_batch(dicts, infos=infos[:1])
    with pytest.raises(TypeError, match="must be a dict"):
        policy.predict_batch([np.zeros(2)])  # type: ignore[list-item]


def test_decentralized_policy_round_trip(tmp_path, multitask_ppo):
    policy = distill(multitask_ppo, lambda: make("matrix-multitask"), n_samples=600, epochs=3, **FAST)
    policy.save(tmp_path / "policy.pt")
    loaded = DecentralizedPolicy.load(tmp_path / "policy.pt")
    before, after = policy.network.state_dict(), loaded.network.state_dict()
    assert before.keys() == after.keys() and all(np.array_equal(before[k], after[k]) for k in before)
    game = make("matrix-multitask")
    for task in range(game.n_tasks):
        assert loaded.predict(game.observation_for(task)) == policy.predict(game.observation_for(task))
    assert loaded.info.curve == policy.info.curve and loaded.shared == policy.shared
    np.save(tmp_path / "other.npy", np.zeros(3))
    with pytest.raises(ValueError, match="not a file written by DecentralizedPolicy"):
        DecentralizedPolicy.load(tmp_path / "other.npy")


def test_evaluation_in_the_original_env_matches_the_joint_policy(multitask_ppo):
    policy = distill(multitask_ppo, lambda: make("matrix-multitask"), n_samples=2000, **FAST)
    joint = evaluate_joint(multitask_ppo, make("matrix-multitask"), n_eval_episodes=30, seed=0)
    assert policy.evaluate(make("matrix-multitask"), n_eval_episodes=30, seed=0) == joint
    returns, lengths = evaluate_decentralized(policy, make("matrix-multitask"), 3, seed=0, return_episode_rewards=True)
    assert len(returns) == 3 and lengths == [1, 1, 1]


def test_box_heterogeneous_and_departures():
    box = {f"a{i}": spaces.Box(-2, 2, (i + 1,), np.float32) for i in range(3)}

    def make_env():
        return ToyEnv(action_spaces=dict(box), departures={"a2": 2}, episode_length=4)

    model = untrained(PPO, SequentialEnv(make_env()), n_steps=32, batch_size=32)
    for box_loss in ("gaussian", "mse"):
        policy = distill(model, make_env, n_samples=800, epochs=5, box_loss=box_loss, **FAST)
        actions = policy.predict(make_env().reset(seed=0)[0], deterministic=False)
        assert [actions[a].shape for a in ("a0", "a1", "a2")] == [(1,), (2,), (3,)]
        assert all(box[a].contains(actions[a]) for a in actions)
        assert 0.0 <= policy.info.agreement <= 1.0


def test_heterogeneous_discrete_actions_stay_valid():
    model = untrained(PPO, SequentialEnv(make("matrix-hetero")), n_steps=32, batch_size=32)
    game = make("matrix-hetero")
    policy = distill(model, lambda: make("matrix-hetero"), n_samples=900, **FAST)
    joint = JointPolicy(model, game)
    assert policy.predict(game.observation_for(0)) == joint.predict(game.observation_for(0))


def test_dagger_relabels_states_the_decentralized_policy_visits():
    model = untrained(PPO, SequentialEnv(ToyEnv()), n_steps=32, batch_size=32)
    policy = distill(model, lambda: ToyEnv(), n_samples=300, epochs=3, dagger_iterations=2, dagger_samples=150, **FAST)
    assert [c["phase"] for c in policy.info.curve][-1] == "dagger-2"
    assert policy.info.n_samples >= 300 + 2 * 150


def test_bad_inputs_give_clear_errors(multitask_ppo):
    cartpole = PPO("MlpPolicy", gym.make("CartPole-v1"), device="cpu")
    with pytest.raises(ValueError, match="do not match"):
        distill(cartpole, lambda: make("matrix-multitask"), **FAST)
    with pytest.raises(ValueError, match="do not match"):
        distill(multitask_ppo, lambda: make("matrix-table1"), **FAST)
    with pytest.raises(TypeError, match="factory"):
        distill(multitask_ppo, make("matrix-multitask"), **FAST)
    with pytest.raises(TypeError, match="Stable-Baselines3"):
        distill("not a model", lambda: make("matrix-multitask"), **FAST)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rollout"):
        distill(multitask_ppo, lambda: make("matrix-multitask"), rollout="random", **FAST)  # type: ignore[arg-type]
    policy = distill(multitask_ppo, lambda: make("matrix-multitask"), n_samples=200, epochs=1, **FAST)
    with pytest.raises(ValueError, match="differ from the policy's"):
        policy.evaluate(ToyEnv(n_agents=2))
    with pytest.raises(ValueError, match="other spaces"):
        policy.evaluate(make("matrix-table1"))
    with pytest.raises(ValueError, match="Unknown agent"):
        policy.predict({"player_7": np.zeros(10, np.float32)})


def test_maskable_ppo_is_queried_with_its_masks():
    model = untrained(MaskablePPO, SequentialEnv(make("matrix-hetero")), n_steps=32, batch_size=32)
    game = make("matrix-hetero")
    policy = distill(model, lambda: make("matrix-hetero"), n_samples=900, **FAST)
    joint = JointPolicy(model, game)
    for task in range(game.n_tasks):
        assert policy.predict(game.observation_for(task)) == joint.predict(game.observation_for(task))
