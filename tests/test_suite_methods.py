"""The suite's methods (benchmarks/suite/methods.py): what each trains, and its label."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks.suite import methods
from benchmarks.suite.methods import experiment, method_label
from benchmarks.suite.tasks import TASKS

VARIANTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "long_variants"


@pytest.fixture
def config():
    """Set the suite's ``--conf`` for one test and put seqmarl's zoo_configs back after it."""
    yield methods.use_config
    methods.use_config(None)


def test_t_ppo_as_shipped_is_named_by_what_the_entry_adds_and_the_papers_takes_it_out():
    rware = TASKS["rware"]
    assert method_label("tppo", rware) == "T-PPO + individual credit, no agent id"
    assert method_label("tppo-paper", rware) == "T-PPO (paper)"
    shipped = experiment("tppo", rware).config.raw
    paper = experiment("tppo-paper", rware).config.raw
    assert str(shipped["rollout_buffer_class"]).endswith("IndividualCreditRolloutBuffer")
    assert shipped["agent_id"] is False
    assert paper["rollout_buffer_class"] is None and paper["agent_id"] is True
    # everything else is the same entry
    differ = {key for key in shipped.keys() | paper.keys() if shipped.get(key) != paper.get(key)}
    taken_out = {"rollout_buffer_class", "rollout_buffer_kwargs", "agent_id", "share_actions", "order", "include_state"}
    assert differ <= taken_out


def test_the_long_rware_runs_yaml_trains_the_shipped_entry(config):
    """The long RWARE T-PPO seeds ran with ``long_variants/rware_individual_credit_no_id.yml`` (their
    recorded fingerprint is that file's): it must train what the zoo entry trains. ``n_timesteps`` is
    replaced by the task's budget and ``distill`` is read by the ``distilled`` method only."""
    task = TASKS["rware-2m"]
    shipped = experiment("tppo", task).config
    config(VARIANTS / "rware_individual_credit_no_id.yml")
    variant = experiment("tppo", task).config
    assert method_label("tppo", task) == "T-PPO + individual credit, no agent id"
    trained = ("algo_class", "model_kwargs", "n_envs", "env_kwargs", "options", "parallel_wrappers", "eval_stochastic")
    for name in trained:
        assert getattr(variant, name) == getattr(shipped, name), name
    assert [type(c) for c in variant.callbacks] == [type(c) for c in shipped.callbacks]  # the buffer's callback
    assert shipped.model_kwargs["learning_rate"] == 5.0e-4  # constant: no schedule that n_timesteps would stretch


def test_the_entry_as_it_was_is_the_papers_t_ppo(config):
    """``long_variants/rware_paper_tppo.yml`` (the recurrent runs' entry, the RWARE entry before it moved
    to individual credit) trains what ``tppo-paper`` trains on the shipped entry."""
    task = TASKS["rware-2m"]
    paper = experiment("tppo-paper", task).config
    config(VARIANTS / "rware_paper_tppo.yml")
    before = experiment("tppo", task).config
    assert method_label("tppo", task) == "T-PPO"  # nothing added to the paper's
    assert {k: v for k, v in paper.model_kwargs.items() if v is not None} == before.model_kwargs
    assert before.options == paper.options and before.callbacks == [] == paper.callbacks
