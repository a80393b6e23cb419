"""The action rules (:mod:`seqmarl.sequential.actions`): common space, masks, the mod-k rule, slot codes."""

import numpy as np
import pytest
from gymnasium import spaces

from seqmarl import SequentialEnv
from seqmarl.sequential.actions import ActionRules
from tests.helpers import TOYS, random_actions

AGENTS = ["a", "b", "c"]


def make_rules(action_spaces=None):
    return ActionRules(AGENTS, action_spaces or {a: spaces.Discrete(3) for a in AGENTS})


def test_heterogeneous_discrete_actions_mask_and_rule():
    rules = make_rules({"a": spaces.Discrete(2), "b": spaces.Discrete(5), "c": spaces.Discrete(3, start=1)})
    assert rules.space == spaces.Discrete(5)
    np.testing.assert_array_equal(rules.mask(rules.index["a"]), [1, 1, 0, 0, 0])
    # out of range: the (choice mod k)-th valid action
    assert [int(rules.to_agent_action("a", x)) for x in range(5)] == [0, 1, 0, 1, 0]
    # Discrete(start=1): index 0 is action 1
    assert [int(rules.to_agent_action("c", x)) for x in range(5)] == [1, 2, 3, 1, 2]
    np.testing.assert_array_equal(rules.encode_action("c", 3), [0, 0, 1, 0, 0])
    # env mask merged: b may only use 1 and 3
    mask = rules.mask(rules.index["b"], np.array([0, 1, 0, 1, 0], bool))
    np.testing.assert_array_equal(mask, [0, 1, 0, 1, 0])
    assert [int(rules.to_agent_action("b", x, mask)) for x in range(5)] == [1, 1, 1, 3, 1]


def test_mask_without_valid_action_is_an_error():
    rules = make_rules()
    with pytest.raises(ValueError, match="allows no action"):
        rules.mask(rules.index["a"], np.zeros(3, bool))
    with pytest.raises(ValueError, match="has 2 entries"):
        rules.mask(rules.index["a"], np.ones(2, bool))


def test_multidiscrete_actions():
    rules = make_rules({a: spaces.MultiDiscrete([2, 3]) for a in AGENTS})
    assert rules.space == spaces.MultiDiscrete([2, 3])
    np.testing.assert_array_equal(rules.encode_action("a", np.array([1, 2])), [0, 1, 0, 0, 1])
    np.testing.assert_array_equal(rules.to_agent_action("a", np.array([1, 0])), [1, 0])


def test_box_actions_are_rescaled_and_padded():
    rules = make_rules(
        {
            "a": spaces.Box(0.0, 10.0, (2,), np.float32),
            "b": spaces.Box(-1.0, 1.0, (3,), np.float32),
            "c": spaces.Box(np.array([-2.0]), np.array([2.0]), dtype=np.float32),
        }
    )
    assert rules.space == spaces.Box(-1, 1, (3,), np.float32)
    executed = rules.to_agent_action("a", np.array([-1.0, 0.5, 0.9], np.float32))
    np.testing.assert_allclose(executed, [0.0, 7.5])
    # the encoding is the normalized action (back in [-1, 1]), padded with zeros
    np.testing.assert_allclose(rules.encode_action("a", executed), [-1.0, 0.5, 0.0])
    np.testing.assert_allclose(rules.to_agent_action("c", np.array([0.5, 1, 1], np.float32)), [1.0])
    assert rules.mask(rules.index["a"]).size == 0


@pytest.mark.parametrize(
    "action",
    [5, -1, 1.5, np.array([1, 1])],
)
def test_action_outside_common_space_raises(action):
    rules = make_rules({"a": spaces.Discrete(2), "b": spaces.Discrete(5), "c": spaces.Discrete(3)})
    with pytest.raises(ValueError, match="outside the sequential env's action space"):
        rules.to_agent_action("a", action)


def test_box_action_out_of_bounds_raises():
    rules = make_rules({a: spaces.Box(-1, 1, (2,), np.float32) for a in AGENTS})
    with pytest.raises(ValueError, match="outside"):
        rules.to_agent_action("a", np.array([1.5, 0.0], np.float32))
    with pytest.raises(ValueError, match="outside"):
        rules.to_agent_action("a", np.array([np.nan, 0.0], np.float32))


def test_mixed_action_kinds_rejected():
    with pytest.raises(ValueError, match="mix action space types"):
        make_rules({"a": spaces.Discrete(2), "b": spaces.Box(-1, 1, (2,)), "c": spaces.Discrete(2)})


@pytest.mark.parametrize(
    "space",
    [
        spaces.Tuple([spaces.Discrete(2), spaces.Discrete(2)]),
        spaces.Dict({"x": spaces.Discrete(2)}),
        spaces.Box(-1, 1, (2, 2)),
        spaces.MultiBinary(3),
    ],
)
def test_unsupported_action_spaces_rejected(space):
    with pytest.raises(TypeError, match="unsupported action space"):
        make_rules({a: space for a in AGENTS})


@pytest.mark.parametrize("name", ["box", "multidiscrete", "masks_in_infos"])
def test_a_batch_of_rows_maps_each_row_as_a_batch_of_one(name):
    rules = SequentialEnv(TOYS[name]()).encoder.actions
    rng = np.random.default_rng(0)
    acting = rng.integers(0, len(rules.agents), 64)
    actions = random_actions(rules.space, 64, rng)
    masks = rules.default_masks[acting].copy()
    if name == "masks_in_infos":  # exercise the (choice mod k) rule on forbidden choices
        masks[:, 1] = False
        masks[:, 0] = True
    executed, codes = rules.to_agent(acting, actions, masks)
    for row, k in enumerate(acting):
        agent = rules.agents[k]
        want = rules.to_agent_action(agent, actions[row], masks[row])
        got = rules.value(int(k), executed[row])
        assert type(got) is type(want) and np.asarray(got).dtype == np.asarray(want).dtype
        np.testing.assert_array_equal(got, want, err_msg=f"{name} row {row}")
        np.testing.assert_array_equal(codes[row], rules.encode_action(agent, want))
    # every agent's action of a round at once (the round engine keeps them per agent)
    per_agent = np.zeros((64, len(rules.agents), executed.shape[1]), dtype=executed.dtype)
    per_agent[np.arange(64), acting] = executed
    values = rules.values(per_agent)
    if values is not None:  # one array for all rows when every agent's action has one shape and dtype
        for row, k in enumerate(acting):
            want = rules.value(int(k), executed[row])
            np.testing.assert_array_equal(values[row, k], want)
            assert values[row, k].dtype == np.asarray(want).dtype
