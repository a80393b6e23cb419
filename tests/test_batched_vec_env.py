"""SequentialVecEnv: the same transformation as DummyVecEnv(Monitor(SequentialEnv)), batched."""

from collections.abc import Mapping

import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from seqmarl import SequentialEnv, SequentialVecEnv, make_sequential_vec_env
from seqmarl.envs import make
from seqmarl.sequential.batched_actions import BatchedActionMap
from tests.toy_envs import ToyEnv


def assert_same(a, b, where=""):
    """Recursive equality for observations, infos (dicts, arrays, numbers)."""
    if isinstance(a, Mapping):
        assert isinstance(b, Mapping) and set(a) == set(b), f"{where}: keys {sorted(a)} != {sorted(b)}"
        for key in a:
            assert_same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, np.ndarray | np.generic) or isinstance(b, np.ndarray | np.generic):
        np.testing.assert_array_equal(a, b, err_msg=where)
        assert np.asarray(a).dtype == np.asarray(b).dtype, (
            f"{where}: dtype {np.asarray(a).dtype} != {np.asarray(b).dtype}"
        )
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{k}]")
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def without_time(infos):
    out = []
    for info in infos:
        info = dict(info)
        if "episode" in info:
            info["episode"] = {k: v for k, v in info["episode"].items() if k != "t"}
        out.append(info)
    return out


def random_actions(space, n, rng):
    if isinstance(space, spaces.Discrete):
        return rng.integers(0, space.n, n)
    if isinstance(space, spaces.MultiDiscrete):
        return rng.integers(0, space.nvec, (n, len(space.nvec)))
    return rng.uniform(-1, 1, (n, *space.shape)).astype(np.float32)


def compare_step_by_step(env_fn, n_envs=3, n_steps=60, seed=3, **wrapper_kwargs):
    batched = make_sequential_vec_env(env_fn, n_envs=n_envs, seed=seed, wrapper_kwargs=wrapper_kwargs)
    reference = make_sequential_vec_env(
        env_fn, n_envs=n_envs, seed=seed, wrapper_kwargs=wrapper_kwargs, vec_env_cls=DummyVecEnv
    )
    assert isinstance(batched, SequentialVecEnv)
    assert batched.observation_space == reference.observation_space
    assert batched.action_space == reference.action_space
    assert_same(batched.reset(), reference.reset(), "reset obs")
    assert_same(batched.reset_infos, reference.reset_infos, "reset_infos")
    rng = np.random.default_rng(seed)
    n_done = 0
    for t in range(n_steps):
        if batched.encoder.action_kind != "box":
            assert_same(batched.env_method("action_masks"), reference.env_method("action_masks"), f"masks {t}")
        actions = random_actions(batched.action_space, n_envs, rng)
        got, want = batched.step(actions), reference.step(actions)
        for name, x, y in zip(["obs", "rewards", "dones"], got[:3], want[:3], strict=False):
            assert_same(x, y, f"step {t} {name}")
        assert_same(without_time(got[3]), without_time(want[3]), f"step {t} infos")
        assert_same(batched.reset_infos, reference.reset_infos, f"step {t} reset_infos")
        n_done += int(got[2].sum())
    assert batched.get_attr("real_steps") == reference.get_attr("real_steps")
    batched.close()
    reference.close()
    return n_done


PAPER_GAMES = ["matrix-multitask", "matrix-climbing", "matrix-risky3", "matrix-hetero", "matrix-markov"]


@pytest.mark.parametrize("env_id", PAPER_GAMES)
@pytest.mark.parametrize("order", ["fixed", "random"])
def test_same_as_dummy_vec_env_on_the_paper_games(env_id, order):
    assert compare_step_by_step(lambda: make(env_id), order=order) > 0


