"""T-DQN / T-QR-DQN with action masks (seqmarl.algos.masked_dqn): no invalid choice when acting,
exploring or warming up; the target's max over valid next actions; the paper's optima; save/load;
the zoo's and the suite's masked DQN."""

import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecEnvWrapper
from stable_baselines3.dqn.policies import DQNPolicy

from seqmarl import JointPolicy, SequentialEnv, make_sequential_vec_env
from seqmarl.algos import (
    MaskableDictReplayBuffer,
    MaskableDQN,
    MaskableDQNPolicy,
    MaskableQRDQN,
    MaskableQRDQNPolicy,
    MaskableReplayBuffer,
)
from seqmarl.algos.masked_dqn import MaskableReplayBufferSamples
from seqmarl.envs import make
from seqmarl.zoo.experiment import Experiment
from seqmarl.zoo.hyperparams import load_config
from tests.helpers import TOYS, ToyEnv

ALGOS = [MaskableDQN, MaskableQRDQN]
SMALL = {MaskableDQN: {}, MaskableQRDQN: {"policy_kwargs": {"n_quantiles": 5}}}
MASKED_ENVS = {
    "matrix-hetero": lambda: make("matrix-hetero"),  # player_0: 3 of the common 5 actions
    "masks_in_infos": TOYS["masks_in_infos"],  # env masks that change every step
    "masks_in_obs": TOYS["masks_in_obs"],  # Dict(observation, action_mask) observations
}


class ChoiceRecorder(VecEnvWrapper):
    """Checks every chosen action against the acting agent's mask before the env maps it (c mod k)."""

    def __init__(self, venv):
        super().__init__(venv)
        self.choices, self.invalid = 0, 0
        self.by_mask: dict[tuple[bool, ...], set[int]] = {}

    def reset(self):
        return self.venv.reset()

    def step_async(self, actions):
        masks = np.stack(self.venv.env_method("action_masks"))
        chosen = np.asarray(actions).reshape(-1)
        self.choices += len(chosen)
        self.invalid += int(np.count_nonzero(~masks[np.arange(len(chosen)), chosen]))
        for mask, action in zip(masks, chosen, strict=True):
            self.by_mask.setdefault(tuple(bool(m) for m in mask), set()).add(int(action))
        self.venv.step_async(actions)

    def step_wait(self):
        return self.venv.step_wait()


def recorded_run(algo, env_name, eps, learning_starts, steps=200, **kwargs):
    env = ChoiceRecorder(make_sequential_vec_env(MASKED_ENVS[env_name], n_envs=2, seed=0))
    model = algo(
        "MlpPolicy",
        env,
        learning_starts=learning_starts,
        exploration_initial_eps=eps,
        exploration_final_eps=eps,
        buffer_size=500,
        batch_size=16,
        train_freq=1,
        seed=0,
        device="cpu",
        **{**SMALL.get(algo, {}), **kwargs},
    )
    model.learn(steps)
    return env, model


@pytest.mark.parametrize("algo", ALGOS, ids=lambda a: a.__name__)
@pytest.mark.parametrize("env_name", list(MASKED_ENVS))
@pytest.mark.parametrize(
    "eps, learning_starts", [(1.0, 60), (0.0, 0)], ids=["warm-up and eps=1", "greedy from an untrained net"]
)
def test_no_invalid_action_is_ever_chosen(algo, env_name, eps, learning_starts):
    env, _ = recorded_run(algo, env_name, eps, learning_starts)
    assert env.choices >= 200
    assert env.invalid == 0
    if eps == 1.0:  # the random draws cover the valid actions, not one of them
        for mask, chosen in env.by_mask.items():
            if sum(mask) > 1:
                assert len(chosen) > 1, (mask, chosen)


def test_plain_dqn_chooses_invalid_actions_where_the_masked_one_does_not():
    # the recorder sees invalid choices: with SB3's DQN the env's c-mod-k rule has to repair them
    env, _ = recorded_run(DQN, "matrix-hetero", 1.0, 0)
    assert env.invalid > 0


