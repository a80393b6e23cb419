"""The real env step between rounds: the one place it is written.

A round of Algorithm 1 ends with one step of the real multi-agent env. Whatever plays the
rounds — training (:class:`~seqmarl.sequential.engine.RoundEngine`), evaluation
(:func:`seqmarl.evaluation.play_batch_episodes`), the distiller's collector and the tabular
view — steps its envs through :class:`RealStepper`, which

- adds the other team's actions (teams: ``options.learners`` / ``options.others``), drawn for
  ``others="random"`` from the copy's generator by the one seeding rule
  (:func:`~seqmarl.sequential.teams.others_generator` of the episode's reset seed);
- steps the copies of the :class:`~seqmarl.sequential.backends.EnvBatch`;
- computes the team reward over the learners (``options.team_reward``, non-finite refused);
- updates who is live (:func:`~seqmarl.sequential.round.live_agents`) and says which copies
  ended and how (:func:`ended_by_termination`).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from seqmarl.sequential.backends import EnvBatch, JointActions, ResetResult, StepResult
from seqmarl.sequential.contract import EnvContract
from seqmarl.sequential.options import SequentialOptions
from seqmarl.sequential.round import live_agents
from seqmarl.sequential.teams import learner_rewards, other_actions, others_generator

__all__ = ["RealStep", "RealStepper", "ended_by_termination"]


def ended_by_termination(ended: Sequence[str], terminations: Mapping[str, Any]) -> bool:
    """The episode-end rule: ``terminated`` only if every agent of the last round was terminated.

    Otherwise (some were truncated, e.g. by a time limit) the episode is ``truncated``, so SB3
    bootstraps its value.

    :param ended: the agents that acted in the episode's last round.
    :param terminations: the last real step's PettingZoo terminations.
    """
    return all(bool(terminations.get(agent, False)) for agent in ended)


class RealStep(NamedTuple):
    """What one real step gave one env copy.

    :param result: the env's raw PettingZoo results.
    :param team_reward: the team reward over the learners (``options.team_reward``).
    :param live: the agents that act next, in ``agents`` order; empty: the episode is over.
    :param terminated: for an episode that ended here, whether by termination (else truncation),
        by :func:`ended_by_termination` over the agents that acted in this step; ``False`` while
        the episode goes on.
    """

    result: StepResult
    team_reward: float
    live: list[str]
    terminated: bool

    @property
    def ended(self) -> bool:
        """Whether the episode is over (no live agent left): the copy needs a reset."""
        return not self.live


class RealStepper:
    """Resets and steps the copies of an env batch for whoever plays the rounds.

    .. code-block:: python

        stepper = RealStepper(batch, options, encoder.agents)
        results, lives = stepper.reset([0, 1], seeds=[0, 1])
        steps = stepper.step([0, 1], [joint_0, joint_1])   # the learners' joint actions
        [(s.team_reward, s.ended) for s in steps]

    :param batch: the envs.
    :param options: the transformation's options (team reward, teams).
    :param agents: the agents that take part in the rounds (the learners), in ``possible_agents``
        order: who is live is answered among them.
    :param with_state: also ask each env for its ``state()`` (the encoder includes it).
    :param contract: checks each reset's and step's results against what the env declares
        (``None``: no checks).
    """

    def __init__(
        self,
        batch: EnvBatch,
        options: SequentialOptions,
        agents: Sequence[str],
        with_state: bool = False,
        contract: EnvContract | None = None,
    ) -> None:
        self.batch, self.options, self.agents = batch, options, tuple(agents)
        self.with_state, self.contract = with_state, contract
        n = batch.num_envs
        #: real env steps of each copy over its lifetime
        self.real_steps = np.zeros(n, dtype=np.int64)
        #: real env steps of each copy's current episode
        self.episode_steps = [0] * n
        #: the live agents of each copy: who acts in its next round (empty before its first reset)
        self.lives: list[list[str]] = [[] for _ in range(n)]
        self._teams = options.learners is not None
        self._action_space = batch.spec.action_spaces.__getitem__
        #: teams: each copy's latest results (the others act on them) and its ``others="random"`` stream
        self._latest: list[ResetResult | StepResult | None] = [None] * n
        self._others = [others_generator(None) for _ in range(n if self._teams else 0)]

    @property
    def num_envs(self) -> int:
        return self.batch.num_envs

    def reset(
        self,
        rows: Sequence[int],
        seeds: Sequence[int | None] | None = None,
        reset_options: Sequence[dict | None] | None = None,
    ) -> tuple[list[ResetResult], list[list[str]]]:
        """Reset the envs of ``rows``.

        A seeded reset seeds the copy's others (:func:`~seqmarl.sequential.teams.others_generator`);
        an unseeded one goes on with the copy's stream.

        :param seeds: one per row (``None``: every row unseeded).
        :param reset_options: PettingZoo reset options, one per row (``None``: none).
        :return: each row's results and live agents.
        :raises ValueError: if an env has no live agent after ``reset()``.
        """
        seeds = [None] * len(rows) if seeds is None else list(seeds)
        reset_options = [None] * len(rows) if reset_options is None else list(reset_options)
        results = self.batch.reset(rows, seeds, reset_options, self.with_state)
        lives = [live_agents(self.agents, result.agents) for result in results]
        for i, seed, live, result in zip(rows, seeds, lives, results, strict=True):
            if self.contract is not None:
                self.contract.check(result.agents, result.observations, live, 0, i)
            if not live:
                raise ValueError(
                    f"The PettingZoo env has no live agents right after reset() (env copy {i}): its agents are "
                    f"{list(result.agents)}, the agents in the rounds {list(self.agents)}."
                )
            self.episode_steps[i] = 0
            self.lives[i] = live
            if self._teams:  # the others act on the env's results: keep them until the real step
                self._latest[i] = result
                if seed is not None:
                    self._others[i] = others_generator(seed)
        return results, lives

    def step(self, rows: Sequence[int], joints: Sequence[dict[str, Any]]) -> list[RealStep]:
        """One real step of the envs of ``rows``, with the learners' joint actions ``joints``.

        :return: one :class:`RealStep` per row, in the order of ``rows``.
        """
        steps: list[Any] = [None] * len(rows)
        for positions, part in self.step_parts(rows, joints):
            for position, step in zip(positions, part, strict=True):
                steps[position] = step
        return steps

    def step_parts(
        self, rows: Sequence[int], joints: Sequence[dict[str, Any]]
    ) -> Iterator[tuple[list[int], list[RealStep]]]:
        """:meth:`step`, answered in parts as the batch completes them: ``(positions in rows, steps)``.

        The caller may work on a part while the rest still steps (worker processes); it must
        exhaust the iterator.
        """
        if self._teams:  # the others' actions for the same real step, on the results they saw
            for joint, i in zip(joints, rows, strict=True):
                latest = self._latest[i]
                assert latest is not None, "reset() a copy before stepping it"
                joint.update(
                    other_actions(
                        self.options,
                        self._action_space,
                        latest.agents,
                        latest.observations,
                        latest.infos,
                        self._others[i],
                    )
                )
            if isinstance(joints, JointActions):
                joints.packed = None  # the packed form holds the learners' actions only
        parts = self.batch.step_parts(rows, joints, self.with_state)
        try:
            for positions, results in parts:
                yield positions, self._finish([rows[p] for p in positions], results)
        finally:
            close = getattr(parts, "close", None)
            if close is not None:
                close()

    def _finish(self, copies: list[int], results: list[StepResult]) -> list[RealStep]:
        options, agents, contract, episode_steps = self.options, self.agents, self.contract, self.episode_steps
        # the hot path of every rollout: a slice when every copy stepped (the common case)
        index: Any = slice(None) if len(copies) == self.num_envs else np.asarray(copies, dtype=np.int64)
        self.real_steps[index] += 1
        steps = []
        for i, result, real_step in zip(copies, results, self.real_steps[index].tolist(), strict=True):
            episode_steps[i] += 1
            live = live_agents(agents, result.agents, result.terminations, result.truncations)
            if contract is not None:
                contract.check(result.agents, result.observations, live, real_step, i, result.rewards)
            reward = options.checked_team_reward(learner_rewards(options, result.rewards), real_step)
            # Episode over: "terminated" only if every agent that acted in it was terminated; an
            # episode cut short by a time limit is "truncated", so SB3 bootstraps its value.
            terminated = not live and ended_by_termination(self.lives[i], result.terminations)
            steps.append(RealStep(result, reward, live, terminated))
            self.lives[i] = live
            if self._teams and live:
                self._latest[i] = result
        return steps

    def close(self) -> None:
        """Close the batch's envs."""
        self.batch.close()