TOYS = {
    "departures": lambda: ToyEnv(departures={"a1": 1, "a2": 3}, episode_length=5),
    "staggered_departures": lambda: ToyEnv(n_agents=4, departures={"a0": 2, "a3": 1}, episode_length=4),
    "truncation": lambda: ToyEnv(truncate=True, episode_length=3),
    "masks_in_infos": lambda: ToyEnv(
        action_spaces={"a0": spaces.Discrete(2), "a1": spaces.Discrete(4), "a2": spaces.Discrete(4)},
        mask_fn=lambda agent, t: [1, t % 2, 1, 0] if agent != "a0" else [t % 2, 1],
    ),
    "masks_in_obs": lambda: ToyEnv(mask_fn=lambda agent, t: [1, agent != "a1", t % 2], mask_in="obs"),
    "box": lambda: ToyEnv(
        action_spaces={
            "a0": spaces.Box(0, 5, (2,), np.float32),
            "a1": spaces.Box(-1, 1, (3,), np.float32),
            "a2": spaces.Box(-2, 2, (1,), np.float64),
        }
    ),
    "multidiscrete": lambda: ToyEnv(
        action_spaces={f"a{i}": spaces.MultiDiscrete([2, 3 + i], start=[i, 0]) for i in range(3)}
    ),
    "hetero_obs": lambda: ToyEnv(
        observation_spaces={
            "a0": spaces.Box(-1, 1, (2,), np.float32),
            "a1": spaces.Discrete(5),
            "a2": spaces.Box(0, 3, (4,), np.float32),
        }
    ),
}


@pytest.mark.parametrize("name", sorted(TOYS))
def test_same_as_dummy_vec_env_on_toys(name):
    assert compare_step_by_step(TOYS[name], order="random") > 0


def test_same_as_dummy_vec_env_with_state_dict_observations_and_no_shared_actions():
    toy = lambda: ToyEnv(with_state=True, departures={"a0": 2}, episode_length=3)  # noqa: E731
    compare_step_by_step(toy, include_state=True, observation_mode="dict")
    compare_step_by_step(toy, share_actions=False, team_reward="sum")


def test_same_as_dummy_vec_env_on_simple_spread():
    simple_spread_v3 = pytest.importorskip("mpe2.simple_spread_v3")
    assert compare_step_by_step(lambda: simple_spread_v3.parallel_env(N=3, max_cycles=5), n_envs=4, n_steps=40) > 0


def test_envs_with_different_round_lengths_stay_correct():
    # copy 0 loses an agent at real step 1, copy 1 never: rounds of length 2 and 3 side by side
    fns = [lambda: ToyEnv(departures={"a1": 1}, episode_length=6), lambda: ToyEnv(episode_length=6)]
    vec_env = SequentialVecEnv(fns)
    vec_env.seed(0)
    vec_env.reset()
    acting = []
    for _ in range(9):
        acting.append(vec_env.get_attr("acting_agent"))
        vec_env.step(np.zeros(2, dtype=np.int64))
    column0 = [a[0] for a in acting]
    column1 = [a[1] for a in acting]
    assert column0 == ["a0", "a1", "a2", "a0", "a2", "a0", "a2", "a0", "a2"]
    assert column1 == ["a0", "a1", "a2"] * 3
    assert vec_env.get_attr("real_steps") == [4, 3]


def test_batched_action_map_matches_the_encoder():
    rng = np.random.default_rng(0)
    for name in ["box", "multidiscrete", "masks_in_infos"]:
        env = SequentialEnv(TOYS[name]())
        enc = env.encoder
        actions_map = BatchedActionMap(enc)
        acting = rng.integers(0, enc.n_agents, 64)
        actions = random_actions(enc.action_space, 64, rng)
        masks = np.stack([enc.action_mask(enc.agents[k]) for k in acting])
        if name == "masks_in_infos":  # exercise the (choice mod k) rule on forbidden choices
            masks[:, 1] = False
            masks[:, 0] = True
        executed, encodings = actions_map.map(acting, actions, masks)
        for row, k in enumerate(acting):
            agent = enc.agents[k]
            want = enc.to_agent_action(agent, actions[row], masks[row])
            got = actions_map.value(int(k), executed[row])
            assert_same(got, want, f"{name} row {row}")
            np.testing.assert_array_equal(encodings[row], enc.encode_action(agent, want))


