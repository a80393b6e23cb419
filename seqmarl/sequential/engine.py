"""Algorithm 1 over a batch of multi-agent envs: rounds of sub-steps around the real env steps.

:class:`RoundEngine` drives the :class:`~seqmarl.sequential.round.RoundBatch` of ``n`` env
copies and their :class:`~seqmarl.sequential.backends.EnvBatch`: the acting agents choose one
after another; when a copy's round is complete its env steps with the joint action, the team
reward is the step's reward (0 on the other sub-steps), and the next round begins, or the
episode ends. :class:`~seqmarl.SequentialEnv` is this engine over one copy,
:class:`~seqmarl.SequentialVecEnv` over ``n`` copies: the rules below exist once.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from seqmarl.sequential.backends import EnvBatch, JointActions, StepResult
from seqmarl.sequential.contract import ContractLevel, EnvContract
from seqmarl.sequential.encoding import SequentialEncoder
from seqmarl.sequential.options import Order, SequentialOptions, TeamReward
from seqmarl.sequential.round import RoundBatch, live_agents
from seqmarl.sequential.teams import learner_rewards, other_actions, others_generator


def ended_by_termination(ended: Sequence[str], terminations: Mapping[str, Any]) -> bool:
    """The episode-end rule: ``terminated`` only if every agent of the last round was terminated.

    Otherwise (some were truncated, e.g. by a time limit) the episode is ``truncated``, so SB3
    bootstraps its value.
    """
    return all(bool(terminations.get(agent, False)) for agent in ended)


def copied(infos: Mapping[str, Any]) -> dict[str, Any]:
    """The env's info dict with a copy of each agent's dict: envs such as mpe2 reuse their per-agent
    dicts from step to step, and gymnasium's checker (rightly) refuses infos that share objects."""
    return {agent: dict(info) if type(info) is dict else info for agent, info in infos.items()}


def final_observation(
    encoder: SequentialEncoder, agent: str, observations: Mapping[str, Any], state: Any = None
) -> Any:
    """Observation after the last round: ``agent`` (the first of that round) to act, nobody acted yet.

    PettingZoo envs may omit departed agents' observations; a zero stand-in, clipped into the
    observation bounds, is used then.

    :param state: the env's raw ``state()``, when the encoder includes it.
    """
    if agent in observations:
        own, _ = encoder.own_observation(agent, observations[agent])
    elif encoder.image_shape is not None:
        own = np.zeros(encoder.own_obs_dim, dtype=encoder.own_dtype)  # a black image
    else:
        bounds, sl = encoder.flat_observation_space, encoder.layout["observation"]
        own = np.clip(np.zeros(encoder.own_obs_dim, dtype=np.float32), bounds.low[sl], bounds.high[sl])
    flat_state = encoder.flatten_state(state) if encoder.includes_state else None
    return encoder.encode(own, encoder.agent_index[agent], encoder.empty_slots(), flat_state)


def probe_state_space(batch: EnvBatch) -> spaces.Box | None:
    """The space of an env's ``state()`` when it declares none (e.g. MaMuJoCo): from a first call.

    Resets the first env of the batch; ``None`` when it has no ``state()`` (or it returns ``None``).
    """
    try:
        state = batch.reset([0], [None], [None], True)[0].state
    except (AttributeError, NotImplementedError):
        return None
    if state is None:
        return None
    array = np.asarray(state, dtype=np.float32)
    return spaces.Box(-np.inf, np.inf, array.shape, np.float32)


class StepOutcome(NamedTuple):
    """What one sub-step of every copy gave.

    :param rewards: team rewards (0 for copies whose round goes on), float64, shape ``(n,)``.
    :param infos: one info dict per copy (``acting_agent``; at a round's end also ``round_end``,
        ``joint_action``, ``agent_rewards``, ``agent_terminations`` (the real step's PettingZoo
        terminations, ``{agent: bool}``), ``pettingzoo_infos``).
    :param ended: the copies whose episode ended (no live agent left); they need a reset.
    :param terminated: for those copies, ``terminated`` (else ``truncated``) by the episode-end rule.
    :param final_observations: for those copies, the observation after the last round.
    """

    rewards: np.ndarray
    infos: list[dict[str, Any]]
    ended: list[int]
    terminated: dict[int, bool]
    final_observations: dict[int, Any]