@pytest.mark.parametrize("algo", ALGOS, ids=lambda a: a.__name__)
def test_predict_respects_masks_when_exploring_and_when_greedy(algo):
    env = SequentialEnv(make("matrix-hetero"))
    model = algo("MlpPolicy", env, seed=0, device="cpu", **SMALL[algo])
    obs, _ = env.reset(seed=0)
    observations = np.repeat(obs[None], 64, axis=0)
    masks = np.zeros((64, 5), dtype=bool)
    masks[np.arange(64), np.arange(64) % 5] = True  # one valid action per row: the only right answer
    masks[::2, 2] = True
    model.exploration_rate = 1.0
    sampled, _ = model.predict(observations, action_masks=masks)
    assert masks[np.arange(64), sampled].all()
    greedy, _ = model.predict(observations, deterministic=True, action_masks=masks)
    assert masks[np.arange(64), greedy].all()
    np.testing.assert_array_equal(greedy[1::2], np.arange(1, 64, 2) % 5)  # the one valid action
    single, _ = model.predict(obs, deterministic=True, action_masks=np.array([0, 0, 0, 1, 0], dtype=bool))
    assert single.shape == () and int(single) == 3


def test_the_buffer_keeps_each_transitions_next_state_masks():
    buffer = MaskableReplayBuffer(20, spaces.Box(-np.inf, np.inf, (1,)), spaces.Discrete(4), "cpu", n_envs=2)
    masks_of = {}
    rng = np.random.default_rng(0)
    for t in range(8):
        masks = rng.random((2, 4)) < 0.5
        masks[:, 0] = True
        buffer.set_next_action_masks(masks)
        buffer.add(
            np.array([[t], [100 + t]]), np.array([[t], [100 + t]]), np.zeros(2), np.zeros(2), np.zeros(2), [{}, {}]
        )
        masks_of[t], masks_of[100 + t] = masks[0], masks[1]
    samples = buffer.sample(200)
    assert isinstance(samples, MaskableReplayBufferSamples) and samples.next_action_masks.dtype == th.bool
    # the env index SB3 draws per sample is the masks' too: each next state has its own mask
    keys = samples.next_observations[:, 0].int().tolist()
    for key, mask in zip(keys, samples.next_action_masks.numpy(), strict=True):
        np.testing.assert_array_equal(mask, masks_of[key])
    assert len(set(keys)) > 8  # both copies were sampled
    copy = pickle.loads(pickle.dumps(buffer))  # save_replay_buffer / load_replay_buffer
    assert type(copy) is MaskableReplayBuffer
    np.testing.assert_array_equal(copy.next_action_masks, buffer.next_action_masks)
    with pytest.raises(RuntimeError, match="set_next_action_masks"):
        buffer.add(np.zeros((2, 1)), np.zeros((2, 1)), np.zeros(2), np.zeros(2), np.zeros(2), [{}, {}])
    with pytest.raises(ValueError, match=r"\(n_envs, n_actions\)"):
        buffer.set_next_action_masks(np.ones((2, 3), dtype=bool))


def truncated_masked_toy() -> ToyEnv:
    """Episodes of 3 real steps cut by a time limit; a0's mask at the last state (t = 3) is not the
    reset state's (t = 0): [1, 1] against [0, 1]."""
    return ToyEnv(
        action_spaces={"a0": spaces.Discrete(2), "a1": spaces.Discrete(4), "a2": spaces.Discrete(4)},
        mask_fn=lambda agent, t: [1, t % 2, 1, 0] if agent != "a0" else [t % 2, 1],
        truncate=True,
        episode_length=3,
    )


