"""Property suite: random PettingZoo envs (departures, late joiners, masks in infos or observations,
heterogeneous spaces, termination vs truncation) checked against the documented rules of the
sequential transformation sub-step by sub-step, and the batched vec env against the per-env path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pettingzoo import ParallelEnv
from stable_baselines3.common.vec_env import DummyVecEnv

from seqmarl import SequentialEnv, make_sequential_vec_env
from tests.helpers import assert_same, random_actions, without_time

SETTINGS = settings(max_examples=300, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@dataclass
class Spec:
    """A random multi-agent env: who is there when, what they observe and do, how it ends."""

    n_agents: int
    kind: str  # "discrete", "multidiscrete" or "box"
    sizes: list[int]  # per agent: Discrete n, MultiDiscrete's second component, or Box dim
    observations: list[str]  # per agent: "box2", "box3", "discrete"
    length: int  # real steps until the episode ends
    truncate: bool  # the end is a time limit (else a termination)
    joins: list[int]  # per agent: the real step from which it is in `agents` (0: from reset)
    leaves: list[int | None]  # per agent: the real step at which it leaves early (terminated)
    masks: str  # "none", "info" or "obs" (Discrete agents only)
    rewards: list[float] = field(default_factory=list)


@st.composite
def specs(draw: Any) -> Spec:
    n = draw(st.integers(1, 4))
    kind = draw(st.sampled_from(["discrete", "multidiscrete", "box"]))
    length = draw(st.integers(1, 6))
    joins = [0] + [draw(st.integers(0, length - 1)) for _ in range(n - 1)]  # the first agent is there at reset
    leaves = [draw(st.one_of(st.none(), st.integers(1, length))) for _ in range(n)]
    leaves = [None if leave is not None and leave <= join else leave for leave, join in zip(leaves, joins, strict=True)]
    return Spec(
        n_agents=n,
        kind=kind,
        sizes=[draw(st.integers(1, 4)) for _ in range(n)],
        observations=[draw(st.sampled_from(["box2", "box3", "discrete"])) for _ in range(n)],
        length=length,
        truncate=draw(st.booleans()),
        joins=joins,
        leaves=leaves,
        masks=draw(st.sampled_from(["none", "info", "obs"])) if kind == "discrete" else "none",
        rewards=[draw(st.floats(-2, 2, allow_nan=False)) for _ in range(n)],
    )


class RandomEnv(ParallelEnv):
    """The env of a :class:`Spec`; it records every joint action it receives."""

    metadata = {"name": "random_v0"}

    def __init__(self, spec: Spec) -> None:
        self.spec = spec
        self.possible_agents = [f"p{i}" for i in range(spec.n_agents)]
        self._actions, self._observations = {}, {}
        for k, agent in enumerate(self.possible_agents):
            size = spec.sizes[k]
            self._actions[agent] = {
                "discrete": spaces.Discrete(size + 1, start=k % 2),
                "multidiscrete": spaces.MultiDiscrete([2, size]),
                "box": spaces.Box(-1.0 - k, 1.0 + k, (size,), np.float32),
            }[spec.kind]
            own = {
                "box2": spaces.Box(-1, 1, (2,), np.float32),
                "box3": spaces.Box(0, 5, (3,), np.float32),
                "discrete": spaces.Discrete(3),
            }[spec.observations[k]]
            if spec.masks == "obs":
                n_actions = int(self._actions[agent].n)  # type: ignore[attr-defined]
                own = spaces.Dict({"observation": own, "action_mask": spaces.MultiBinary(n_actions)})
            self._observations[agent] = own
        self.agents: list[str] = []
        self.received: list[dict[str, Any]] = []
        self.t = 0
        self._rng = np.random.default_rng(0)

    def observation_space(self, agent: str) -> spaces.Space:
        return self._observations[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._actions[agent]

    def mask(self, agent: str) -> np.ndarray:
        n = int(self._actions[agent].n)  # type: ignore[attr-defined]
        mask = (self._rng.random(n) < 0.6).astype(np.int8)
        mask[self._rng.integers(n)] = 1  # at least one valid action
        return mask

    def _present(self) -> list[str]:
        spec = self.spec
        return [
            a
            for k, a in enumerate(self.possible_agents)
            if spec.joins[k] <= self.t and (spec.leaves[k] is None or self.t < spec.leaves[k])
        ]

    def _observe(self, agents: list[str]) -> tuple[dict, dict]:
        observations, infos = {}, {}
        for agent in agents:
            space = self._observations[agent]
            own_space = space["observation"] if self.spec.masks == "obs" else space  # type: ignore[index]
            own_space.seed(int(self._rng.integers(2**31)))
            own = own_space.sample()
            infos[agent] = {"t": self.t}
            if self.spec.masks == "obs":
                own = {"observation": own, "action_mask": self.mask(agent)}
            elif self.spec.masks == "info":
                infos[agent]["action_mask"] = self.mask(agent)
            observations[agent] = own
        return observations, infos

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.t = 0
        self.agents = self._present()
        return self._observe(self.agents)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        assert set(actions) == set(self.agents), (sorted(actions), self.agents)
        for agent, action in actions.items():
            assert self._actions[agent].contains(action), (agent, action)
        self.received.append(dict(actions))
        acting = list(self.agents)
        self.t += 1
        spec = self.spec
        over = self.t >= spec.length
        rewards = {a: spec.rewards[self.possible_agents.index(a)] * self.t for a in acting}
        left = {a for a in acting if a not in self._present()}  # leaving now: terminated, also at the time limit
        terminations = {a: a in left or (over and not spec.truncate) for a in acting}
        truncations = {a: over and not terminations[a] for a in acting}
        self.last_terminations = terminations
        self.agents = [] if over else self._present()
        observations, infos = self._observe(self.agents)
        return observations, rewards, terminations, truncations, infos


def valid_under_mask(env: RandomEnv, agent: str, action: Any, info_mask: Any) -> bool:
    return info_mask is None or bool(np.asarray(info_mask)[int(action) - env.action_space(agent).start])


@SETTINGS
@given(spec=specs(), seed=st.integers(0, 1000))
def test_every_sub_step_follows_the_rules(spec, seed):
    par_env = RandomEnv(spec)
    env = SequentialEnv(par_env, check_env_contract="full")
    enc = env.encoder
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    infos = info["pettingzoo_infos"]
    for _ in range(spec.length + 1):  # every real step of the episode
        live = list(par_env.agents)
        assert live, "the env has an agent after reset and after every step that is not the last"
        received_before = len(par_env.received)
        for position, agent in enumerate(live):  # fixed order: possible_agents order, departed and absent skipped
            assert env.acting_agent == agent
            parts = enc.split(obs)
            np.testing.assert_array_equal(parts["agent_id"], np.eye(enc.n_agents)[enc.agent_index[agent]])
            acted = parts["slots"][:, 0]
            assert set(np.flatnonzero(acted)) == {enc.agent_index[a] for a in live[:position]}
            mask = env.action_masks()
            assert mask.size == 0 or mask.any()
            action = random_actions(env.action_space, 1, rng)[0]
            obs, reward, terminated, truncated, info = env.step(action)
            if position < len(live) - 1:
                assert reward == 0.0 and not (terminated or truncated)
                assert len(par_env.received) == received_before  # the env steps once per round
        joint = par_env.received[-1]
        assert list(joint) == live and info["joint_action"] is not None
        assert reward == pytest.approx(
            np.mean([spec.rewards[par_env.possible_agents.index(a)] * par_env.t for a in live])
        )
        for agent in live:  # each agent did an action it may do (its own range and its mask)
            mask = infos.get(agent, {}).get("action_mask") if spec.masks == "info" else None
            assert valid_under_mask(par_env, agent, joint[agent], mask)
        if terminated or truncated:
            # "terminated" iff every agent of the last round was terminated (a time limit truncates)
            assert par_env.t == spec.length or not par_env.agents
            assert terminated == all(par_env.last_terminations[a] for a in live) and truncated == (not terminated)
            assert env.observation_space.contains(obs)
            return
        infos = info["pettingzoo_infos"]
    raise AssertionError("the episode did not end after its length")


@settings(max_examples=60, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(spec=specs(), seed=st.integers(0, 1000))
def test_the_batched_vec_env_is_the_per_env_path(spec, seed):
    env_fn = lambda: RandomEnv(spec)  # noqa: E731
    batched = make_sequential_vec_env(env_fn, n_envs=3, seed=seed, options={"order": "random"})
    reference = make_sequential_vec_env(
        env_fn, n_envs=3, seed=seed, options={"order": "random"}, vec_env_cls=DummyVecEnv
    )
    assert_same(batched.reset(), reference.reset(), "reset")
    rng = np.random.default_rng(seed)
    for t in range(3 * (spec.length + 1) * spec.n_agents):
        if spec.kind != "box":
            assert_same(batched.env_method("action_masks"), reference.env_method("action_masks"), f"masks {t}")
        actions = random_actions(batched.action_space, 3, rng)
        got, want = batched.step(actions), reference.step(actions)
        for name, x, y in zip(["obs", "rewards", "dones"], got[:3], want[:3], strict=False):
            assert_same(x, y, f"step {t} {name}")
        assert_same(without_time(got[3]), without_time(want[3]), f"step {t} infos")
