import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env as gym_check_env
from pettingzoo.utils.conversions import parallel_to_aec
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from seqmarl import EpisodeOverError, SequentialEnv, transformed_gamma
from tests.helpers import ToyEnv


def run_checkers(env: gym.Env) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=True)
    return [str(w.message) for w in caught]


def test_without_the_agent_id_the_env_passes_the_checkers_and_a_policy_round_trips(tmp_path):
    from stable_baselines3 import PPO

    from seqmarl import JointPolicy

    env = SequentialEnv(ToyEnv(), agent_id=False)
    assert not any("agent" in m and "id" in m for m in run_checkers(env))
    assert env.observation_space.shape == (2 + 3 * 4,)  # own observation + three slots, no id
    model = PPO("MlpPolicy", env, n_steps=12, batch_size=12, n_epochs=1, seed=0, device="cpu").learn(12)
    JointPolicy(model, ToyEnv(), env.options).save(tmp_path / "policy.zip")
    loaded = JointPolicy.load(tmp_path / "policy.zip", env=ToyEnv(), device="cpu")
    assert loaded.options.agent_id is False and not loaded.encoder.agent_id
    observations = ToyEnv().reset(seed=0)[0]
    assert JointPolicy(model, ToyEnv(), env.options).predict(observations) == loaded.predict(observations)


BOUNDED_TOYS = {
    "discrete": lambda: ToyEnv(),
    "hetero_discrete": lambda: ToyEnv(
        action_spaces={"a0": spaces.Discrete(2), "a1": spaces.Discrete(4), "a2": spaces.Discrete(3)},
        observation_spaces={
            "a0": spaces.Box(-1, 1, (2,), np.float32),
            "a1": spaces.Discrete(5),
            "a2": spaces.Box(0, 3, (4,), np.float32),
        },
    ),
    "box": lambda: ToyEnv(
        action_spaces={
            "a0": spaces.Box(0, 5, (2,), np.float32),
            "a1": spaces.Box(-1, 1, (3,), np.float32),
            "a2": spaces.Box(-2, 2, (1,), np.float32),
        }
    ),
    "multidiscrete": lambda: ToyEnv(action_spaces={f"a{i}": spaces.MultiDiscrete([2, 3]) for i in range(3)}),
    "masked_obs": lambda: ToyEnv(mask_fn=lambda agent, t: [1, agent != "a1", 1], mask_in="obs"),
    "departures": lambda: ToyEnv(departures={"a1": 1}, episode_length=3),
    "state": lambda: ToyEnv(with_state=True),
}


@pytest.mark.parametrize("name", sorted(BOUNDED_TOYS))
@pytest.mark.parametrize("mode", ["flat", "dict"])
def test_env_checkers_pass_without_warnings(name, mode):
    env = SequentialEnv(BOUNDED_TOYS[name](), observation_mode=mode, include_state=name == "state")
    assert run_checkers(env) == []


def test_observation_shows_previous_actions_of_this_round_only():
    env = SequentialEnv(ToyEnv(n_agents=3))
    obs, _ = env.reset(seed=0)
    enc = env.encoder
    parts = enc.split(obs)
    np.testing.assert_array_equal(parts["slots"], 0)
    np.testing.assert_array_equal(parts["agent_id"], [1, 0, 0])
    obs, *_ = env.step(2)
    parts = enc.split(obs)
    np.testing.assert_array_equal(parts["agent_id"], [0, 1, 0])
    np.testing.assert_array_equal(parts["slots"][0], [1, 0, 0, 1])  # a0 acted, chose 2
    np.testing.assert_array_equal(parts["slots"][1:], 0)
    obs, *_ = env.step(0)
    parts = enc.split(obs)
    np.testing.assert_array_equal(parts["slots"][:2], [[1, 0, 0, 1], [1, 1, 0, 0]])
    obs, *_ = env.step(1)  # round over: the new round starts empty
    np.testing.assert_array_equal(enc.split(obs)["slots"], 0)


def test_own_observation_is_the_acting_agents():
    par_env = ToyEnv(observation_spaces={f"a{i}": spaces.Discrete(3) for i in range(3)})
    env = SequentialEnv(par_env)
    obs, _ = env.reset(seed=3)
    raw = {}
    # the toy env samples observations from seeded spaces: replay the same samples
    for i, agent in enumerate(par_env.possible_agents):
        space = spaces.Discrete(3)
        space.seed(3 + i)
        raw[agent] = space.sample()
    for agent in par_env.possible_agents:
        own = env.encoder.split(obs)["observation"]
        np.testing.assert_array_equal(own, np.eye(3)[raw[agent]])
        obs, *_ = env.step(0)


def test_random_order_is_seeded_and_permutes():
    def acting_orders(seed):
        env = SequentialEnv(ToyEnv(n_agents=3, episode_length=50), order="random")
        env.reset(seed=seed)
        rounds = []
        for _ in range(20):
            this_round = []
            for _ in range(3):
                this_round.append(env.acting_agent)
                env.step(0)
            rounds.append(tuple(this_round))
        return rounds

    first = acting_orders(0)
    assert first == acting_orders(0)
    assert first != acting_orders(1)
    assert len(set(first)) > 1
    assert all(sorted(r) == ["a0", "a1", "a2"] for r in first)


def test_callable_order_and_its_validation():
    env = SequentialEnv(ToyEnv(), order=lambda live, rng: list(reversed(live)))
    env.reset(seed=0)
    seen = []
    for action in range(3):
        seen.append(env.acting_agent)
        env.step(action)
    assert seen == ["a2", "a1", "a0"]
    with pytest.raises(ValueError, match="not a permutation"):
        SequentialEnv(ToyEnv(), order=lambda live, rng: live[:1]).reset(seed=0)
    with pytest.raises(ValueError, match="order must be"):
        SequentialEnv(ToyEnv(), order="alphabetical")