def test_the_env_hands_over_the_terminal_states_mask():
    venv = make_sequential_vec_env(truncated_masked_toy, n_envs=1, seed=0)
    venv.reset()
    for sub_step in range(9):  # 3 real steps of 3 agents
        _, _, dones, infos = venv.step(np.zeros(1, dtype=np.int64))
        assert dones[0] == (sub_step == 8) and ("terminal_action_mask" in infos[0]) == (sub_step == 8)
    assert infos[0]["TimeLimit.truncated"]
    # a0 acts first in the final observation: its mask at t = 3, in the common 4-action space
    np.testing.assert_array_equal(infos[0]["terminal_action_mask"], [True, True, False, False])
    np.testing.assert_array_equal(venv.action_masks()[0], [False, True, False, False])  # reset: t = 0
    single = SequentialEnv(truncated_masked_toy())
    single.reset(seed=0)
    for _ in range(9):
        *_, truncated, info = single.step(0)
    assert truncated
    np.testing.assert_array_equal(info["terminal_action_mask"], [True, True, False, False])
    box = SequentialEnv(TOYS["box"]())  # Box actions: no mask to hand over
    box.reset(seed=0)
    terminated = truncated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = box.step(box.action_space.sample())
    assert "terminal_action_mask" not in info


def test_a_truncated_transition_keeps_the_terminal_states_mask():
    venv = make_sequential_vec_env(truncated_masked_toy, n_envs=2, seed=0)
    model = MaskableDQN("MlpPolicy", venv, learning_starts=10_000, buffer_size=100, seed=0)
    model.learn(36)  # 2 episodes per copy, warm-up only
    buffer = model.replay_buffer
    assert isinstance(buffer, MaskableReplayBuffer)
    ends = np.flatnonzero(buffer.dones[: buffer.pos, 0] + buffer.timeouts[: buffer.pos, 0])
    assert len(ends) == 2 and buffer.timeouts[ends, 0].all()  # SB3 bootstraps them (handle_timeout_termination)
    for row in ends:
        np.testing.assert_array_equal(buffer.next_action_masks[row], [[True, True, False, False]] * 2)
    # the sub-step before an end: its next state is the last round's third agent at t = 2
    np.testing.assert_array_equal(buffer.next_action_masks[ends[0] - 1], [[True, False, True, False]] * 2)


def test_dict_observations_build_the_dict_buffer():
    space = spaces.Dict({"a": spaces.Box(-1, 1, (2,)), "b": spaces.Box(-1, 1, (1,))})
    buffer = MaskableReplayBuffer(10, space, spaces.Discrete(3), "cpu")
    assert type(buffer) is MaskableDictReplayBuffer
    buffer.set_next_action_masks(np.array([[True, False, True]]))
    obs = {"a": np.zeros((1, 2)), "b": np.ones((1, 1))}
    buffer.add(obs, obs, np.zeros(1), np.zeros(1), np.zeros(1), [{}])
    samples = buffer.sample(4)
    assert samples.next_action_masks.tolist() == [[True, False, True]] * 4


class FixedValues(th.nn.Module):
    """A target network whose values are fixed, the same for every next observation."""

    def __init__(self, values):
        super().__init__()
        self.values = values

    def forward(self, observations):
        return self.values.expand(len(observations), *self.values.shape[1:])


def hand_made_batch(masks):
    n = len(masks)
    return MaskableReplayBufferSamples(
        observations=th.zeros((n, 1)),
        actions=th.zeros((n, 1), dtype=th.long),
        next_observations=th.zeros((n, 1)),
        dones=th.zeros((n, 1)),
        rewards=th.zeros((n, 1)),
        next_action_masks=th.tensor(masks, dtype=th.bool),
    )


def test_the_dqn_target_max_ignores_invalid_next_actions():
    model = MaskableDQN("MlpPolicy", SequentialEnv(make("matrix-hetero")), seed=0, device="cpu")
    model.q_net_target = FixedValues(th.tensor([[1.0, 3.0, 2.0, 50.0, 100.0]]))  # padded actions valued highest
    batch = hand_made_batch([[1, 1, 1, 0, 0], [1, 1, 1, 1, 1], [1, 0, 0, 0, 0], [0, 0, 1, 1, 0]])
    assert model.next_values(batch).flatten().tolist() == [3.0, 100.0, 1.0, 50.0]


