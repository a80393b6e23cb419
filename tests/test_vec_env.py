"""SequentialVecEnv and make_sequential_vec_env: DummyVecEnv(Monitor(SequentialEnv)) as one batched VecEnv."""

import numpy as np
import pytest
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor, is_vecenv_wrapped

from seqmarl import SequentialEnv, SequentialVecEnv, make_sequential_vec_env
from seqmarl.envs import make
from tests.helpers import TOYS, ToyEnv, assert_same, random_actions, without_time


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
    assert isinstance(vec_env.unwrapped, SequentialVecEnv) and vec_env.num_envs == 3
    assert is_vecenv_wrapped(vec_env, VecMonitor)  # SB3's episode statistics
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


def test_options_are_forwarded():
    vec_env = make_sequential_vec_env(ToyEnv, n_envs=1, options={"order": "random", "share_actions": False})
    assert vec_env.get_attr("options")[0].order == "random"
    assert "slots" not in vec_env.get_attr("encoder")[0].layout
    with pytest.raises(TypeError, match="wrapper_kwargs"):  # not SB3's make_vec_env meaning, so not taken
        make_sequential_vec_env(ToyEnv, n_envs=1, wrapper_kwargs={"order": "random"})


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
    # SB3's monitor files: one per copy (Monitor) or one for the batch (VecMonitor), read by load_results
    expected = ["0.monitor.csv", "1.monitor.csv"] if vec_env_cls else ["monitor.csv"]
    assert sorted(p.name for p in (tmp_path / "monitor").iterdir()) == expected
    rows = []
    for name in expected:  # SB3's format: a JSON header line, then r,l,t
        lines = (tmp_path / "monitor" / name).read_text().splitlines()
        assert lines[0].startswith("#") and lines[1] == "r,l,t"
        rows += [line.split(",")[:2] for line in lines[2:]]
    assert sorted(rows) == [["1.0", "3"], ["1.0", "3"]]  # one episode per copy: team return 1, 3 sub-steps


def compare_step_by_step(env_fn, n_envs=3, n_steps=60, seed=3, **options):
    batched = make_sequential_vec_env(env_fn, n_envs=n_envs, seed=seed, options=options)
    reference = make_sequential_vec_env(env_fn, n_envs=n_envs, seed=seed, options=options, vec_env_cls=DummyVecEnv)
    assert isinstance(batched.unwrapped, SequentialVecEnv)
    assert batched.observation_space == reference.observation_space
    assert batched.action_space == reference.action_space
    assert_same(batched.reset(), reference.reset(), "reset obs")
    assert_same(batched.unwrapped.reset_infos, reference.reset_infos, "reset_infos")
    rng = np.random.default_rng(seed)
    n_done = 0
    for t in range(n_steps):
        if batched.unwrapped.encoder.actions.kind != "box":
            assert_same(batched.env_method("action_masks"), reference.env_method("action_masks"), f"masks {t}")
        actions = random_actions(batched.action_space, n_envs, rng)
        got, want = batched.step(actions), reference.step(actions)
        for name, x, y in zip(["obs", "rewards", "dones"], got[:3], want[:3], strict=False):
            assert_same(x, y, f"step {t} {name}")
        assert_same(without_time(got[3]), without_time(want[3]), f"step {t} infos")
        assert_same(batched.unwrapped.reset_infos, reference.reset_infos, f"step {t} reset_infos")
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


@pytest.mark.parametrize("name", sorted(TOYS))
def test_same_as_dummy_vec_env_on_toys(name):
    assert compare_step_by_step(TOYS[name], order="random") > 0


def test_same_as_dummy_vec_env_with_state_dict_observations_and_no_shared_actions():
    toy = lambda: ToyEnv(with_state=True, departures={"a0": 2}, episode_length=3)  # noqa: E731
    compare_step_by_step(toy, include_state=True, observation_mode="dict")
    compare_step_by_step(toy, share_actions=False, team_reward="sum")


def test_same_as_dummy_vec_env_on_simple_spread():
    pytest.importorskip("mpe2")
    assert compare_step_by_step(lambda: make("mpe2/simple_spread_v3", N=3, max_cycles=5), n_envs=4, n_steps=40) > 0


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
    assert vec_env.unwrapped.reset_infos[0]["acting_agent"] == "a0"
    assert is_vecenv_wrapped(vec_env, VecMonitor)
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
            lambda: ToyEnv(episode_length=50), n_envs=2, seed=seed, options={"order": "random"}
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


@pytest.mark.parametrize("n_workers", [0, 1])
@pytest.mark.parametrize(
    ("actions", "given"),
    [([0, 1], "2 actions"), ([0, 1, 2, 0], "4 actions"), (0, "a single action"), ([[0, 1, 2]], "1 action")],
    ids=["too-few", "too-many", "scalar", "one-row"],
)
def test_a_wrong_number_of_actions_says_the_expected_count_and_records_nothing(n_workers, actions, given):
    vec_env = SequentialVecEnv([ToyEnv] * 3, n_workers=n_workers, **({"start_method": "fork"} if n_workers else {}))
    try:
        vec_env.reset()
        for _ in range(2):  # the first 2 sub-steps of a round of 3
            vec_env.step(np.zeros(3, dtype=np.int64))
        before = vec_env.get_attr("acting_agent"), vec_env.action_masks().copy(), vec_env.real_steps.copy()
        observation = vec_env._engine.observe().copy()
        with pytest.raises(ValueError, match="one action per env copy") as error:
            vec_env.step(np.asarray(actions))
        message = str(error.value)
        assert "3 actions (num_envs=3)" in message and f"got {given}" in message, message
        assert "outside" not in message
        # nothing was recorded: the same sub-step, and the next correct step goes on from there
        assert (vec_env.get_attr("acting_agent"), vec_env.real_steps.tolist()) == (before[0], before[2].tolist())
        np.testing.assert_array_equal(vec_env.action_masks(), before[1])
        np.testing.assert_array_equal(vec_env._engine.observe(), observation)
        vec_env.step(np.zeros(3, dtype=np.int64))
        assert vec_env.real_steps.tolist() == [1, 1, 1]  # the 3rd sub-step of the 3 agents' round
    finally:
        vec_env.close()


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
    single = make_sequential_vec_env(toy, n_envs=3, seed=2, options={"order": "random"})
    multi = make_sequential_vec_env(
        toy,
        n_envs=3,
        seed=2,
        options={"order": "random"},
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
        vec_env = make_sequential_vec_env(env_fn, n_envs=3, seed=0, vec_env_cls=cls, options={"order": "random"})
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
    np.testing.assert_allclose(
        [e["r"] for e in batched.ep_info_buffer], [e["r"] for e in reference.ep_info_buffer], rtol=1e-6
    )


def th_equal(p, q):
    return bool((p == q).all())


def test_workers_on_simple_spread_give_the_same_trajectories():
    """Float32 Box observations travel as one array per message (the packed wire format)."""
    pytest.importorskip("mpe2")
    env_fn = lambda: make("mpe2/simple_spread_v3", N=3, max_cycles=5)  # noqa: E731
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
