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

from seqmarl.sequential.backends import EnvBatch, JointActions
from seqmarl.sequential.contract import ContractLevel, EnvContract
from seqmarl.sequential.encoding import SequentialEncoder
from seqmarl.sequential.options import SequentialOptions
from seqmarl.sequential.real_step import RealStep, RealStepper
from seqmarl.sequential.round import RoundBatch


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


def final_action_mask(
    encoder: SequentialEncoder, agent: str, observations: Mapping[str, Any], infos: Mapping[str, Any]
) -> np.ndarray:
    """Valid actions of ``agent`` in the state after the last round (the :func:`final_observation`'s).

    Read from the final observation and infos by the encoder's rules, as a round's masks are;
    the agent's own action count where the env dropped its observation.
    """
    if agent in observations:
        return encoder.agent_input(agent, observations[agent], infos.get(agent))[1]
    return encoder.actions.default_masks[encoder.agent_index[agent]].copy()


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
        terminations, ``{agent: bool}``), ``pettingzoo_infos``; at an episode's end with Discrete
        actions ``terminal_action_mask``, the valid actions in the final observation).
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
        #: the real step between rounds (the other team, the team reward, who is live)
        self.stepper = RealStepper(batch, options, self.encoder.agents, self.encoder.includes_state, self.contract)
        #: the generator of each copy's random acting orders (``None``: not seeded yet)
        self._order_rngs: list[np.random.Generator | None] = [None] * self.num_envs
        #: real env steps of each copy over its lifetime (sub-steps are ``n_agents`` times more)
        self.real_steps = self.stepper.real_steps
        self._time_limit_info = time_limit_info
        self._pack = options.learners is None  # teams add the others' actions to the dicts

    def order_rng(self, i: int) -> np.random.Generator:
        """Copy ``i``'s generator of random acting orders: seeded by a seeded :meth:`reset` as gymnasium
        seeds an env's ``np_random`` (``seeding.np_random(seed)``), else created unseeded on first use."""
        rng = self._order_rngs[i]
        if rng is None:
            rng = self._order_rngs[i] = seeding.np_random()[0]
        return rng

    def set_order_rng(self, i: int, rng: np.random.Generator) -> None:
        """Draw copy ``i``'s random acting orders from ``rng`` from now on."""
        self._order_rngs[i] = rng

    def acting_agents(self, rows: Sequence[int] | None = None) -> list[str]:
        """The acting agent of each copy's round (of ``rows``; of a complete round: any agent)."""
        return self.rounds.acting_agents(None if rows is None else np.asarray(rows, dtype=np.int64))

    def action_masks(self) -> np.ndarray:
        """Valid actions of every copy's acting agent, shape ``(num_envs, action_encoding_dim)``."""
        return self.rounds.action_masks()

    # ------------------------------------------------------------------ episodes
    def reset(
        self, rows: Sequence[int], seeds: Sequence[int | None], reset_options: Sequence[dict | None]
    ) -> list[dict[str, Any]]:
        """Reset the envs of ``rows`` and begin their first rounds.

        A seeded reset also seeds the copy's acting orders (:meth:`order_rng`) and its others
        (teams); an unseeded one goes on with their streams.

        :return: each copy's reset info (``acting_agent``, ``pettingzoo_infos``).
        :raises ValueError: if an env has no live agent after ``reset()``.
        """
        for i, seed in zip(rows, seeds, strict=True):
            if seed is not None:
                self._order_rngs[i] = seeding.np_random(seed)[0]
        results, lives = self.stepper.reset(rows, seeds, reset_options)
        orders = [self.options.draw_order(live, self.order_rng(i)) for i, live in zip(rows, lives, strict=True)]
        self.rounds.begin(
            rows, orders, [r.observations for r in results], [r.infos for r in results], [r.state for r in results]
        )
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
            infos[i] = (
                {"acting_agent": name, "TimeLimit.truncated": False}
                if self._time_limit_info
                else {"acting_agent": name}
            )
        return outcome

    def _real_steps(self, ending: list[int], outcome: StepOutcome) -> None:
        """Step the envs of the copies whose round is complete, then begin their next rounds.

        With worker processes, the copies whose results are in are processed while the others
        still step.
        """
        packed = self.rounds.packed_joint_actions(ending) if self._pack else None
        joints = (
            JointActions.from_packed(*packed) if packed is not None else JointActions(self.rounds.joint_actions(ending))
        )
        for positions, steps in self.stepper.step_parts(ending, joints):
            self._end_rounds([ending[p] for p in positions], [joints[p] for p in positions], steps, outcome)

    def _end_rounds(
        self, copies: list[int], joints: list[dict[str, Any]], steps: list[RealStep], outcome: StepOutcome
    ) -> None:
        """The round end of ``copies``: team reward, infos, and the next round or the episode's end."""
        enc, options = self.encoder, self.options
        continuing: list[int] = []
        orders: list[list[str]] = []
        following: list[Any] = []
        for i, joint, step in zip(copies, joints, steps, strict=True):
            result = step.result
            outcome.rewards[i] = step.team_reward
            info = outcome.infos[i] = {
                "round_end": True,
                "joint_action": joint,
                "agent_rewards": dict(result.rewards),
                "agent_terminations": {agent: bool(done) for agent, done in result.terminations.items()},
                "pettingzoo_infos": copied(result.infos),
            }
            if self._time_limit_info:
                info["TimeLimit.truncated"] = False
            if step.live:
                continuing.append(i)
                orders.append(options.draw_order(step.live, self.order_rng(i)))
                following.append(result)
                continue
            outcome.ended.append(i)
            outcome.terminated[i] = step.terminated
            first = self.rounds.orders[i][0]  # the first of the last round
            outcome.final_observations[i] = final_observation(enc, first, result.observations, result.state)
            if enc.actions.default_masks.size:  # Discrete actions: the terminal state's valid actions, which
                # a learner bootstrapping a truncation needs and the env cannot give once it has reset
                info["terminal_action_mask"] = final_action_mask(enc, first, result.observations, result.infos or {})
            info["acting_agent"] = None
        if continuing:
            self.rounds.begin(
                continuing,
                orders,
                [r.observations for r in following],
                [r.infos for r in following],
                [r.state for r in following],
            )
            for i, order in zip(continuing, orders, strict=True):
                outcome.infos[i]["acting_agent"] = order[0]

    def close(self) -> None:
        self.batch.close()