def test_vec_env_contract():
    vec_env = make_sequential_vec_env(lambda: ToyEnv(n_agents=2, episode_length=2), n_envs=2, seed=0)
    obs = vec_env.reset()
    assert obs.shape == (2, *vec_env.observation_space.shape) and obs.dtype == np.float32
    assert vec_env.observation_space.contains(obs[0])
    vec_env.step_async(np.array([0, 1]))
    obs, rewards, dones, infos = vec_env.step_wait()
    assert rewards.dtype == np.float32 and dones.dtype == bool and len(infos) == 2
    for _ in range(3):
        obs, rewards, dones, infos = vec_env.step(np.array([0, 1]))
    assert dones.all()
    assert infos[0]["episode"]["r"] == pytest.approx(1.0 + 2.0) and infos[0]["episode"]["l"] == 4
    assert vec_env.observation_space.contains(infos[0]["terminal_observation"])
    assert vec_env.reset_infos[0]["acting_agent"] == "a0"
    assert vec_env.env_is_wrapped(Monitor) == [True, True]
    assert vec_env.get_attr("t", indices=[1]) == [0]  # the PettingZoo env's attribute, after auto-reset
    vec_env.set_attr("truncate", True)
    assert vec_env.get_attr("truncate") == [True, True]
    assert vec_env.env_method("render") == ["t=0", "t=0"]
    assert vec_env.action_masks().shape == (2, 3)
    assert vec_env.has_attr("action_masks")  # what sb3-contrib's MaskablePPO checks
    np.testing.assert_array_equal(vec_env.get_attr("action_masks")[1](), vec_env.action_masks()[1])
    vec_env.close()
    assert vec_env.get_attr("closed") == [True, True]


def test_seeding_resets_the_random_order_generators():
    def orders(seed):
        vec_env = make_sequential_vec_env(
            lambda: ToyEnv(episode_length=50), n_envs=2, seed=seed, wrapper_kwargs={"order": "random"}
        )
        vec_env.reset()
        seen = []
        for _ in range(30):
            seen.append(tuple(vec_env.get_attr("acting_agent")))
            vec_env.step(np.zeros(2, dtype=np.int64))
        return seen

    assert orders(4) == orders(4)
    assert orders(4) != orders(5)


def test_errors():
    vec_env = make_sequential_vec_env(ToyEnv, n_envs=2, seed=0)
    with pytest.raises(RuntimeError, match="reset"):
        vec_env.step(np.zeros(2, dtype=np.int64))
    vec_env.reset()
    with pytest.raises(ValueError, match="outside the sequential env's action space"):
        vec_env.step(np.array([0, 3]))
    with pytest.raises(ValueError, match="no `state_space`"):
        SequentialVecEnv([ToyEnv], include_state=True)
    nan_reward = lambda: ToyEnv(reward_fn=lambda t, a: {"a0": float("nan"), "a1": 0.0, "a2": 0.0})  # noqa: E731
    vec_env = SequentialVecEnv([nan_reward])
    vec_env.reset()
    vec_env.step(np.array([0]))
    vec_env.step(np.array([0]))
    with pytest.raises(ValueError, match=r"'a0' received a non-finite reward \(nan\) at real env step 1"):
        vec_env.step(np.array([0]))


@pytest.mark.parametrize(
    "workers",
    [
        {"n_workers": 2},
        {"n_workers": 1, "main_envs": 1},
        {"n_workers": 2, "main_envs": 2},
        {"n_workers": 1, "main_envs": 1, "spin_s": 0.005},
    ],
    ids=["2-workers", "1-worker+main", "2-workers+main", "1-worker+main-spinning"],
)
def test_subprocess_workers_give_the_same_trajectories(workers):
    toy = TOYS["departures"]
    rng = np.random.default_rng(0)
    single = make_sequential_vec_env(toy, n_envs=3, seed=2, wrapper_kwargs={"order": "random"})
    multi = make_sequential_vec_env(
        toy,
        n_envs=3,
        seed=2,
        wrapper_kwargs={"order": "random"},
        vec_env_kwargs={**workers, "start_method": "fork"},
    )
    try:
        assert_same(single.reset(), multi.reset())
        for t in range(40):
            actions = rng.integers(0, 3, 3)
            got, want = multi.step(actions), single.step(actions)
            for x, y in zip(got[:3], want[:3], strict=True):
                assert_same(x, y, f"step {t}")
            assert_same(without_time(got[3]), without_time(want[3]), f"step {t} infos")
        assert multi.get_attr("real_steps") == single.get_attr("real_steps")
        assert multi.get_attr("t") == single.get_attr("t")
        assert multi.env_method("render", indices=[2]) == single.env_method("render", indices=[2])
    finally:
        multi.close()


