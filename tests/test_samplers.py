"""Every algorithm's search space yields YAML overrides that build a working model."""

import optuna
import pytest
import yaml

from seqmarl.zoo.experiment import Experiment
from seqmarl.zoo.hyperparams import ALGOS
from seqmarl.zoo.samplers import HYPERPARAMS_SAMPLER


def test_every_algorithm_has_a_search_space():
    assert set(HYPERPARAMS_SAMPLER) == set(ALGOS)


@pytest.mark.parametrize("algo", sorted(HYPERPARAMS_SAMPLER))
def test_sampled_settings_build_a_model(algo):
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for _ in range(4):
        trial = study.ask()
        sampled = HYPERPARAMS_SAMPLER[algo](trial, 3, 8, {"n_agents": 2, "n_timesteps": 2000})
        # YAML entry overrides: plain data that round-trips through a -conf file
        assert yaml.safe_load(yaml.safe_dump(sampled)) == sampled
        experiment = Experiment.resolve(algo, "matrix-climbing", overrides=sampled)
        vec_env = experiment.make_vec_env(seed=0)
        model = experiment.make_model(vec_env, seed=0)
        assert model.__class__ is ALGOS[algo]
        if "order" in sampled:
            assert vec_env.get_attr("options")[0].order == sampled["order"]
        study.tell(trial, 0.0)


@pytest.mark.parametrize("tau", [0.5, 0.9])
def test_the_sampled_critic_is_the_one_trained_even_over_an_entry_with_an_expectile_critic(tau):
    # matrix-climbing's entry names the expectile buffer at tau 0.97: a trial's tau must replace it
    sampler = optuna.samplers.PartialFixedSampler({"critic_tau": tau}, optuna.samplers.RandomSampler(seed=0))
    trial = optuna.create_study(sampler=sampler).ask()
    sampled = HYPERPARAMS_SAMPLER["ppo"](trial, 3, 8, {"n_agents": 2, "n_timesteps": 2000})
    experiment = Experiment.resolve("ppo", "matrix-climbing", overrides=sampled)
    vec_env = experiment.make_vec_env(seed=0)
    model = experiment.make_model(vec_env, seed=0)
    assert model.rollout_buffer.tau == tau
