"""The EnvBatch contract (an abstract base class) and the one ParallelEnv view over any batch."""

import copy
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from seqmarl import SequentialEnv
from seqmarl.adapters.jaxmarl import JaxMarlEnvBatch
from seqmarl.adapters.vmas import VmasEnvBatch
from seqmarl.sequential import BatchParallelEnv, EnvBatch, LocalEnvBatch, SubprocEnvBatch
from tests.helpers import ToyEnv

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "guide" / "vec_envs.rst"
ABSTRACT = {"reset", "step", "get_attr", "set_attr", "env_method", "close"}


def test_an_env_batch_missing_methods_cannot_be_built():
    class Half(EnvBatch):
        def reset(self, indices, seeds, options, with_state):
            return []

        def step(self, indices, joint_actions, with_state):
            return []

    with pytest.raises(TypeError, match="abstract") as caught:
        Half()
    for name in ("get_attr", "set_attr", "env_method", "close"):
        assert name in str(caught.value)
    assert EnvBatch.__abstractmethods__ == ABSTRACT  # step_parts has its default


@pytest.mark.parametrize("batch_cls", [LocalEnvBatch, SubprocEnvBatch, VmasEnvBatch, JaxMarlEnvBatch])
def test_every_shipped_batch_implements_the_whole_contract(batch_cls):
    assert issubclass(batch_cls, EnvBatch) and not batch_cls.__abstractmethods__


def toy_view(index=0, n_envs=1, **kwargs):
    kwargs = {"departures": {"a1": 2}, "with_state": True, **kwargs}
    return BatchParallelEnv(LocalEnvBatch([lambda: ToyEnv(**kwargs)] * n_envs), index)


def test_the_view_over_a_local_batch_passes_pettingzoo_api_and_seed_tests():
    parallel_api_test(toy_view(), num_cycles=10)
    parallel_seed_test(toy_view)
    parallel_api_test(toy_view(with_state=False, truncate=True), num_cycles=10)


def test_the_view_is_the_copy_it_shows():
    view = toy_view(index=1, n_envs=2)
    env = view.batch.envs[1]
    view.reset(seed=3)
    assert view.agents == env.agents == ["a0", "a1", "a2"] and env.reset_calls == [(3, None)]
    assert view.batch.envs[0].reset_calls == []  # the other copy is left alone
    assert view.metadata["name"] == "toy_v0" and view.possible_agents == env.possible_agents
    assert view.observation_space("a0") is view.batch.spec.observation_spaces["a0"]  # the batch's spaces
    assert view.state_space is view.batch.spec.state_space and view.state() == env.state()
    view.step({a: 0 for a in view.agents})
    view.step({a: 0 for a in view.agents})
    assert view.agents == ["a0", "a2"] and view.state() == env.state() == 2  # a1 departed
    assert view.render() == "t=2"
    twin = copy.deepcopy(view)
    twin.step({a: 0 for a in twin.agents})
    assert twin.state() == 3 and view.state() == env.state() == 2  # a deep copy is independent
    view.close()
    assert env.closed


def test_the_view_without_a_global_state_and_its_bad_arguments():
    view = toy_view(with_state=False)
    assert not hasattr(view, "state_space")
    view.reset(seed=0)
    with pytest.raises(NotImplementedError, match="no global state"):
        view.state()
    with pytest.raises(RuntimeError, match="reset"):
        toy_view().state()
    with pytest.raises(TypeError, match="EnvBatch"):
        BatchParallelEnv(ToyEnv())
    with pytest.raises(IndexError, match="batch of 1"):
        toy_view(index=1)


def guide_testcode(section: str) -> list[str]:
    """The ``.. testcode::`` blocks of one section of the vec envs guide."""
    text = GUIDE.read_text()
    start = text.index(f"\n{section}\n")
    end = text.find("\n---", start + len(section) + 10)
    body = text[start : end if end > 0 else None]
    return [textwrap.dedent(block) for block in re.findall(r"\.\. testcode::\n\n((?:   .*\n|\n)+)", body)]


def test_the_guides_native_batch_example_runs_both_ways():
    blocks = guide_testcode("Adding a family's native batch")
    assert len(blocks) == 3
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, str(GUIDE), "exec"), namespace)
    vec_env, env = namespace["vec_env"], namespace["GuessParallelEnv"]()
    assert isinstance(env, BatchParallelEnv) and env.possible_agents == ["a", "b"]
    vec_env.seed(0)
    vec_env.reset()
    rng = np.random.default_rng(0)
    rewards = []
    for _ in range(8):  # 4 rounds of 2 sub-steps: one episode
        _, reward, dones, _ = vec_env.step(rng.integers(3, size=vec_env.num_envs))
        rewards.append(reward)
    assert dones.all() and set(np.concatenate(rewards)) <= {0.0, 1.0}
    single = SequentialEnv(env)
    observation, _ = single.reset(seed=0)
    assert single.observation_space.contains(observation)
