"""The worker wire format of :mod:`seqmarl.sequential.workers`: packed results and joint actions."""

import multiprocessing as mp
import time

import numpy as np
import pytest

from seqmarl.sequential.backends import JointActions, StackedObservations, StepResult
from seqmarl.sequential.workers import pack_results, receive, unpack_results


def step_result(observations):
    agents = list(observations)
    return StepResult(
        observations,
        dict.fromkeys(agents, 1.0),
        dict.fromkeys(agents, False),
        dict.fromkeys(agents, False),
        {a: {} for a in agents},
        agents,
        None,
    )


def test_uniform_observations_travel_as_one_array_and_read_back_the_same():
    rng = np.random.default_rng(0)
    results = [
        step_result({a: rng.normal(size=4).astype(np.float32) for a in ("a0", "a1", "a2")}),
        step_result({a: rng.normal(size=4).astype(np.float32) for a in ("a1", "a2")}),  # a0 departed
    ]
    block, rows = pack_results(results)
    assert block is not None and block.shape == (5, 4) and block.dtype == np.float32
    back = unpack_results((block, rows), StepResult)
    for original, unpacked in zip(results, back, strict=True):
        assert isinstance(unpacked.observations, StackedObservations)
        assert list(unpacked.observations) == list(original.observations)
        for agent, value in original.observations.items():
            np.testing.assert_array_equal(unpacked.observations[agent], value)
            assert unpacked.observations[agent].dtype == value.dtype
        assert "a0" not in unpacked.observations or "a0" in original.observations
        assert unpacked[1:] == original[1:]


def test_observations_of_other_shapes_or_types_keep_their_dict():
    mixed = step_result({"a0": np.zeros(3, np.float32), "a1": np.zeros(2, np.float32)})
    integers = step_result({"a0": 1, "a1": 2})
    block, rows = pack_results([mixed, integers])
    assert block is None
    back = unpack_results((block, rows), StepResult)
    assert type(back[0].observations) is dict and type(back[1].observations) is dict
    assert back[1].observations == {"a0": 1, "a1": 2}


def test_joint_actions_from_their_packed_form():
    joints = JointActions.from_packed([["a1", "a0"], ["a2"]], np.array([[3, 1], [4, 0]]))
    assert list(joints) == [{"a1": 3, "a0": 1}, {"a2": 4}]
    assert joints.packed is not None


def test_stacked_observations_is_a_read_only_mapping():
    stacked = StackedObservations(("a0", "a1"), np.arange(4.0).reshape(2, 2))
    assert dict(stacked).keys() == {"a0", "a1"} and len(stacked) == 2
    with pytest.raises(KeyError):
        stacked["a2"]
    with pytest.raises(TypeError):
        stacked["a0"] = np.zeros(2)  # type: ignore[index]


@pytest.mark.parametrize("spin_s", [0.0, 0.05])
def test_receive_returns_the_message_whether_it_polls_or_blocks(spin_s):
    here, there = mp.Pipe()
    there.send(("ok", 1))
    assert receive(here, spin_s) == ("ok", 1)
    started = time.perf_counter()
    there.send(("ok", 2))
    assert receive(here, 10.0) == ("ok", 2)  # a waiting message ends the polling at once
    assert time.perf_counter() - started < 1.0