@pytest.mark.parametrize("env_id", ["matrix-markov", "toy-departures"])
def test_ppo_on_both_paths_gives_identical_policies(env_id):
    from stable_baselines3 import PPO

    env_fn = TOYS["departures"] if env_id == "toy-departures" else (lambda: make(env_id))
    models = []
    for cls in [None, DummyVecEnv]:
        vec_env = make_sequential_vec_env(env_fn, n_envs=3, seed=0, vec_env_cls=cls, wrapper_kwargs={"order": "random"})
        model = PPO("MlpPolicy", vec_env, n_steps=16, batch_size=24, n_epochs=2, seed=0, device="cpu")
        model.learn(96)
        models.append(model)
    batched, reference = models
    np.testing.assert_array_equal(batched.rollout_buffer.actions, reference.rollout_buffer.actions)
    np.testing.assert_array_equal(batched.rollout_buffer.observations, reference.rollout_buffer.observations)
    for (name, p), (_, q) in zip(
        batched.policy.state_dict().items(), reference.policy.state_dict().items(), strict=True
    ):
        assert th_equal(p, q), name
    assert [e["r"] for e in batched.ep_info_buffer] == [e["r"] for e in reference.ep_info_buffer]


def th_equal(p, q):
    return bool((p == q).all())


def test_workers_on_simple_spread_give_the_same_trajectories():
    """Float32 Box observations travel as one array per message (the packed wire format)."""
    mpe2 = pytest.importorskip("mpe2.simple_spread_v3")
    env_fn = lambda: mpe2.parallel_env(N=3, max_cycles=5)  # noqa: E731
    rng = np.random.default_rng(0)
    single = make_sequential_vec_env(env_fn, n_envs=4, seed=0)
    multi = make_sequential_vec_env(
        env_fn, n_envs=4, seed=0, vec_env_kwargs={"n_workers": 1, "main_envs": 2, "start_method": "fork"}
    )
    try:
        assert_same(single.reset(), multi.reset())
        for t in range(3 * 12):  # past two episode ends (terminal observations, auto-reset)
            actions = rng.integers(0, 5, 4)
            got, want = multi.step(actions), single.step(actions)
            for x, y in zip(got[:3], want[:3], strict=True):
                assert_same(x, y, f"step {t}")
            assert_same(without_time(got[3]), without_time(want[3]), f"step {t} infos")
    finally:
        multi.close()


def test_main_envs_needs_workers_and_leaves_the_workers_some():
    with pytest.raises(ValueError, match="main_envs and spin_s need worker processes"):
        SequentialVecEnv([TOYS["departures"]] * 2, main_envs=1)
    with pytest.raises(ValueError, match=r"main_envs must be in \[0, 1\]"):
        SequentialVecEnv([TOYS["departures"]] * 2, n_workers=1, main_envs=2, start_method="fork")
    with pytest.raises(ValueError, match="main_envs and spin_s need worker processes"):
        SequentialVecEnv([TOYS["departures"]] * 2, spin_s=0.01)
    with pytest.raises(ValueError, match="spin_s must be >= 0"):
        SequentialVecEnv([TOYS["departures"]] * 2, n_workers=1, spin_s=-1.0, start_method="fork")


def test_an_error_in_a_worker_reaches_the_main_process():
    def boom(t, actions):
        if t == 2:
            raise ZeroDivisionError("env failed at t=2")
        return dict.fromkeys(actions, 1.0)

    vec_env = SequentialVecEnv([lambda: ToyEnv(reward_fn=boom)] * 2, n_workers=2, start_method="fork")
    try:
        vec_env.reset()
        for _ in range(3):
            vec_env.step(np.zeros(2, dtype=np.int64))
        with pytest.raises(ZeroDivisionError, match="t=2"):
            for _ in range(3):
                vec_env.step(np.zeros(2, dtype=np.int64))
    finally:
        vec_env.close()
