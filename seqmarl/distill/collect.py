"""Rollouts for distillation: each agent's own observation and the sequential policy's action.

Rounds are played with :class:`~seqmarl.JointPolicy`'s rounds (the round engine's
:class:`~seqmarl.sequential.round.RoundBatch`), so the sequential policy sees exactly what it
saw in training; several env copies advance in lockstep so that the model is queried once per
sub-step for all copies.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from seqmarl.distill.policy import DecentralizedPolicy
from seqmarl.joint import JointPolicy
from seqmarl.sequential.backends import LocalEnvBatch
from seqmarl.sequential.real_step import RealStepper

#: ``behaviour(observations, infos) -> {agent: action}`` for a policy other than the sequential one
Behaviour = Callable[[dict[str, Any], dict[str, Any]], dict[str, Any]]


@dataclass
class Dataset:
    """Agent decisions: own observations, the sequential policy's choices, masks, where they came from."""

    own: np.ndarray  # (N, own_obs_dim) float32, padded own observations
    agent: np.ndarray  # (N,) index in possible_agents
    target: np.ndarray  # (N, components) int64 common choices, or (N, dim) float32 normalized Box actions
    mask: np.ndarray  # (N, action_encoding_dim) bool valid actions (Box: valid dims)
    step: np.ndarray  # (N,) id of the real env step (for joint agreement)
    episode: np.ndarray  # (N,) id of the episode (for the train/valid split)

    def __len__(self) -> int:
        return len(self.agent)

    @staticmethod
    def concatenate(parts: Sequence[Dataset], renumber: bool = True) -> Dataset:
        """Join datasets.

        :param renumber: offset each part's step and episode ids so that they stay apart (datasets
            of different collectors); ``False`` keeps them (parts of one :class:`Collector`, whose
            ids are unique across its calls, so an episode that spans two calls stays one).
        """
        fields: dict[str, list[np.ndarray]] = {name: [] for name in Dataset.__dataclass_fields__}
        step_offset = episode_offset = 0
        for part in parts:
            for name in ("own", "agent", "target", "mask"):
                fields[name].append(getattr(part, name))
            fields["step"].append(part.step + step_offset)
            fields["episode"].append(part.episode + episode_offset)
            if renumber:
                step_offset += int(part.step.max(initial=-1)) + 1
                episode_offset += int(part.episode.max(initial=-1)) + 1
        return Dataset(**{name: np.concatenate(values) for name, values in fields.items()})


