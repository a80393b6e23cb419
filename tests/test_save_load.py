import numpy as np
import pytest
import torch as th
from sb3_contrib import QRDQN, MaskablePPO
from stable_baselines3 import DQN, PPO

from seqmarl import JointPolicy, SequentialEnv
from seqmarl.envs import make


@pytest.mark.parametrize("algo", [PPO, DQN, QRDQN, MaskablePPO], ids=lambda a: a.__name__)
def test_save_load_round_trip_keeps_parameters_and_actions(tmp_path, algo):
    env = SequentialEnv(make("matrix-multitask"))
    kwargs = {"n_steps": 32, "batch_size": 32} if algo in (PPO, MaskablePPO) else {"learning_starts": 10}
    if algo is QRDQN:
        kwargs["policy_kwargs"] = {"n_quantiles": 5}
    model = algo("MlpPolicy", env, seed=0, device="cpu", **kwargs)
    model.learn(64)
    path = tmp_path / "model.zip"
    model.save(path)
    loaded = algo.load(path, device="cpu")

    before = model.policy.state_dict()
    after = loaded.policy.state_dict()
    assert before.keys() == after.keys()
    for key in before:
        assert th.equal(before[key], after[key]), key

    game = make("matrix-multitask")
    original, restored = JointPolicy(model, game), JointPolicy(loaded, game)
    for task in range(10):
        obs = game.observation_for(task)
        assert original.predict(obs) == restored.predict(obs)
    np.testing.assert_array_equal(
        original.joint_action_probabilities(game.observation_for(3)),
        restored.joint_action_probabilities(game.observation_for(3)),
    )
