"""Teams: the learner controls the listed agents; the others act by a given policy at the real step."""

import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

from seqmarl import DecentralizedPolicy, JointPolicy, SequentialEnv, distill, evaluate_joint, make_sequential_vec_env
from tests.helpers import ToyEnv, assert_same, first_actions, without_time


def rewards(t, actions):
    return {a: float(int(a[1:]) + 1) * t for a in actions}  # a0 gets t, a1 2t, a2 3t, a3 4t


def team_toy(**kwargs):
    return ToyEnv(n_agents=4, reward_fn=rewards, episode_length=3, **kwargs)


def test_only_the_learners_take_part_and_the_others_act_at_the_real_step():
    par_env = team_toy()
    env = SequentialEnv(par_env, learners=["a2", "a0"], others=first_actions)
    assert env.encoder.agents == ("a0", "a2") and env.n_agents == 2  # possible_agents order
    env.reset(seed=0)
    acting = []
    for action in (1, 2):
        acting.append(env.acting_agent)
        _, reward, *_, info = env.step(action)
    assert acting == ["a0", "a2"]
    assert par_env.received == [{"a0": 1, "a2": 2, "a1": 0, "a3": 0}]  # the others' scripted actions
    assert reward == (1.0 + 3.0) / 2  # the team reward is over the learners' rewards
    assert info["agent_rewards"] == {"a0": 1.0, "a1": 2.0, "a2": 3.0, "a3": 4.0}


def test_random_others_are_reproducible():
    def received(seed):
        par_env = team_toy()
        env = SequentialEnv(par_env, learners=["a0"])
        env.reset(seed=seed)
        for _ in range(3):
            env.step(0)
        return par_env.received

    assert received(1) == received(1)
    assert received(1) != received(2)


def test_the_batched_vec_env_is_the_per_env_path_with_teams():
    options = {"learners": ["a1", "a3"], "order": "random"}
    batched = make_sequential_vec_env(team_toy, n_envs=3, seed=4, options=options)
    reference = make_sequential_vec_env(team_toy, n_envs=3, seed=4, options=options, vec_env_cls=DummyVecEnv)
    assert_same(batched.reset(), reference.reset())
    rng = np.random.default_rng(0)
    for t in range(12):
        actions = rng.integers(0, 3, 3)
        got, want = batched.step(actions), reference.step(actions)
        for x, y in zip(got[:3], want[:3], strict=True):
            assert_same(x, y, f"step {t}")
        assert_same(without_time(got[3]), without_time(want[3]), f"step {t} infos")


def test_the_joint_policy_acts_for_the_learners_and_evaluation_plays_the_others(tmp_path):
    env = SequentialEnv(team_toy(), learners=["a0", "a2"], others=first_actions)
    model = PPO("MlpPolicy", env, n_steps=16, seed=0, device="cpu")
    policy = JointPolicy(model, env)
    observations, infos = team_toy().reset(seed=0)
    assert sorted(policy.predict(observations, infos=infos)) == ["a0", "a2"]
    mean, _ = evaluate_joint(policy, team_toy(), n_eval_episodes=2, seed=0)
    assert mean == pytest.approx((1 + 3) / 2 * (1 + 2 + 3))  # the learners' team reward over 3 real steps
    options = {"learners": ["a0", "a2"], "others": first_actions}
    vec_env = make_sequential_vec_env(team_toy, n_envs=2, seed=0, options=options)
    assert evaluate_joint(JointPolicy(model, vec_env), vec_env, n_eval_episodes=3, seed=0)[0] == pytest.approx(mean)
    loaded = JointPolicy.load(policy.save(tmp_path / "team.zip"), env=team_toy())
    assert loaded.options.learners == ("a0", "a2") and loaded.options.others is first_actions
    decentralized = distill(model, team_toy, n_samples=60, epochs=2, n_envs=2, progress_bar=False, options=env.options)
    assert decentralized.possible_agents == ("a0", "a2")
    assert decentralized.evaluate(team_toy(), n_eval_episodes=2, seed=0)[0] == pytest.approx(mean)
    again = DecentralizedPolicy.load(decentralized.save(tmp_path / "team.pt"))
    assert again.options.learners == ("a0", "a2")


def test_unknown_learners_are_refused():
    with pytest.raises(ValueError, match=r"learners \['b9'\] are not agents of the env"):
        SequentialEnv(team_toy(), learners=["a0", "b9"])
    with pytest.raises(ValueError, match="others must be 'random' or a callable"):
        SequentialEnv(team_toy(), learners=["a0"], others="greedy")


def test_one_magent2_team_against_a_random_one():
    pytest.importorskip("magent2")
    import warnings

    from seqmarl.envs import make

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        par_env = make("magent2/battle_v4", map_size=15)
        red = [a for a in par_env.possible_agents if a.startswith("red")]
        env = SequentialEnv(par_env, learners=red)
        assert env.n_agents == len(red) < len(par_env.possible_agents)
        env.reset(seed=0)
        for _ in range(2 * len(red)):  # two real steps: every red agent acts in each round
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.real_steps == 2 and not (terminated or truncated)
        assert set(info["joint_action"]) == set(par_env.possible_agents)  # blue played too


