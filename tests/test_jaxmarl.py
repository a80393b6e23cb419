"""The JaxMARL adapter (SMAX, JaxMARL's MPE): PettingZoo's tests, the batch, departures, episode ends.

JaxMARL pins gymnasium < 1.4, so it lives in an environment of its own: ``.ci/run`` runs this file
there (see README). Without jaxmarl every test here is skipped with the reason.
"""

import warnings

import numpy as np
import pytest

pytest.importorskip("jaxmarl", reason='needs jaxmarl: pip install "seqmarl[jaxmarl]" (in its own environment)')

from pettingzoo.test import parallel_api_test, parallel_seed_test
from sb3_contrib import MaskablePPO
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.vec_env import DummyVecEnv

from seqmarl import (
    JointPolicy,
    SequentialEnv,
    SequentialVecEnv,
    evaluate_joint,
    make_sequential_vec_env,
    transformed_gamma,
)
from seqmarl.adapters.jaxmarl import JaxMarlEnvBatch, JaxMarlParallelEnv, SmaxParallelEnv, make_smax
from seqmarl.envs import make
from seqmarl.evaluation import WinRate


def masked_choice(rng, mask):
    return int(rng.choice(np.flatnonzero(mask)))


@pytest.fixture(scope="module")
def smax():
    return SmaxParallelEnv("3m", seed=0)


def test_smax_passes_pettingzoo_api_and_seed_tests(smax):
    parallel_api_test(smax, num_cycles=200)
    parallel_seed_test(lambda: SmaxParallelEnv("3m"))
    assert smax.possible_agents == ["ally_0", "ally_1", "ally_2"]
    assert smax.state_space.shape == smax.state().shape


@pytest.mark.parametrize("action_type", ["Discrete", "Continuous"])
def test_jaxmarl_mpe_passes_pettingzoo_api_and_seed_tests(action_type):
    env = JaxMarlParallelEnv("MPE_simple_spread_v3", action_type=action_type)
    parallel_api_test(env, num_cycles=50)
    parallel_seed_test(lambda: JaxMarlParallelEnv("MPE_simple_spread_v3", action_type=action_type))
    _, infos = env.reset(seed=0)
    assert infos == {a: {} for a in env.possible_agents}  # no available-action masks in MPE


