"""The workers of :mod:`seqmarl.sequential.workers`: the wire format (packed results and joint actions),
and what a worker that dies says."""

import multiprocessing as mp
import os
import signal
import time

import numpy as np
import pytest

from seqmarl import SequentialVecEnv
from seqmarl.sequential.backends import JointActions, StackedObservations, StepResult
from seqmarl.sequential.workers import WorkerDiedError, pack_results, receive, unpack_results
from tests.helpers import ToyEnv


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


def one_agent_toy(**kwargs):
    return lambda: ToyEnv(n_agents=1, **kwargs)  # every sub-step is a real step: it reaches the workers


@pytest.mark.parametrize("call", ["step", "reset", "get_attr"])
def test_a_worker_killed_by_a_signal_is_named_with_its_copies(call):
    vec_env = SequentialVecEnv([one_agent_toy()] * 4, n_workers=2, start_method="fork")
    try:
        vec_env.reset()
        vec_env.step(np.zeros(4, dtype=np.int64))
        victim = vec_env.batch.processes[1]  # copies 2 and 3
        os.kill(victim.pid, signal.SIGKILL)
        with pytest.raises(WorkerDiedError) as error:
            if call == "step":
                vec_env.step(np.zeros(4, dtype=np.int64))
            elif call == "reset":
                vec_env.reset()
            else:
                vec_env.get_attr("t", indices=[3])
        message = str(error.value)
        assert "env copies 2 and 3" in message and f"pid {victim.pid}" in message, message
        assert "killed by signal SIGKILL" in message and "out-of-memory" in message, message
        assert "build a new" in message, message
        assert isinstance(error.value, RuntimeError)
        assert isinstance(error.value.__cause__, EOFError | OSError)
        assert error.value.copies == [2, 3] and error.value.exitcodes == [-signal.SIGKILL]
    finally:
        vec_env.close()  # closing a vec env with a dead worker works


TEST_PID = os.getpid()


def exit_at_second_step(t, actions):
    if t == 2 and os.getpid() != TEST_PID:  # in a worker only, never in the test process
        os._exit(3)  # as an env that ends its process (or a native crash) would
    return dict.fromkeys(actions, 1.0)


def test_a_worker_whose_env_exits_is_named_with_its_exit_code():
    vec_env = SequentialVecEnv(
        [one_agent_toy(), one_agent_toy(reward_fn=exit_at_second_step)], n_workers=2, start_method="fork"
    )
    try:
        vec_env.reset()
        vec_env.step(np.zeros(2, dtype=np.int64))
        with pytest.raises(WorkerDiedError) as error:
            vec_env.step(np.zeros(2, dtype=np.int64))
        message = str(error.value)
        assert "env copy 1 " in message and f"pid {vec_env.batch.processes[1].pid}" in message, message
        assert "exited with code 3" in message, message
        assert error.value.copies == [1] and error.value.exitcodes == [3]
        with pytest.raises(WorkerDiedError, match="exited with code 3"):  # and so on, until it is rebuilt
            vec_env.reset()
    finally:
        vec_env.close()