def test_the_qrdqn_target_takes_the_valid_action_of_largest_mean():
    env = SequentialEnv(make("matrix-hetero"))
    model = MaskableQRDQN("MlpPolicy", env, seed=0, device="cpu", **SMALL[MaskableQRDQN])
    quantiles = th.tensor([[[0.0, 1.0, 2.0, 30.0, 40.0], [2.0, 3.0, 1.0, 50.0, 60.0]]])  # (1, 2 quantiles, 5)
    model.quantile_net_target = FixedValues(quantiles)
    model.n_quantiles = 2
    batch = hand_made_batch([[1, 1, 1, 0, 0], [1, 0, 1, 0, 0], [0, 0, 0, 1, 1]])
    # means 1, 2, 1.5, 40, 50: the valid action of largest mean is 1, then 2, then 4
    assert model.next_values(batch).tolist() == [[1.0, 3.0], [2.0, 1.0], [40.0, 60.0]]


@pytest.mark.parametrize("algo", ALGOS, ids=lambda a: a.__name__)
def test_train_bootstraps_through_the_masked_target(algo, monkeypatch):
    _, model = recorded_run(algo, "matrix-hetero", 1.0, 0, steps=40)
    seen = []
    masked_target = model.next_values

    def spy(replay_data):
        seen.append(replay_data.next_action_masks)
        return masked_target(replay_data)

    monkeypatch.setattr(model, "next_values", spy)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.train(gradient_steps=3, batch_size=8)
    assert len(seen) == 3 and all(m.shape == (8, 5) for m in seen)
    assert not (~seen[0]).all(dim=1).any()  # every next state has a valid action
    assert any(not th.equal(a, b) for a, b in zip(before, model.policy.parameters(), strict=True))


def greedy_score(model, game_id):
    game = make(game_id)
    policy = JointPolicy(model, game)
    return float(game.score_deterministic(lambda obs: policy.predict(obs)).sum())


@pytest.mark.slow
@pytest.mark.parametrize(
    "algo, game, seed, real_steps",
    [
        (MaskableDQN, "matrix-hetero", 0, 1000),
        (MaskableDQN, "matrix-hetero", 1, 1000),
        (MaskableDQN, "matrix-table1", 0, 1000),
        (MaskableDQN, "matrix-table3", 0, 1000),
        (MaskableQRDQN, "matrix-hetero", 0, 2000),  # at 1,000 real steps still on the 8 of (2, 3)
    ],
    ids=lambda v: getattr(v, "__name__", str(v)),
)
def test_masked_t_dqn_still_finds_the_optimum(algo, game, seed, real_steps):
    """matrix-hetero's (0, 0) = 10, past its safer equilibria, with player_0's padded actions masked;
    the paper's Tables 1 and 3 (all actions valid: the masked DQN is DQN there)."""
    env = make_sequential_vec_env(lambda: make(game), n_envs=1, seed=seed)
    kwargs = {"policy_kwargs": {"n_quantiles": 10}} if algo is MaskableQRDQN else {}
    model = algo(
        "MlpPolicy",
        env,
        learning_starts=200,
        buffer_size=5000,
        target_update_interval=200,
        exploration_fraction=0.5,
        learning_rate=1e-3,
        seed=seed,
        device="cpu",
        **kwargs,
    )
    model.learn(2 * real_steps)  # 2 sub-steps per real step of the 2-player games
    assert greedy_score(model, game) == make(game).optimal_value()