def test_the_sequential_env_passes_sb3s_checker_and_masks_offer_only_valid_actions(smax):
    env = SequentialEnv(smax, include_state=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert [str(w.message) for w in caught] == []
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(200):
        mask = env.action_masks()
        agent = env.acting_agent
        action = masked_choice(rng, mask)
        _, _, terminated, truncated, info = env.step(action)
        if "joint_action" in info:  # the env's own mask allowed every executed action
            assert info["joint_action"][agent] == action
        if terminated or truncated:
            env.reset()


def play_until(env, rng, stop):
    """Random valid actions until ``stop(result)`` or 2,000 steps; returns the last step's result."""
    _, infos = env.reset(seed=1)
    for _ in range(2000):
        actions = {a: masked_choice(rng, infos[a]["action_mask"]) for a in env.agents}
        result = env.step(actions)
        infos = result[4]
        if stop(result, env):
            return result
        if not env.agents:
            _, infos = env.reset()
    pytest.fail("the stopping condition never came")


def test_dead_units_leave_and_a_decided_battle_is_terminated_with_its_outcome(smax):
    rng = np.random.default_rng(0)
    _, _, terminations, truncations, _ = play_until(
        smax, rng, lambda r, env: any(r[2].values()) and len(env.agents) > 0
    )
    dead = [a for a, t in terminations.items() if t]
    assert dead and not any(truncations.values()) and not set(dead) & set(smax.agents)
    _, _, terminations, truncations, infos = play_until(smax, rng, lambda r, env: not env.agents)
    outcome = {info["battle_won"] for info in infos.values()}
    assert len(outcome) == 1 and all(terminations.values()) != all(truncations.values())


def test_the_time_limit_truncates():
    env = SmaxParallelEnv("3m", seed=0, max_steps=3)
    env.reset(seed=0)
    steps = 0
    while env.agents and steps < 10:
        result = env.step({a: 4 for a in env.agents})  # everyone stops: nobody can be shot from afar
        steps += 1
    assert steps in (3, 4)  # SMAX checks its limit before counting the step: max_steps + 1 steps
    assert all(result[3].values()) and not any(result[2].values())
    assert {info["battle_won"] for info in result[4].values()} == {False}


def test_rounds_skip_the_dead():
    par_env = SmaxParallelEnv("3m", seed=0)
    env = SequentialEnv(par_env)
    rng = np.random.default_rng(3)
    env.reset(seed=3)
    short_rounds = 0
    for _ in range(600):  # rounds
        live = list(par_env.agents)
        acting = []
        for _ in live:
            acting.append(env.acting_agent)
            _, _, terminated, truncated, info = env.step(masked_choice(rng, env.action_masks()))
        assert acting == live and sorted(info["joint_action"]) == sorted(live)  # one sub-step per live unit
        short_rounds += len(live) < 3
        if terminated or truncated:
            env.reset()
        elif short_rounds >= 5:
            return
    pytest.fail("no unit died in 600 rounds")


def test_the_vmapped_batch_is_the_per_env_path():
    batched = SequentialVecEnv(JaxMarlEnvBatch(make_smax("3m"), num_envs=3, seed=4))
    reference = make_sequential_vec_env(lambda: SmaxParallelEnv("3m"), n_envs=3, seed=4, vec_env_cls=DummyVecEnv)
    batched.seed(4)
    np.testing.assert_allclose(batched.reset(), reference.reset(), atol=1e-6)
    rng = np.random.default_rng(0)
    for t in range(150):
        masks = batched.action_masks()
        assert np.array_equal(masks, np.stack(reference.env_method("action_masks")))
        actions = np.array([masked_choice(rng, m) for m in masks])
        got, want = batched.step(actions), reference.step(actions)
        np.testing.assert_allclose(got[0], want[0], atol=1e-5, err_msg=f"sub-step {t}")
        np.testing.assert_allclose(got[1], want[1], atol=1e-5)
        assert np.array_equal(got[2], want[2]), f"sub-step {t}"


def test_maskable_ppo_trains_on_the_batch_and_the_policy_plays_smax():
    vec_env = SequentialVecEnv(JaxMarlEnvBatch(make_smax("3m"), num_envs=4, seed=0))
    model = MaskablePPO(
        "MlpPolicy",
        vec_env,
        n_steps=32,
        batch_size=64,
        n_epochs=1,
        seed=0,
        device="cpu",
        gamma=transformed_gamma(0.99, vec_env.n_agents),
    )
    model.learn(256)
    policy = JointPolicy(model, vec_env)
    wins = WinRate()
    returns, lengths = evaluate_joint(
        policy, SmaxParallelEnv("3m"), n_eval_episodes=2, seed=0, return_episode_rewards=True, episode_end_callback=wins
    )
    assert len(returns) == 2 and all(np.isfinite(returns)) and all(0 < n <= 101 for n in lengths)
    assert wins.episodes == 2 and wins.rate in (0.0, 0.5, 1.0)  # every SMAX episode reports its outcome


def test_family_ids():
    env = make("smax/3m")
    assert isinstance(env, SmaxParallelEnv) and env.metadata["name"] == "smax_3m"
    assert make("jaxmarl/MPE_simple_spread_v3").possible_agents == ["agent_0", "agent_1", "agent_2"]
    with pytest.raises(ValueError, match="Did you mean 'smax/3m'"):
        make("smax/3mm")
    with pytest.raises(ValueError, match="SMAX has no map '4z'"):
        make_smax("4z")


def test_a_deep_copy_is_independent_and_compiles_nothing():
    # SuperSuit's vec envs deep-copy their env once per copy
    import copy
    import time

    original = SmaxParallelEnv("3m", seed=0)
    original.reset(seed=3)
    start = time.perf_counter()
    twin = copy.deepcopy(original)
    assert time.perf_counter() - start < 1.0  # no new compilation
    assert twin.batch._step_fn is original.batch._step_fn
    first, _ = twin.reset(seed=5)
    again, infos = original.reset(seed=5)
    for agent in original.possible_agents:
        np.testing.assert_array_equal(first[agent], again[agent])
    rng = np.random.default_rng(0)
    actions = {a: masked_choice(rng, infos[a]["action_mask"]) for a in original.agents}
    stepped = twin.step(actions)[0]
    # stepping the copy leaves the original where it was: the same step from it gives the same result
    np.testing.assert_allclose(
        original.step(actions)[0][original.possible_agents[0]], stepped[original.possible_agents[0]], atol=1e-6
    )
    assert twin.observation_space("ally_0") is not original.observation_space("ally_0")


def test_copies_of_one_id_share_the_env_and_its_compiled_functions():
    # a vec env or the distiller builds dozens of copies: each must not compile again
    import time

    first = SmaxParallelEnv("3m", seed=0)
    first.reset(seed=0)
    start = time.perf_counter()
    second = SmaxParallelEnv("3m", seed=1)
    second.reset(seed=0)
    assert time.perf_counter() - start < 1.0
    assert second.jax_env is first.jax_env and second.batch._step_fn is first.batch._step_fn
    assert SmaxParallelEnv("3m", max_steps=50).jax_env is not first.jax_env  # other arguments, another env
    # sharing changes no result: the same seed gives the same episode start in both
    np.testing.assert_array_equal(first.reset(seed=7)[0]["ally_0"], second.reset(seed=7)[0]["ally_0"])