class TransformationAttributes:
    """What the env over one copy and the vec env over ``n`` answer alike about their transformation."""

    options: SequentialOptions
    encoder: SequentialEncoder

    @property
    def n_agents(self) -> int:
        """Number of possible agents (sub-steps in a full round)."""
        return self.encoder.n_agents

    @property
    def order(self) -> Order:
        """The acting-order option (``options.order``)."""
        return self.options.order

    @property
    def team_reward(self) -> TeamReward:
        """The team-reward option (``options.team_reward``)."""
        return self.options.team_reward


class RoundEngine:
    """The sequential transformation of the envs of an :class:`EnvBatch`.

    :param batch: the envs (one or more copies of one multi-agent env).
    :param options: the transformation's options.
    :param time_limit_info: add SB3's ``"TimeLimit.truncated"`` to every info (as a VecEnv does).
    :param check_env_contract: how strictly the envs' results are checked against what they
        declare (:mod:`seqmarl.sequential.contract`): ``"cheap"``, ``"full"`` or ``"off"``.
    """

    def __init__(
        self,
        batch: EnvBatch,
        options: SequentialOptions,
        time_limit_info: bool = False,
        check_env_contract: ContractLevel = "cheap",
    ) -> None:
        spec = batch.spec
        self.batch, self.options, self.spec = batch, options, spec
        state_space = spec.state_space
        if options.include_state and state_space is None:
            state_space = probe_state_space(batch)
        self.encoder = SequentialEncoder.from_spaces(
            spec.possible_agents, spec.observation_spaces, spec.action_spaces, state_space, options
        )
        self.num_envs = batch.num_envs
        self.contract = EnvContract(spec.possible_agents, spec.observation_spaces, check_env_contract)
        self.rounds = RoundBatch(self.encoder, self.num_envs)
        #: the generator of each copy's random acting orders (``None``: not seeded yet)
        self.rngs: list[np.random.Generator | None] = [None] * self.num_envs
        #: real env steps of each copy over its lifetime (sub-steps are ``n_agents`` times more)
        self.real_steps = np.zeros(self.num_envs, dtype=np.int64)
        self._time_limit_info = time_limit_info
        #: teams: only the learners are in the rounds; the others act on the copy's latest results
        self._teams = options.learners is not None
        self._latest: list[Any] = [None] * self.num_envs
        #: each copy's generator of ``others="random"`` (teams.others_generator of its reset seed)
        self._others = [others_generator(None) for _ in range(self.num_envs if self._teams else 0)]

    def rng(self, i: int) -> np.random.Generator:
        """Copy ``i``'s order generator (seeded lazily, like gymnasium's ``np_random``)."""
        rng = self.rngs[i]
        if rng is None:
            rng = self.rngs[i] = seeding.np_random()[0]
        return rng

    # ------------------------------------------------------------------ episodes
    def reset(
        self, rows: Sequence[int], seeds: Sequence[int | None], reset_options: Sequence[dict | None]
    ) -> list[dict[str, Any]]:
        """Reset the envs of ``rows`` and begin their first rounds.

        :return: each copy's reset info (``acting_agent``, ``pettingzoo_infos``).
        :raises ValueError: if an env has no live agent after ``reset()``.
        """
        results = self.batch.reset(rows, seeds, reset_options, self.encoder.includes_state)
        if self._teams:  # a seeded reset seeds the copy's others; an unseeded one goes on with its stream
            for i, seed in zip(rows, seeds, strict=True):
                if seed is not None:
                    self._others[i] = others_generator(seed)
        lives = [live_agents(self.encoder.agents, result.agents) for result in results]
        for i, live, result in zip(rows, lives, results, strict=True):
            self.contract.check(result.agents, result.observations, live, 0, i)
        if not all(lives):
            raise ValueError("The PettingZoo env has no live agents right after reset().")
        orders = [self.options.draw_order(live, self.rng(i)) for i, live in zip(rows, lives, strict=True)]
        self.rounds.begin(
            rows, orders, [r.observations for r in results], [r.infos for r in results], [r.state for r in results]
        )
        if self._teams:  # the others act on the env's results: keep them until the real step
            for i, result in zip(rows, results, strict=True):
                self._latest[i] = result
        return [
            {"acting_agent": order[0], "pettingzoo_infos": copied(r.infos)}
            for order, r in zip(orders, results, strict=True)
        ]

    def observe(self) -> Any:
        """Every copy's current sub-step observation."""
        return self.rounds.observe()

    # ------------------------------------------------------------------ sub-steps
    def step(self, actions: Any) -> StepOutcome:
        """One sub-step of every copy: the acting agents choose; complete rounds step their env.

        :param actions: one element of the common action space per copy.
        """
        rounds, n = self.rounds, self.num_envs
        ending = rounds.act(actions)
        rewards = np.zeros(n, dtype=np.float64)
        if not ending.size:  # an intermediate sub-step of every copy
            names = rounds.acting_agents()
            if self._time_limit_info:
                return StepOutcome(
                    rewards, [{"acting_agent": a, "TimeLimit.truncated": False} for a in names], [], {}, {}
                )
            return StepOutcome(rewards, [{"acting_agent": a} for a in names], [], {}, {})
        infos: list[Any] = [None] * n
        outcome = StepOutcome(rewards, infos, [], {}, {})
        self._real_steps(ending.tolist(), outcome)
        pending = [i for i in range(n) if infos[i] is None] if len(ending) < n else []
        for i, name in zip(pending, rounds.acting_agents(np.asarray(pending, dtype=np.int64)), strict=True):
            infos[i] = {"acting_agent": name, "TimeLimit.truncated": False} if self._time_limit_info else {
                "acting_agent": name
            }  # fmt: skip
        return outcome

    def _real_steps(self, ending: list[int], outcome: StepOutcome) -> None:
        """Step the envs of the copies whose round is complete, then begin their next rounds.

        With worker processes, the copies whose results are in are processed while the others
        still step.
        """
        packed = None if self._teams else self.rounds.packed_joint_actions(ending)
        joints = JointActions.from_packed(*packed) if packed is not None else JointActions(
            self.rounds.joint_actions(ending)
        )  # fmt: skip
        if self._teams:  # the learners' joint actions, and the others' for the same real step
            for joint, i in zip(joints, ending, strict=True):
                latest = self._latest[i]
                joint.update(other_actions(self.options, self.spec.action_spaces.__getitem__, latest.agents,
                                           latest.observations, latest.infos, self._others[i]))  # fmt: skip
        parts = self.batch.step_parts(ending, joints, self.encoder.includes_state)
        try:
            for positions, results in parts:
                self._end_rounds([ending[p] for p in positions], [joints[p] for p in positions], results, outcome)
        finally:
            close = getattr(parts, "close", None)
            if close is not None:
                close()

    def _end_rounds(
        self, copies: list[int], joints: list[dict[str, Any]], results: list[StepResult], outcome: StepOutcome
    ) -> None:
        """The round end of ``copies``: team reward, infos, and the next round or the episode's end."""
        enc, rounds, options = self.encoder, self.rounds, self.options
        rows: Any = slice(None) if len(copies) == self.num_envs else np.asarray(copies, dtype=np.int64)
        self.real_steps[rows] += 1
        continuing: list[int] = []
        orders: list[list[str]] = []
        following: list[StepResult] = []
        for i, joint, result, real_step in zip(copies, joints, results, self.real_steps[rows].tolist(), strict=True):
            live = live_agents(enc.agents, result.agents, result.terminations, result.truncations)
            self.contract.check(result.agents, result.observations, live, real_step, i, result.rewards)
            outcome.rewards[i] = options.checked_team_reward(learner_rewards(options, result.rewards), real_step)
            info = outcome.infos[i] = {
                "round_end": True,
                "joint_action": joint,
                "agent_rewards": dict(result.rewards),
                "agent_terminations": {agent: bool(done) for agent, done in result.terminations.items()},
                "pettingzoo_infos": copied(result.infos),
            }
            if self._time_limit_info:
                info["TimeLimit.truncated"] = False
            if live:
                continuing.append(i)
                orders.append(options.draw_order(live, self.rng(i)))
                following.append(result)
                continue
            # Episode over. "terminated" only if every agent that ended now was terminated; an
            # episode cut short by a time limit is "truncated", so SB3 bootstraps its value.
            ended = rounds.orders[i]
            outcome.ended.append(i)
            outcome.terminated[i] = ended_by_termination(ended, result.terminations)
            outcome.final_observations[i] = final_observation(enc, ended[0], result.observations, result.state)
            info["acting_agent"] = None
        if continuing:
            rounds.begin(
                continuing,
                orders,
                [r.observations for r in following],
                [r.infos for r in following],
                [r.state for r in following],
            )
            if self._teams:
                for i, result in zip(continuing, following, strict=True):
                    self._latest[i] = result
            for i, order in zip(continuing, orders, strict=True):
                outcome.infos[i]["acting_agent"] = order[0]

    def close(self) -> None:
        self.batch.close()
