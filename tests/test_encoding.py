import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from seqmarl import SequentialEncoder

AGENTS = ["a", "b", "c"]


def make_encoder(action_spaces=None, observation_spaces=None, **kwargs):
    observation_spaces = observation_spaces or {a: spaces.Box(-1, 1, (2,), np.float32) for a in AGENTS}
    action_spaces = action_spaces or {a: spaces.Discrete(3) for a in AGENTS}
    return SequentialEncoder(AGENTS, observation_spaces, action_spaces, **kwargs)


def test_flat_layout_and_bounds():
    enc = make_encoder()
    assert enc.layout == {"observation": slice(0, 2), "agent_id": slice(2, 5), "slots": slice(5, 17)}
    assert enc.slot_dim == 4  # acted flag + one-hot of 3 actions
    assert enc.observation_space == spaces.Box(
        np.array([-1, -1] + [0] * 15, np.float32), np.array([1, 1] + [1] * 15, np.float32)
    )


def test_encode_places_every_part():
    enc = make_encoder()
    slots = enc.empty_slots()
    slots[0, 0] = 1.0
    slots[0, 1:] = enc.actions.encode_action("a", 2)
    obs = enc.encode(np.array([0.5, -0.5]), acting=1, slots=slots)
    parts = enc.split(obs)
    np.testing.assert_array_equal(parts["observation"], [0.5, -0.5])
    np.testing.assert_array_equal(parts["agent_id"], [0, 1, 0])
    np.testing.assert_array_equal(parts["slots"][0], [1, 0, 0, 1])
    np.testing.assert_array_equal(parts["slots"][1:], 0)
    assert enc.observation_space.contains(obs)


def test_encode_batched_equals_single():
    enc = make_encoder()
    rng = np.random.default_rng(0)
    own = rng.uniform(-1, 1, (4, 2))
    slots = rng.integers(0, 2, (4, 3, 4)).astype(np.float32)
    acting = np.array([0, 2, 1, 0])
    batch = enc.encode(own, acting, slots)
    for i in range(4):
        np.testing.assert_array_equal(batch[i], enc.encode(own[i], int(acting[i]), slots[i]))


def test_split_works_on_torch_tensors():
    enc = make_encoder()
    obs = th.as_tensor(enc.encode(np.zeros((5, 2)), np.zeros(5, dtype=int), np.zeros((5, 3, 4))))
    parts = enc.split(obs)
    assert parts["slots"].shape == (5, 3, 4)
    assert parts["agent_id"].shape == (5, 3)


def test_heterogeneous_observations_are_flattened_and_padded():
    obs_spaces = {
        "a": spaces.Box(-2, 3, (3,), np.float32),
        "b": spaces.Discrete(4),  # one-hot of 4
        "c": spaces.Dict({"x": spaces.Box(5, 6, (1,), np.float32)}),
    }
    enc = make_encoder(observation_spaces=obs_spaces)
    assert enc.own_obs_dim == 4
    own_b, mask = enc.own_observation("b", 2)
    np.testing.assert_array_equal(own_b, [0, 0, 1, 0])
    assert mask is None
    own_c, _ = enc.own_observation("c", {"x": np.array([5.5], np.float32)})
    np.testing.assert_array_equal(own_c, [5.5, 0, 0, 0])
    low = enc.flat_observation_space.low[enc.layout["observation"]]
    high = enc.flat_observation_space.high[enc.layout["observation"]]
    # Position 0 is used by all three agents; positions past an agent's size are padded with 0.
    np.testing.assert_array_equal(low, [-2, -2, -2, 0])
    np.testing.assert_array_equal(high, [6, 3, 3, 1])


def test_action_mask_observation_convention():
    obs_spaces = {
        a: spaces.Dict({"observation": spaces.Box(0, 1, (2,)), "action_mask": spaces.MultiBinary(3)}) for a in AGENTS
    }
    enc = make_encoder(observation_spaces=obs_spaces)
    assert enc.own_obs_dim == 2  # the mask is not part of the observation
    own, mask = enc.own_observation("a", {"observation": np.array([0.1, 0.2]), "action_mask": [1, 0, 1]})
    np.testing.assert_allclose(own, [0.1, 0.2])
    np.testing.assert_array_equal(mask, [True, False, True])


def test_unsupported_observation_space_rejected():
    obs = {a: spaces.Graph(spaces.Box(0, 1, (2,)), None) for a in AGENTS}
    with pytest.raises(TypeError, match="no fixed-size encoding"):
        make_encoder(observation_spaces=obs)


