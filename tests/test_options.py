"""SequentialOptions: the five options, validated once, round-tripping through YAML and JSON."""

import json

import numpy as np
import pytest
import yaml

from seqmarl import SequentialEnv, SequentialOptions
from tests.helpers import ToyEnv, first_actions, max_reward, reverse_order


def test_defaults_and_keys():
    options = SequentialOptions()
    assert SequentialOptions.keys() == (
        "order",
        "team_reward",
        "include_state",
        "observation_mode",
        "share_actions",
        "learners",
        "others",
        "agent_id",
    )
    assert options.to_dict() == {
        "order": "fixed",
        "team_reward": "mean",
        "include_state": False,
        "observation_mode": "flat",
        "share_actions": True,
        "learners": None,
        "others": "random",
        "agent_id": True,
    }


@pytest.mark.parametrize(
    "options",
    [
        SequentialOptions(),
        SequentialOptions(order="random", team_reward="sum", include_state=True, observation_mode="dict"),
        SequentialOptions(order=reverse_order, team_reward=max_reward, share_actions=False),
        SequentialOptions(learners=("a0", "a2"), others=first_actions),
    ],
)
def test_round_trip_through_yaml_and_json(options):
    data = options.to_dict()
    assert SequentialOptions.from_dict(yaml.safe_load(yaml.safe_dump(data))) == options
    assert SequentialOptions.from_dict(json.loads(json.dumps(data))) == options


def test_callables_are_stored_by_import_path():
    data = SequentialOptions(order=reverse_order, team_reward=max_reward).to_dict()
    assert data["order"] == "tests.helpers:reverse_order"
    assert data["team_reward"] == "tests.helpers:max_reward"
    restored = SequentialOptions.from_dict(data)
    assert restored.order is reverse_order and restored.team_reward is max_reward


def test_callables_that_cannot_be_named_are_refused_with_the_fix():
    def local(live, rng):
        return live

    for order in (lambda live, rng: live, local):
        with pytest.raises(ValueError, match="cannot be saved: only functions and classes defined at the top level"):
            SequentialOptions(order=order).to_dict()


@pytest.mark.parametrize(
    "data, error, match",
    [
        ({"order": "alphabetical"}, ValueError, "order must be 'fixed', 'random' or a callable"),
        ({"order": "no_such_module:fn"}, ValueError, "cannot be imported"),
        ({"team_reward": "median"}, ValueError, "team_reward must be 'mean', 'sum' or a callable"),
        ({"observation_mode": "image"}, ValueError, "observation_mode must be 'flat' or 'dict'"),
        ({"include_state": "yes"}, TypeError, "include_state must be True or False"),
        ({"share_actions": 1}, TypeError, "share_actions must be True or False"),
        ({"ordr": "random"}, ValueError, r"Unknown sequential options \['ordr'\]"),
    ],
)
def test_bad_values_are_refused_naming_the_option(data, error, match):
    with pytest.raises(error, match=match):
        SequentialOptions.from_dict(data)


def test_build_takes_an_object_a_mapping_or_keywords_but_not_two_of_them():
    options = SequentialOptions(order="random")
    assert SequentialOptions.build(options) is options
    assert SequentialOptions.build({"order": "random"}) == options
    assert SequentialOptions.build(order="random") == options
    assert SequentialOptions.build() == SequentialOptions()
    with pytest.raises(ValueError, match="given twice"):
        SequentialOptions.build(options, order="fixed")


def test_the_env_takes_an_options_object_or_the_keywords():
    by_object = SequentialEnv(ToyEnv(), SequentialOptions(order="random", share_actions=False))
    by_keywords = SequentialEnv(ToyEnv(), order="random", share_actions=False)
    assert by_object.options == by_keywords.options
    assert by_object.observation_space == by_keywords.observation_space
    with pytest.raises(ValueError, match="given twice"):
        SequentialEnv(ToyEnv(), SequentialOptions(), order="random")


def test_draw_order_checks_the_callables_result():
    rng = np.random.default_rng(0)
    assert SequentialOptions(order=reverse_order).draw_order(["a", "b"], rng) == ["b", "a"]
    with pytest.raises(ValueError, match="returned None, which is not a permutation"):
        SequentialOptions(order=lambda live, rng: None).draw_order(["a", "b"], rng)
    with pytest.raises(ValueError, match="not a permutation"):
        SequentialOptions(order=lambda live, rng: ["a", "a"]).draw_order(["a", "b"], rng)
    with pytest.raises(ValueError, match="not a permutation"):
        SequentialOptions(order=lambda live, rng: [1, "a"]).draw_order(["a", "b"], rng)


def test_checked_team_reward_refuses_non_finite_values():
    options = SequentialOptions(team_reward="sum")
    assert options.checked_team_reward({"a": 1.0, "b": 2.5}, 1) == 3.5
    assert SequentialOptions().checked_team_reward({"a": 1.0, "b": 2.0}, 1) == 1.5
    with pytest.raises(ValueError, match=r"Agent 'b' received a non-finite reward \(inf\) at real env step 7"):
        options.checked_team_reward({"a": 1.0, "b": float("inf")}, 7)
    with pytest.raises(ValueError, match="team reward function returned nan"):
        SequentialOptions(team_reward=lambda r: float("nan")).checked_team_reward({"a": 1.0}, 1)
