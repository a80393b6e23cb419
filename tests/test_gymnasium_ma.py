"""The Gymnasium multi-agent adapter (LBF, RWARE): PettingZoo's tests, the time-limit and team-reward
conventions, masks, and training through the sequential wrapper."""

import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test
from sb3_contrib import MaskablePPO
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env

from seqmarl import SequentialEnv, evaluate_joint
from seqmarl.adapters.gymnasium_ma import GymnasiumMultiAgentEnv, lbf_action_masks
from seqmarl.envs import make

pytest.importorskip("lbforaging")
pytest.importorskip("rware")

TASKS = {
    "lbf": ("lbf/Foraging-8x8-2p-3f-v3", {}),
    "lbf-masks": ("lbf/Foraging-8x8-2p-3f-v3", {"action_masks": lbf_action_masks}),
    "lbf-3p": ("lbf/Foraging-8x8-3p-3f-v3", {}),
    "rware": ("rware/rware-tiny-2ag-v2", {}),
}


@pytest.mark.parametrize("name", sorted(TASKS))
def test_pettingzoo_api_and_seeding(name):
    env_id, kwargs = TASKS[name]
    parallel_api_test(make(env_id, **kwargs), num_cycles=100)
    parallel_seed_test(lambda: make(env_id, **kwargs))


@pytest.mark.parametrize("name", ["lbf", "lbf-masks", "lbf-3p"])
def test_the_wrapper_passes_sb3_checks_without_warnings(name):
    env_id, kwargs = TASKS[name]
    env = SequentialEnv(make(env_id, **kwargs), team_reward="sum", include_state=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert [str(w.message) for w in caught] == []


def test_rware_through_the_wrapper():
    env = SequentialEnv(make("rware/rware-tiny-2ag-v2"), team_reward="sum")
    check_env(env, warn=False)  # unbounded observations: SB3 warns about nothing it can fix here
    assert env.n_agents == 2 and env.observation_space.shape[0] == 71 + 2 + 2 * 6


@pytest.mark.parametrize("name", ["lbf", "rware"])
def test_an_episode_at_the_time_limit_is_truncated_and_the_team_reward_is_the_sum(name):
    env_id, _ = TASKS[name]
    par_env = make(env_id, max_episode_steps=7)
    env = SequentialEnv(par_env, team_reward="sum")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(2 * 7):  # 7 rounds of 2 sub-steps
        _, reward, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
        if info.get("round_end"):
            assert reward == pytest.approx(sum(info["agent_rewards"].values()))
    assert truncated and not terminated and env.real_steps == 7
    # the env's own limit by default: LBF 50 real steps, RWARE 500
    assert make(env_id).max_episode_steps == (50 if name == "lbf" else 500)


def test_lbf_masks_are_the_valid_moves_and_the_state_is_the_observations():
    par_env = make("lbf/Foraging-8x8-2p-3f-v3", action_masks=lbf_action_masks)
    observations, infos = par_env.reset(seed=3)
    for agent, player in zip(par_env.possible_agents, par_env.env.unwrapped.players, strict=True):
        valid = {a.value for a in par_env.env.unwrapped._valid_actions[player]}
        assert set(np.flatnonzero(infos[agent]["action_mask"])) == valid
    np.testing.assert_array_equal(par_env.state(), np.concatenate([observations[a] for a in par_env.possible_agents]))
    env = SequentialEnv(par_env)
    env.reset(seed=3)
    for _ in range(40):  # MaskablePPO's mask: the acting agent's valid moves
        mask = env.action_masks()
        assert mask.any()
        env.step(int(np.flatnonzero(mask)[0]))


def test_t_ppo_and_maskable_ppo_train_and_evaluate():
    env = SequentialEnv(make("lbf/Foraging-8x8-2p-3f-v3"), team_reward="sum")
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(128)
    mean, _ = evaluate_joint(model, make("lbf/Foraging-8x8-2p-3f-v3"), n_eval_episodes=2, seed=0, team_reward="sum")
    assert np.isfinite(mean)
    masked = SequentialEnv(make("lbf/Foraging-8x8-2p-3f-v3", action_masks=lbf_action_masks))
    MaskablePPO("MlpPolicy", masked, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu").learn(128)


def test_envs_that_are_not_multi_agent_are_refused():
    import gymnasium as gym

    with pytest.raises(TypeError, match="is not a Gymnasium multi-agent env"):
        GymnasiumMultiAgentEnv(gym.make("CartPole-v1"))
    with pytest.raises(
        ValueError, match=r"Unknown lbf task 'Foraging-8x8-2p-3f-v9'.*Did you mean 'lbf/Foraging-8x8-2p-3f-v3'"
    ):
        make("lbf/Foraging-8x8-2p-3f-v9")
