"""The VMAS adapter: one batched simulator behind SequentialVecEnv, checked against raw VMAS."""

import numpy as np
import pytest

vmas = pytest.importorskip("vmas")
torch = pytest.importorskip("torch")

from stable_baselines3.common.vec_env import VecMonitor  # noqa: E402

from seqmarl import SequentialEnv, SequentialVecEnv, transformed_gamma  # noqa: E402
from seqmarl.adapters.vmas import VmasEnvBatch, VmasParallelEnv  # noqa: E402


def test_batched_vmas_matches_the_raw_simulator():
    n_envs, max_steps = 4, 3
    vec_env = VecMonitor(SequentialVecEnv(VmasEnvBatch("balance", n_envs, max_steps=max_steps, seed=0), order="random"))
    raw = vmas.make_env(
        "balance", num_envs=n_envs, max_steps=max_steps, seed=0, dict_spaces=True, terminated_truncated=True
    )
    enc = vec_env.encoder
    own = enc.layout["observation"]
    rng = np.random.default_rng(0)
    episodes = 0
    for episode in range(2):
        # VMAS draws resets from one random state shared by all its envs: seed both before each
        vec_env.seed(episode)
        obs = vec_env.reset()
        raw.seed(episode)
        raw_obs = raw.reset()
        for _ in range(max_steps):
            for sub_step in range(enc.n_agents):
                acting = [enc.agent_index[a] for a in vec_env.get_attr("acting_agent")]
                for i, k in enumerate(acting):  # each copy's acting agent sees its own VMAS observation
                    np.testing.assert_allclose(obs[i, own], raw_obs[enc.agents[k]][i].numpy())
                obs, rewards, dones, infos = vec_env.step(rng.uniform(-1, 1, (n_envs, 2)).astype(np.float32))
                if sub_step < enc.n_agents - 1:
                    assert not rewards.any() and not dones.any()
            joint = {a: torch.as_tensor(np.stack([info["joint_action"][a] for info in infos])) for a in enc.agents}
            raw_obs, raw_rewards, terminated, truncated, _ = raw.step(joint)
            team = torch.stack([raw_rewards[a] for a in enc.agents]).mean(0).numpy()
            np.testing.assert_allclose(rewards, team, rtol=1e-6)
            np.testing.assert_array_equal(dones, (terminated | truncated).numpy())
        assert dones.all() and all(info["TimeLimit.truncated"] for info in infos)
        assert infos[0]["episode"]["l"] == max_steps * enc.n_agents
        for i, info in enumerate(infos):
            first = enc.agents[int(np.argmax(enc.split(info["terminal_observation"])["agent_id"]))]
            np.testing.assert_allclose(info["terminal_observation"][own], raw_obs[first][i].numpy())
        episodes += 1
    assert episodes == 2
    assert vec_env.get_attr("real_steps") == [2 * max_steps] * n_envs


def test_one_copy_as_a_pettingzoo_env_trains_with_sequential_env():
    from stable_baselines3 import PPO

    env = SequentialEnv(VmasParallelEnv("balance", max_steps=4, seed=0))
    model = PPO("MlpPolicy", env, n_steps=24, batch_size=24, n_epochs=1, gamma=transformed_gamma(0.99, env.n_agents))
    model.learn(48)
    assert env.real_steps == 16


def test_one_copy_passes_pettingzoo_api_and_seed_tests():
    from pettingzoo.test import parallel_api_test, parallel_seed_test

    parallel_api_test(VmasParallelEnv("balance", max_steps=20, seed=0), num_cycles=40)
    parallel_seed_test(lambda: VmasParallelEnv("balance", max_steps=20))
    parallel_api_test(VmasParallelEnv("navigation", continuous_actions=False, max_steps=20, seed=0), num_cycles=40)


def test_the_sequential_env_passes_sb3s_checker_and_200_random_sub_steps():
    import warnings

    from stable_baselines3.common.env_checker import check_env

    env = SequentialEnv(VmasParallelEnv("balance", max_steps=10, seed=0))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert [str(w.message) for w in caught] == []
    env.reset(seed=0)
    env.action_space.seed(0)
    rounds = 0
    for _ in range(200):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        rounds += "joint_action" in info
        if terminated or truncated:
            assert truncated and not terminated  # the default time limit truncates
            env.reset()
    assert rounds == 200 // env.n_agents
