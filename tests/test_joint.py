import numpy as np
import pytest
from gymnasium import spaces
from sb3_contrib import MaskablePPO
from stable_baselines3 import DQN, PPO

from seqmarl import JointPolicy, SequentialEnv, evaluate_joint
from tests.helpers import TOYS, ToyEnv, max_reward, reverse_order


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


# ---------------------------------------------------------------------- save / load
SAVED = {
    "fixed": (lambda: ToyEnv(episode_length=7), {}),
    "random": (lambda: ToyEnv(episode_length=7), {"order": "random"}),
    "callable-by-path": (lambda: ToyEnv(episode_length=7), {"order": reverse_order, "team_reward": max_reward}),
    "box": (TOYS["box"], {"order": "random"}),
    "hetero-discrete": (TOYS["masks_in_infos"], {"order": "random"}),
}


def recorded_steps(env_fn, n=200, seed=0):
    """``n`` real steps of the raw env under random actions: (observations, infos) of each."""
    env = env_fn()
    rng = np.random.default_rng(seed)
    steps = []
    observations, infos = env.reset(seed=seed)
    for _ in range(n):
        steps.append((observations, infos))
        for agent in env.agents:
            env.action_space(agent).seed(int(rng.integers(2**31)))
        actions = {agent: env.action_space(agent).sample() for agent in env.agents}
        observations, _, _, _, infos = env.step(actions)
        if not env.agents:
            observations, infos = env.reset(seed=int(rng.integers(2**31)))
    return steps


@pytest.mark.parametrize("name", sorted(SAVED))
def test_save_load_round_trip_acts_identically(name, tmp_path):
    env_fn, options = SAVED[name]
    env = SequentialEnv(env_fn(), **options)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(64)
    policy = JointPolicy(model, env, seed=3)
    path = policy.save(tmp_path / "policy")
    assert path == tmp_path / "policy.zip" and sorted(p.name for p in tmp_path.iterdir()) == ["policy.zip"]
    loaded = JointPolicy.load(path, seed=3)
    assert loaded.options == env.options
    assert loaded.encoder.observation_layout == env.encoder.observation_layout
    steps = recorded_steps(env_fn)
    for k, (observations, infos) in enumerate(steps):
        want = policy.predict(observations, infos=infos)
        got = loaded.predict(observations, infos=infos)
        assert list(got) == list(want), f"step {k}: acting order"
        for agent in want:
            np.testing.assert_array_equal(got[agent], want[agent], err_msg=f"step {k} {agent}")
    # still an SB3 model file: its algorithm loads it as usual
    np.testing.assert_array_equal(
        PPO.load(path).policy.state_dict()["action_net.weight"], model.policy.state_dict()["action_net.weight"]
    )


def test_a_saved_extractor_stores_the_layout_not_the_encoder(tmp_path):
    import zipfile

    from seqmarl import AgentAttentionExtractor

    env = SequentialEnv(ToyEnv())
    model = PPO("MlpPolicy", env, policy_kwargs=AgentAttentionExtractor.policy_kwargs(env), seed=0, device="cpu")
    path = JointPolicy(model, env).save(tmp_path / "attention.zip")
    with zipfile.ZipFile(path) as archive:
        assert b"SequentialEncoder" not in archive.read("data")
    loaded = JointPolicy.load(path)
    extractor_kwargs = loaded.model.policy_kwargs["features_extractor_kwargs"]
    assert extractor_kwargs == {"layout": env.encoder.observation_layout.to_dict()}
    observations, infos = ToyEnv().reset(seed=1)
    assert loaded.predict(observations, infos=infos) == JointPolicy(model, env).predict(observations, infos=infos)


def test_loading_against_another_env_names_the_first_mismatch(tmp_path):
    env = SequentialEnv(ToyEnv(), order="random")
    path = JointPolicy(PPO("MlpPolicy", env, seed=0, device="cpu"), env).save(tmp_path / "p.zip")
    assert JointPolicy.load(path, env=ToyEnv()).options.order == "random"  # the raw env: checked, then used
    with pytest.raises(ValueError, match=r"agents \['a0', 'a1'\] differ from the policy's \['a0', 'a1', 'a2'\]"):
        JointPolicy.load(path, env=ToyEnv(n_agents=2))
    other_actions = ToyEnv(action_spaces={"a0": spaces.Discrete(3), "a1": spaces.Discrete(4), "a2": spaces.Discrete(3)})
    with pytest.raises(ValueError, match=r"Agent 'a1' has the action space Discrete\(4\)"):
        JointPolicy.load(path, env=other_actions)
    with pytest.raises(ValueError, match="wrapped with order='fixed', but the policy was trained with order='random'"):
        JointPolicy.load(path, env=SequentialEnv(ToyEnv()))


def test_loading_a_file_that_is_no_saved_policy_says_what_to_do(tmp_path):
    env = SequentialEnv(ToyEnv())
    model = PPO("MlpPolicy", env, seed=0, device="cpu")
    model.save(tmp_path / "plain.zip")
    with pytest.raises(ValueError, match=r"without seqmarl's options .*JointPolicy\(model, env"):
        JointPolicy.load(tmp_path / "plain.zip")
    (tmp_path / "broken.zip").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"broken\.zip is not a readable saved model"):
        JointPolicy.load(tmp_path / "broken.zip")
    with pytest.raises(ValueError, match="cannot be saved"):
        JointPolicy(model, SequentialEnv(ToyEnv(), order=lambda live, rng: live)).save(tmp_path / "lambda.zip")
    assert not (tmp_path / "lambda.zip").exists()


def test_a_recurrent_model_is_refused_rather_than_run_without_its_lstm_state():
    from sb3_contrib import RecurrentPPO
    from stable_baselines3.common.evaluation import evaluate_policy

    env = SequentialEnv(ToyEnv())
    model = RecurrentPPO("MlpLstmPolicy", env, n_steps=16, batch_size=16, seed=0, device="cpu")
    with pytest.raises(TypeError, match="recurrent policy"):
        JointPolicy(model, env)
    # what the message suggests instead works: SB3's evaluation carries the LSTM state
    mean, _ = evaluate_policy(model, env, n_eval_episodes=1)
    assert np.isfinite(mean)