@pytest.mark.parametrize("algo", ALGOS, ids=lambda a: a.__name__)
def test_save_load_round_trip(algo, tmp_path):
    env = SequentialEnv(make("matrix-hetero"))
    model = algo("MlpPolicy", env, learning_starts=20, buffer_size=200, seed=0, device="cpu", **SMALL[algo])
    model.learn(100)
    model.save(tmp_path / "model.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    loaded = algo.load(tmp_path / "model.zip", device="cpu")
    assert type(loaded.policy) is (MaskableDQNPolicy if algo is MaskableDQN else MaskableQRDQNPolicy)
    for a, b in zip(model.policy.parameters(), loaded.policy.parameters(), strict=True):
        assert th.equal(a, b)
    obs, _ = env.reset(seed=0)
    observations = np.repeat(obs[None], 5, axis=0)
    masks = np.eye(5, dtype=bool) | np.eye(5, k=1, dtype=bool)
    np.testing.assert_array_equal(
        model.predict(observations, deterministic=True, action_masks=masks)[0],
        loaded.predict(observations, deterministic=True, action_masks=masks)[0],
    )
    loaded.load_replay_buffer(tmp_path / "buffer.pkl")
    assert isinstance(loaded.replay_buffer, MaskableReplayBuffer)
    np.testing.assert_array_equal(loaded.replay_buffer.next_action_masks, model.replay_buffer.next_action_masks)
    JointPolicy(model, env).save(tmp_path / "joint.zip")  # the joint policy reloads its masked DQN
    joint = JointPolicy.load(tmp_path / "joint.zip")
    assert type(joint.model) is algo
    observations, _ = make("matrix-hetero").reset(seed=0)
    assert joint.predict(observations) == JointPolicy(model, env).predict(observations)


@pytest.mark.parametrize("algo, cls", [("dqn_mask", MaskableDQN), ("qrdqn_mask", MaskableQRDQN)])
def test_the_zoo_builds_the_masked_dqns(algo, cls):
    experiment = Experiment.resolve(algo, "matrix-hetero")
    vec_env = experiment.make_vec_env(seed=0)
    model = experiment.make_model(vec_env, seed=0)
    assert type(model) is cls and type(model.replay_buffer) is MaskableReplayBuffer
    # the same pieces named in YAML, as any class key
    overrides = {"replay_buffer_class": "seqmarl.algos.MaskableReplayBuffer"}
    named = Experiment.resolve(algo, "matrix-hetero", overrides=overrides)
    assert named.config.model_kwargs["replay_buffer_class"] is MaskableReplayBuffer
    smax = load_config(algo, "smax/3m", n_agents=3)  # the SMAX entry (read without JaxMARL)
    assert smax.algo_class is cls and smax.n_envs == 16


def test_the_suite_trains_t_dqn_with_masks_on_masked_tasks():
    from benchmarks.suite.methods import seqmarl_algo
    from benchmarks.suite.tasks import TASKS

    assert seqmarl_algo("tdqn", TASKS["smax-3m"])[0] == "dqn_mask"
    assert seqmarl_algo("tdqn", TASKS["lbf-2p"])[0] == "dqn"  # LBF gives no masks by default


def test_bad_inputs_are_refused_with_what_to_do():
    env = SequentialEnv(make("matrix-hetero"))
    with pytest.raises(ValueError, match="MaskableReplayBuffer"):
        MaskableDQN("MlpPolicy", env, replay_buffer_class=ReplayBuffer, device="cpu")
    with pytest.raises(ValueError, match="n_steps=1"):
        MaskableDQN("MlpPolicy", env, n_steps=3, device="cpu")
    with pytest.raises(TypeError, match="maskable policy"):
        MaskableDQN(DQNPolicy, env, device="cpu")
    model = MaskableDQN("MlpPolicy", env, device="cpu")
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="n_actions=5"):
        model.predict(obs, action_masks=np.ones(3, dtype=bool))
    with pytest.raises(ValueError, match="allows no action"):
        model.predict(obs, deterministic=True, action_masks=np.zeros(5, dtype=bool))
    unmasked = MaskableDQN("MlpPolicy", gym.make("CartPole-v1"), device="cpu")
    with pytest.raises(ValueError, match="action_masks"):
        unmasked.learn(10)