def test_step_before_reset_is_an_error():
    with pytest.raises(EpisodeOverError):
        SequentialEnv(ToyEnv()).step(0)


def test_action_masks_merge_own_range_and_env_masks():
    par_env = ToyEnv(
        action_spaces={"a0": spaces.Discrete(2), "a1": spaces.Discrete(4), "a2": spaces.Discrete(4)},
        mask_fn=lambda agent, t: [1, 0, 1, 1] if agent == "a2" else [1] * (2 if agent == "a0" else 4),
    )
    env = SequentialEnv(par_env)
    env.reset(seed=0)
    np.testing.assert_array_equal(env.action_masks(), [1, 1, 0, 0])
    env.step(0)
    np.testing.assert_array_equal(env.action_masks(), [1, 1, 1, 1])
    env.step(3)
    np.testing.assert_array_equal(env.action_masks(), [1, 0, 1, 1])
    env.step(1)  # masked for a2: the (1 mod 3)-th valid action, i.e. 2, is executed
    assert par_env.received[-1] == {"a0": 0, "a1": 3, "a2": 2}


def test_masks_in_dict_observations():
    env = SequentialEnv(ToyEnv(mask_fn=lambda agent, t: [0, 1, 1], mask_in="obs"))
    env.reset(seed=0)
    np.testing.assert_array_equal(env.action_masks(), [0, 1, 1])
    assert env.encoder.own_obs_dim == 2


def test_box_actions_are_sliced_back_per_agent():
    par_env = ToyEnv(
        n_agents=2,
        action_spaces={"a0": spaces.Box(0, 4, (1,), np.float32), "a1": spaces.Box(-1, 1, (2,), np.float32)},
    )
    env = SequentialEnv(par_env)
    env.reset(seed=0)
    assert env.action_space == spaces.Box(-1, 1, (2,), np.float32)
    env.step(np.array([0.0, 0.7], np.float32))
    env.step(np.array([0.5, -0.5], np.float32))
    sent = par_env.received[0]
    np.testing.assert_allclose(sent["a0"], [2.0])
    np.testing.assert_allclose(sent["a1"], [0.5, -0.5])


def test_reset_passes_seed_and_options_through():
    par_env = ToyEnv()
    env = SequentialEnv(par_env)
    first, _ = env.reset(seed=7, options={"difficulty": 3})
    assert par_env.reset_calls[-1] == (7, {"difficulty": 3})
    again, _ = env.reset(seed=7)
    np.testing.assert_array_equal(first, again)


def test_include_state_appends_state():
    env = SequentialEnv(ToyEnv(with_state=True, n_agents=2), include_state=True)
    env.reset(seed=0)
    env.step(0)
    obs, *_ = env.step(0)
    np.testing.assert_array_equal(env.encoder.split(obs)["state"], [1.0])
    with pytest.raises(ValueError, match="no `state_space`"):
        SequentialEnv(ToyEnv(), include_state=True)


def test_share_actions_false_hides_previous_actions():
    env = SequentialEnv(ToyEnv(), share_actions=False)
    assert "slots" not in env.encoder.layout
    obs, _ = env.reset(seed=0)
    obs2, *_ = env.step(2)
    assert obs.shape == obs2.shape == (2 + 3,)


def test_render_and_close_pass_through():
    par_env = ToyEnv(render_mode="ansi")
    env = SequentialEnv(par_env)
    assert env.render_mode == "ansi"
    env.reset(seed=0)
    assert env.render() == "t=0"
    env.close()
    assert par_env.closed


def test_aec_env_is_converted():
    env = SequentialEnv(parallel_to_aec(ToyEnv(n_agents=2)))
    env.reset(seed=0)
    assert env.step(1)[1] == 0.0
    assert env.step(1)[1] == 1.0


def test_n_agents_and_transformed_gamma():
    env = SequentialEnv(ToyEnv(n_agents=4))
    assert env.n_agents == 4
    assert transformed_gamma(0.99, 4) == pytest.approx(0.99**0.25)
    assert transformed_gamma(0.99, 4) ** 4 == pytest.approx(0.99)
    with pytest.raises(ValueError, match="gamma"):
        transformed_gamma(1.5, 2)
    with pytest.raises(ValueError, match="n_agents"):
        transformed_gamma(0.9, 0)


@pytest.mark.parametrize(
    "not_an_env, match",
    [(gym.make("CartPole-v1"), "single-agent Gymnasium env"), (object(), "PettingZoo ParallelEnv")],
)
def test_not_a_pettingzoo_env(not_an_env, match):
    with pytest.raises(TypeError, match=match):
        SequentialEnv(not_an_env)


def test_nan_team_reward_names_agent_and_step():
    reward_fn = lambda t, a: {"a0": 0.0, "a1": float("nan") if t == 2 else 1.0}  # noqa: E731
    env = SequentialEnv(ToyEnv(n_agents=2, reward_fn=reward_fn))
    env.reset(seed=0)
    env.step(0)
    env.step(0)
    env.step(0)
    with pytest.raises(ValueError, match=r"'a1' received a non-finite reward \(nan\) at real env step 2"):
        env.step(0)


def test_action_outside_space_is_rejected():
    env = SequentialEnv(ToyEnv())
    env.reset(seed=0)
    with pytest.raises(ValueError, match="outside the sequential env's action space"):
        env.step(3)


def test_mixed_discrete_and_box_agents_rejected():
    toy = lambda: ToyEnv(n_agents=2, action_spaces={"a0": spaces.Discrete(2), "a1": spaces.Box(-1, 1, (1,))})  # noqa: E731
    with pytest.raises(ValueError, match="discretize"):
        SequentialEnv(toy())
