import numpy as np
import pytest
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from seqmarl import SequentialEnv, SequentialVecEnv, make_sequential_vec_env
from tests.toy_envs import ToyEnv


def rollout(vec_env, n_steps=12, seed=0):
    rng = np.random.default_rng(seed)
    observations = [vec_env.reset()]
    for _ in range(n_steps):
        actions = rng.integers(0, 3, vec_env.num_envs)
        obs, rewards, _dones, _infos = vec_env.step(actions)
        observations.append(obs)
        observations.append(rewards[:, None])
    return np.concatenate(observations, axis=-1)


def test_builds_a_batched_sequential_vec_env_by_default():
    vec_env = make_sequential_vec_env(ToyEnv, n_envs=3, seed=0)
    assert isinstance(vec_env, SequentialVecEnv) and vec_env.num_envs == 3
    assert vec_env.env_is_wrapped(Monitor) == [True] * 3  # Monitor's episode statistics
    assert vec_env.get_attr("n_agents") == [3, 3, 3]
    assert len(vec_env.env_method("action_masks")) == 3


def test_builds_monitored_sequential_envs_with_dummy_vec_env():
    vec_env = make_sequential_vec_env(ToyEnv, n_envs=3, seed=0, vec_env_cls=DummyVecEnv)
    assert isinstance(vec_env, DummyVecEnv) and vec_env.num_envs == 3
    assert isinstance(vec_env.envs[0], Monitor)
    assert isinstance(vec_env.envs[0].unwrapped, SequentialEnv)
    assert vec_env.get_attr("n_agents") == [3, 3, 3]
    assert len(vec_env.env_method("action_masks")) == 3


def test_seeding_is_reproducible_and_per_copy():
    first = rollout(make_sequential_vec_env(ToyEnv, n_envs=2, seed=5))
    second = rollout(make_sequential_vec_env(ToyEnv, n_envs=2, seed=5))
    np.testing.assert_array_equal(first, second)
    obs = make_sequential_vec_env(ToyEnv, n_envs=2, seed=5).reset()
    assert not np.array_equal(obs[0], obs[1])  # copy i is seeded with seed + i


def test_monitor_reports_team_return_and_auto_reset_keeps_terminal_observation():
    vec_env = make_sequential_vec_env(lambda: ToyEnv(n_agents=2, episode_length=2), n_envs=1, seed=0)
    vec_env.reset()
    infos = None
    for _ in range(4):
        _, _, dones, infos = vec_env.step(np.array([0]))
    assert dones[0]
    assert infos[0]["episode"]["r"] == pytest.approx(1.0 + 2.0)  # team rewards of the 2 real steps
    assert infos[0]["episode"]["l"] == 4  # sub-steps
    assert "terminal_observation" in infos[0]


def test_wrapper_kwargs_are_forwarded():
    vec_env = make_sequential_vec_env(ToyEnv, n_envs=1, wrapper_kwargs={"order": "random", "share_actions": False})
    assert vec_env.get_attr("order") == ["random"]
    assert "slots" not in vec_env.get_attr("encoder")[0].layout


def test_same_instance_twice_is_refused():
    shared = ToyEnv()
    with pytest.raises(ValueError, match="same PettingZoo env instance twice"):
        make_sequential_vec_env(lambda: shared, n_envs=2)


def test_bad_arguments():
    with pytest.raises(TypeError, match="factory"):
        make_sequential_vec_env(ToyEnv(), n_envs=2)
    with pytest.raises(ValueError, match="n_envs"):
        make_sequential_vec_env(ToyEnv, n_envs=0)


def test_subprocess_vec_env_gives_the_same_trajectories():
    dummy = rollout(make_sequential_vec_env(ToyEnv, n_envs=2, seed=1, vec_env_cls=DummyVecEnv))
    np.testing.assert_array_equal(rollout(make_sequential_vec_env(ToyEnv, n_envs=2, seed=1)), dummy)
    subproc_env = make_sequential_vec_env(
        ToyEnv, n_envs=2, seed=1, vec_env_cls=SubprocVecEnv, vec_env_kwargs={"start_method": "fork"}
    )
    try:
        np.testing.assert_array_equal(rollout(subproc_env), dummy)
    finally:
        subproc_env.close()


@pytest.mark.parametrize("vec_env_cls", [None, DummyVecEnv])
def test_monitor_dir_is_created(tmp_path, vec_env_cls):
    vec_env = make_sequential_vec_env(
        lambda: ToyEnv(episode_length=1), n_envs=2, monitor_dir=str(tmp_path / "monitor"), vec_env_cls=vec_env_cls
    )
    vec_env.reset()
    for _ in range(3):
        vec_env.step(np.array([0, 0]))
    vec_env.close()
    assert sorted(p.name for p in (tmp_path / "monitor").iterdir()) == ["0.monitor.csv", "1.monitor.csv"]
    lines = (tmp_path / "monitor" / "0.monitor.csv").read_text().splitlines()
    assert lines[1] == "r,l,t" and lines[2].startswith("1.0,3,")  # one episode: team return 1, 3 sub-steps