class Collector:
    """Plays ``len(envs)`` PettingZoo envs in lockstep and records the sequential policy's decisions.

    :param joint: the sequential model's joint policy (its encoder defines the own observations).
    :param envs: PettingZoo parallel envs of the same kind.
    :param seed: seeds the episodes (and, through each episode's seed, the other team's random actions).
    """

    def __init__(self, joint: JointPolicy, envs: Sequence[Any], seed: int | None = None) -> None:
        if joint.encoder.includes_state:
            raise ValueError(
                "This model observes the env's global state (include_state=True); a decentralized agent "
                "cannot see it, and distilling such models is not supported."
            )
        self.joint = joint
        self.encoder = joint.encoder
        self.envs = list(envs)
        self._rng = np.random.default_rng(seed)
        # Box actions: the valid dimensions of each agent's action (its "mask" in the dataset).
        rules = self.encoder.actions
        self._box_dims = (
            np.arange(rules.encoding_dim)[None, :] < rules.box_dims[:, None] if rules.kind == "box" else np.zeros(0)
        )
        # the real step of training and evaluation: the other team's actions, who is live
        self._stepper = RealStepper(
            LocalEnvBatch([lambda env=env: env for env in self.envs]), joint.options, self.encoder.agents
        )
        self._state: list[tuple[Any, Any, list[str]]] = []
        self._episode_ids: list[int] = []
        self._next_episode = 0
        self._next_step = 0
        for index in range(len(self.envs)):
            self._state.append(self._reset(index))

    def _reset(self, index: int) -> tuple[Any, Any, list[str]]:
        # the seed also seeds the episode's other team (the one seeding rule of seqmarl.sequential.teams)
        results, lives = self._stepper.reset([index], [int(self._rng.integers(2**31 - 1))])
        if len(self._episode_ids) <= index:
            self._episode_ids.append(self._next_episode)
        else:
            self._episode_ids[index] = self._next_episode
        self._next_episode += 1
        return results[0].observations, results[0].infos, lives[0]

    def collect(
        self,
        n_samples: int,
        label_deterministic: bool,
        behaviour: bool | Behaviour | DecentralizedPolicy | None = None,
        progress: Any = None,
    ) -> Dataset:
        """Record at least ``n_samples`` agent decisions.

        Per real step of all copies, the sequential policy is queried once per sub-step for every
        copy (:meth:`JointPolicy.play_rounds`), and a decentralized behaviour once for every agent
        of every copy.

        :param n_samples: agent decisions to record (a real step of ``k`` live agents gives ``k``).
        :param label_deterministic: label with the sequential policy's greedy (``True``) or
            sampled joint action.
        :param behaviour: who moves the env: ``None`` (the labelled joint action), ``True`` /
            ``False`` (the sequential policy, greedy / sampled, drawn separately from the label),
            a :class:`DecentralizedPolicy` (its greedy actions, e.g. for DAgger; one network call
            for all copies) or a callable ``behaviour(observations, infos)`` called per copy.
        :param progress: a tqdm bar to advance by the decisions recorded.
        """
        encoder = self.encoder
        rules = encoder.actions
        box = rules.kind == "box"
        own_rows: list[np.ndarray] = []
        mask_rows: list[np.ndarray] = []
        target_rows: list[np.ndarray] = []
        agent_rows: list[np.ndarray] = []
        step_rows: list[np.ndarray] = []
        episode_rows: list[np.ndarray] = []
        count = 0
        while count < n_samples:
            observations = [observation for observation, _, _ in self._state]
            infos = [info for _, info, _ in self._state]
            lives = [live for _, _, live in self._state]
            labels = self.joint.new_rounds(observations, infos, agents=lives)
            self.joint.play_rounds(labels, label_deterministic)
            if isinstance(behaviour, bool):
                behaviours = self.joint.new_rounds(observations, infos, agents=lives)
                self.joint.play_rounds(behaviours, behaviour)
                moves = behaviours.joint_actions()
            elif isinstance(behaviour, DecentralizedPolicy):
                moves = behaviour.predict_batch(
                    [{a: obs[a] for a in live} for obs, live in zip(observations, lives, strict=True)],
                    deterministic=True,
                    infos=infos,
                )
            joints = labels.joint_actions()
            moved: list[dict[str, Any]] = []
            for index in range(len(self.envs)):
                # The own observations and masks of the round are the encoder's, given only each
                # agent's data: exactly what the agent sees at decentralized execution.
                agents = labels.order_index[index, : labels.length[index]]
                own_rows.append(labels.own[index, agents])
                mask_rows.append(self._box_dims[agents] if box else labels.masks[index, agents])
                if box:
                    target_rows.append(labels.slots[index, agents, 1:])
                else:  # the executed choice of each component, as an index of the common space
                    target_rows.append(labels.executed[index, agents])
                agent_rows.append(agents)
                step_rows.append(np.full(len(agents), self._next_step))
                episode_rows.append(np.full(len(agents), self._episode_ids[index]))
                count += len(agents)
                self._next_step += 1
                if behaviour is None:
                    moved.append(joints[index])
                elif isinstance(behaviour, bool | DecentralizedPolicy):
                    moved.append(moves[index])
                else:
                    moved.append(behaviour({a: observations[index][a] for a in lives[index]}, infos[index]))
            copies = list(range(len(self.envs)))
            for index, step in zip(copies, self._stepper.step(copies, [dict(a) for a in moved]), strict=True):
                self._state[index] = (
                    self._reset(index) if step.ended else (step.result.observations, step.result.infos, step.live)
                )
            if progress is not None:
                progress.update(int(labels.length.sum()))
        return Dataset(
            own=np.concatenate(own_rows).astype(np.float32),
            agent=np.concatenate(agent_rows).astype(np.int64),
            target=np.concatenate(target_rows).astype(np.float32 if box else np.int64),
            mask=np.concatenate(mask_rows),
            step=np.concatenate(step_rows).astype(np.int64),
            episode=np.concatenate(episode_rows).astype(np.int64),
        )