def test_state_and_no_share_actions_layouts():
    enc = make_encoder(state_space=spaces.Box(0, 5, (4,), np.float32), share_actions=False)
    assert list(enc.layout) == ["observation", "agent_id", "state"]
    obs = enc.encode(np.zeros(2), 0, state=np.full(4, 3.0))
    np.testing.assert_array_equal(enc.split(obs)["state"], [3, 3, 3, 3])
    with pytest.raises(ValueError, match="global state"):
        enc.encode(np.zeros(2), 0)


@pytest.mark.parametrize("mode", ["flat", "dict"])
def test_without_the_agent_id_every_agent_sees_the_same_encoding(mode):
    enc = make_encoder(agent_id=False, observation_mode=mode)
    assert list(enc.observation_layout.parts) == ["observation", "slots"]
    slots = enc.empty_slots()
    first, second = (enc.encode(np.array([0.1, 0.2]), acting, slots) for acting in (0, 2))
    assert enc.observation_space.contains(first)
    for name in enc.observation_layout.parts:  # who acts is not in the observation
        np.testing.assert_array_equal(enc.split(first)[name], enc.split(second)[name])
    rebuilt = SequentialEncoder.from_description(enc.describe())
    assert rebuilt.observation_layout == enc.observation_layout and not rebuilt.agent_id
    # a description saved before the option existed rebuilds the encoder with the id
    old = {k: v for k, v in make_encoder().describe().items() if k != "agent_id"}
    assert SequentialEncoder.from_description(old).agent_id


def test_dict_mode_is_the_flat_layout_split():
    flat = make_encoder()
    as_dict = make_encoder(observation_mode="dict")
    assert isinstance(as_dict.observation_space, spaces.Dict)
    assert set(as_dict.observation_space.spaces) == {"observation", "agent_id", "slots"}
    slots = flat.empty_slots()
    flat_obs = flat.encode(np.array([0.1, 0.2]), 2, slots)
    dict_obs = as_dict.encode(np.array([0.1, 0.2]), 2, slots)
    assert as_dict.observation_space.contains(dict_obs)
    for name, sl in flat.layout.items():
        np.testing.assert_array_equal(dict_obs[name], flat_obs[sl])


def test_invalid_constructor_arguments():
    with pytest.raises(ValueError, match="duplicates"):
        SequentialEncoder(["a", "a"], {"a": spaces.Discrete(2)}, {"a": spaces.Discrete(2)})
    with pytest.raises(ValueError, match="observation_mode"):
        make_encoder(observation_mode="image")
    with pytest.raises(ValueError, match="No action space"):
        SequentialEncoder(["a"], {"a": spaces.Discrete(2)}, {})


def test_agent_input_merges_observation_and_info_masks():
    obs_spaces = {
        a: spaces.Dict({"observation": spaces.Box(0, 1, (2,)), "action_mask": spaces.MultiBinary(3)}) for a in AGENTS
    }
    enc = make_encoder({"a": spaces.Discrete(3), "b": spaces.Discrete(4), "c": spaces.Discrete(4)}, obs_spaces)
    observation = {"observation": np.array([0.5, 0.25]), "action_mask": [1, 1, 0]}
    own, mask = enc.agent_input("a", observation, {"action_mask": [0, 1, 1]})
    np.testing.assert_allclose(own, [0.5, 0.25])
    np.testing.assert_array_equal(mask, [0, 1, 0, 0])  # obs mask AND info mask, padded to the common space
    _, mask = enc.agent_input("a", observation)
    np.testing.assert_array_equal(mask, [1, 1, 0, 0])
    np.testing.assert_array_equal(enc.component_offsets, [0, 4])


def test_plain_copy_dims_are_the_agents_whose_own_observation_is_a_float32_copy():
    obs_spaces = {
        "a": spaces.Box(-1, 1, (3,), dtype=np.float32),
        "b": spaces.Box(0, 5, (2,), dtype=np.int64),
        "c": spaces.Dict({"observation": spaces.Box(0, 1, (2,)), "action_mask": spaces.MultiBinary(2)}),
    }
    enc = SequentialEncoder(AGENTS, obs_spaces, {a: spaces.Discrete(2) for a in AGENTS})
    assert enc.plain_copy_dims == {"a": 3}
    obs = np.array([0.25, -0.5, 1.0], dtype=np.float32)
    own, mask = enc.own_observation("a", obs)
    np.testing.assert_array_equal(own[:3], obs)
    assert not own[3:].any() and mask is None
