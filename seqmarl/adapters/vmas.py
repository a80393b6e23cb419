"""VMAS (torch-batched multi-agent simulators) under the sequential transformation.

:class:`VmasEnvBatch` hands one VMAS environment, which simulates ``num_envs`` copies in one
torch call, straight to :class:`~seqmarl.SequentialVecEnv`: no Python env object per copy.
:class:`VmasParallelEnv` is one copy as a plain PettingZoo ``ParallelEnv`` (for
``SequentialEnv``, ``JointPolicy`` or the SuperSuit route): the generic
:class:`~seqmarl.sequential.backends.BatchParallelEnv` over a batch of one.

.. code-block:: python

    from seqmarl.adapters.vmas import VmasEnvBatch
    vec_env = SequentialVecEnv(VmasEnvBatch("balance", num_envs=64, max_steps=100, seed=0))
    model = PPO("MlpPolicy", vec_env, gamma=transformed_gamma(0.99, vec_env.n_agents))

Needs ``pip install vmas``. VMAS has no per-agent departures: every round has all agents, so
all copies finish their rounds together and the simulator steps the whole batch at once.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from seqmarl.sequential.backends import BatchParallelEnv, EnvBatch, EnvSpec, ResetResult, StepResult

#: real steps per episode unless given: VMAS scenarios run forever without a limit
DEFAULT_MAX_STEPS = 100


def _make_vmas(
    scenario: Any,
    num_envs: int,
    device: str,
    continuous_actions: bool,
    max_steps: int | None,
    seed: int | None,
    scenario_kwargs: dict[str, Any],
) -> Any:
    try:
        import vmas
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError("The VMAS adapter needs the vmas package: pip install vmas") from error
    with warnings.catch_warnings():
        # VMAS only warns about scenario kwargs its scenario does not read (a misspelt `n_agent` would
        # silently train the default number of agents): refuse them
        warnings.filterwarnings("error", message=r"Scenario kwargs: .* passed but not used by the scenario")
        try:
            return vmas.make_env(
                scenario,
                num_envs=num_envs,
                device=device,
                continuous_actions=continuous_actions,
                max_steps=max_steps,
                seed=seed,
                dict_spaces=True,
                terminated_truncated=True,
                **scenario_kwargs,
            )
        except UserWarning as exc:
            unused = str(exc).split(" This will")[0]
            raise TypeError(f"{unused} (VMAS ignores them; check their spelling).") from None


def to_gymnasium(space: Any) -> spaces.Space:
    """VMAS builds old ``gym`` spaces; seqmarl and SB3 speak ``gymnasium``."""
    kind = type(space).__name__
    if kind == "Box":
        return spaces.Box(np.asarray(space.low), np.asarray(space.high), space.shape, dtype=space.dtype)
    if kind == "Discrete":
        return spaces.Discrete(int(space.n))
    if kind == "MultiDiscrete":
        return spaces.MultiDiscrete(np.asarray(space.nvec))
    raise TypeError(f"VMAS space {space} has no gymnasium equivalent here; use Box, Discrete or MultiDiscrete.")


class VmasEnvBatch(EnvBatch):
    """One VMAS environment of ``num_envs`` copies as the backend of a :class:`~seqmarl.SequentialVecEnv`.

    :param scenario: a VMAS scenario name (e.g. ``"balance"``) or ``BaseScenario`` instance.
    :param num_envs: number of simulated copies.
    :param device: torch device of the simulator.
    :param continuous_actions: ``Box`` actions (VMAS's default) or ``Discrete``.
    :param max_steps: time limit in real steps (episodes end *truncated*); default 100 (VMAS's
        scenarios never end by themselves); ``None``: none.
    :param seed: VMAS seed. A seed passed to ``reset`` (``vec_env.seed(s)``) re-seeds the whole
        simulator with the first copy's seed: VMAS has one random state for the batch.
    :param scenario_kwargs: forwarded to the scenario (e.g. ``n_agents=4``).
    """

    def __init__(
        self,
        scenario: Any,
        num_envs: int,
        device: str = "cpu",
        continuous_actions: bool = True,
        max_steps: int | None = DEFAULT_MAX_STEPS,
        seed: int | None = None,
        **scenario_kwargs: Any,
    ) -> None:
        self.env = _make_vmas(scenario, num_envs, device, continuous_actions, max_steps, seed, scenario_kwargs)
        self.num_envs = num_envs
        self.agents = [agent.name for agent in self.env.agents]
        self.spec = EnvSpec(
            list(self.agents),
            {a: to_gymnasium(self.env.observation_space[a]) for a in self.agents},
            {a: to_gymnasium(self.env.action_space[a]) for a in self.agents},
            None,
            {"name": f"vmas_{getattr(scenario, '__name__', scenario)}"},
            None,
        )
        self._no_infos: dict[str, Any] = {}
        self._noop = {a: np.zeros(space.shape, space.dtype) for a, space in self.spec.action_spaces.items()}

    def _rows(self, observations: dict[str, Any]) -> list[dict[str, np.ndarray]]:
        arrays = [observations[a].detach().cpu().numpy() for a in self.agents]
        return [dict(zip(self.agents, rows, strict=True)) for rows in zip(*arrays, strict=True)]

    def reset(
        self, indices: Sequence[int], seeds: Sequence[int | None], options: Sequence[dict | None], with_state: bool
    ) -> list[ResetResult]:
        given = [s for s in seeds if s is not None]
        if given:
            self.env.seed(given[0])
        if len(indices) == self.num_envs:
            observations = self.env.reset()
        else:
            for i in indices:
                self.env.reset_at(int(i), return_observations=False)
            observations = self.env.get_from_scenario(
                get_observations=True, get_rewards=False, get_infos=False, get_dones=False
            )[0]
        rows = self._rows(observations)
        return [ResetResult(rows[i], {a: {} for a in self.agents}, list(self.agents), None) for i in indices]

    def step(
        self, indices: Sequence[int], joint_actions: Sequence[dict[str, Any]], with_state: bool
    ) -> list[StepResult]:
        import torch

        device = self.env.device
        if len(indices) == self.num_envs and list(indices) == list(range(self.num_envs)):
            joints = list(joint_actions)
        else:  # VMAS steps every copy at once: the others get a no-op (zeros) and their results are dropped
            joints = [self._noop] * self.num_envs
            for i, joint in zip(indices, joint_actions, strict=True):
                joints[int(i)] = joint
        actions = {a: torch.as_tensor(np.stack([joint[a] for joint in joints]), device=device) for a in self.agents}
        observations, rewards, terminated, truncated, _ = self.env.step(actions)
        rows = self._rows(observations)
        reward_rows = list(zip(*[rewards[a].tolist() for a in self.agents], strict=True))
        terminated_rows, truncated_rows = terminated.tolist(), truncated.tolist()
        results = []
        agents = self.agents
        for i in indices:
            term, trunc = bool(terminated_rows[i]), bool(truncated_rows[i])
            results.append(
                StepResult(
                    rows[i],
                    dict(zip(agents, reward_rows[i], strict=True)),
                    dict.fromkeys(agents, term),
                    dict.fromkeys(agents, trunc),
                    {a: {} for a in agents},
                    [] if term or trunc else list(agents),
                    None,
                )
            )
        return results

    def get_attr(self, name: str, indices: Sequence[int]) -> list[Any]:
        value = getattr(self.env, name)
        return [value for _ in indices]

    def set_attr(self, name: str, value: Any, indices: Sequence[int]) -> None:
        setattr(self.env, name, value)

    def env_method(self, name: str, args: tuple, kwargs: dict, indices: Sequence[int]) -> list[Any]:
        if name == "render":
            return [self.env.render(mode="rgb_array", env_index=int(i)) for i in indices]
        method = getattr(self.env, name)
        return [method(*args, **kwargs) for _ in indices]

    def close(self) -> None:
        pass


class VmasParallelEnv(BatchParallelEnv):
    """One VMAS copy as a PettingZoo ``ParallelEnv`` (same options as :class:`VmasEnvBatch`).

    The generic :class:`~seqmarl.sequential.backends.BatchParallelEnv` over a :class:`VmasEnvBatch`
    of one copy.
    """

    def __init__(
        self, scenario: Any, max_steps: int | None = DEFAULT_MAX_STEPS, seed: int | None = None, **kwargs: Any
    ) -> None:
        super().__init__(VmasEnvBatch(scenario, 1, max_steps=max_steps, seed=seed, **kwargs))