def test_a_matrix_game_team_is_scored_exactly_and_drawn_with_its_partner():
    from seqmarl.envs import make
    from seqmarl.evaluation import exact_score
    from seqmarl.zoo.heatmaps import matrix_game_joint_probabilities

    game = make("matrix-climbing")
    env = SequentialEnv(game, learners=["player_1"], others=first_actions)
    model = PPO("MlpPolicy", env, n_steps=16, seed=0, device="cpu")
    policy = JointPolicy(model, env)
    probs = matrix_game_joint_probabilities(policy, game)[0]
    assert probs.shape == (3, 3) and probs.sum() == pytest.approx(1.0)
    assert probs[1:].sum() == 0.0  # player_0 (axis 0) always plays its scripted action 0
    greedy = int(np.argmax(probs[0]))
    assert exact_score(policy, game) == game.payoffs[0, 0, greedy]
    randomly = JointPolicy(model, SequentialEnv(game, learners=["player_1"]))
    probs = matrix_game_joint_probabilities(randomly, game)[0]
    assert np.allclose(probs.sum(axis=1), 1 / 3)  # a random partner: uniform over player_0's actions
    assert exact_score(randomly, game) is None  # no deterministic joint policy to score


def only_valid(agent, t):
    mask = np.zeros(3, dtype=np.int8)
    mask[(t + int(agent[1:])) % 3] = 1  # one valid action, which changes with the agent and the step
    return mask


@pytest.mark.parametrize("mask_in", ["info", "obs"])
def test_random_others_play_valid_actions_only_in_every_path(mask_in):
    made = []

    def masked_toy():
        made.append(ToyEnv(n_agents=3, episode_length=5, mask_fn=only_valid, mask_in=mask_in))
        return made[-1]

    def forbidden(envs):
        played = [(t, step) for env in envs for t, step in enumerate(env.received)]
        assert len(played) >= 5  # the path played
        # each episode of the toy lasts 5 real steps: step t of the env's history is step t % 5 of an episode
        return [
            (t, a)
            for t, step in played
            for a, action in step.items()
            if a != "a0" and action != (t % 5 + int(a[1:])) % 3
        ]

    options = {"learners": ["a0"], "observation_mode": "dict"} if mask_in == "obs" else {"learners": ["a0"]}
    env = SequentialEnv(masked_toy(), **options)
    env.reset(seed=0)
    for _ in range(5):  # one learner, one sub-step a round: the whole episode
        env.step(int(np.flatnonzero(env.action_masks())[0]))
    assert forbidden(made) == []  # the engine (one copy)
    for played_env in made:
        played_env.received.clear()
    vec_env = make_sequential_vec_env(masked_toy, n_envs=2, seed=0, options=options)
    vec_env.reset()
    for _ in range(6):
        vec_env.step(np.array([int(np.flatnonzero(m)[0]) for m in vec_env.action_masks()]))
    assert forbidden(made) == []  # the engine over a batch
    for played_env in made:
        played_env.received.clear()
    model = PPO("MultiInputPolicy" if mask_in == "obs" else "MlpPolicy", env, n_steps=16, seed=0, device="cpu")
    policy = JointPolicy(model, env)
    evaluate_joint(policy, masked_toy(), n_eval_episodes=3, seed=0)
    assert forbidden(made) == []  # evaluation, episode by episode
    for played_env in made:
        played_env.received.clear()
    evaluate_joint(JointPolicy(model, vec_env), vec_env, n_eval_episodes=3, seed=0)
    assert forbidden(made) == []  # evaluation on the vec env's batch


def test_random_others_are_seeded_per_episode_alike_in_every_evaluation_path():
    made = []

    def toy():
        made.append(team_toy())
        return made[-1]

    options = {"learners": ["a0", "a2"]}
    env = SequentialEnv(toy(), **options)
    model = PPO("MlpPolicy", env, n_steps=16, seed=0, device="cpu")
    made.clear()
    one_by_one = evaluate_joint(JointPolicy(model, env), toy(), n_eval_episodes=4, seed=7, return_episode_rewards=True)
    episodes = [made[0].received[k * 3 : (k + 1) * 3] for k in range(4)]  # 3 real steps an episode
    made.clear()
    vec_env = make_sequential_vec_env(toy, n_envs=2, seed=0, options=options)
    batched = evaluate_joint(
        JointPolicy(model, vec_env), vec_env, n_eval_episodes=4, seed=7, return_episode_rewards=True
    )
    # episode k is copy k % 2's in wave k // 2, reset with seed 7 + k, as episode k of the loop above
    waves = [env.received for env in made if env.received]  # the two copies (a probe env may be made too)
    assert len(waves) == 2
    assert [waves[k % 2][(k // 2) * 3 : (k // 2 + 1) * 3] for k in range(4)] == episodes
    assert batched == one_by_one
    others = {(step["a1"], step["a3"]) for episode in episodes for step in episode}
    assert len(others) > 1  # random, not one fixed action


def test_the_others_stream_is_apart_from_the_envs_own_generator():
    from gymnasium.utils import seeding

    from seqmarl.sequential.teams import others_generator

    # an env seeds its generator with seeding.np_random(seed): the others must not replay its draws
    draws = [(others_generator(s).integers(6, size=20), seeding.np_random(s)[0].integers(6, size=20)) for s in range(5)]
    assert not any(np.array_equal(ours, envs) for ours, envs in draws)
    assert np.array_equal(others_generator(3).integers(6, size=20), others_generator(3).integers(6, size=20))
