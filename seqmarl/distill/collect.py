"""Rollouts for distillation: each agent's own observation and the sequential policy's action.

Rounds are played with :class:`~seqmarl.JointPolicy`'s :class:`~seqmarl.sequential.Round`, so
the sequential policy sees exactly what it saw in training; several env copies advance in
lockstep so that the model is queried once per sub-step for all copies.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm

from seqmarl.joint import JointPolicy
from seqmarl.sequential.round import Round, live_agents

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
    def concatenate(parts: Sequence[Dataset]) -> Dataset:
        """Join datasets, renumbering steps and episodes so ids stay unique."""
        fields: dict[str, list[np.ndarray]] = {name: [] for name in Dataset.__dataclass_fields__}
        step_offset = episode_offset = 0
        for part in parts:
            for name in ("own", "agent", "target", "mask"):
                fields[name].append(getattr(part, name))
            fields["step"].append(part.step + step_offset)
            fields["episode"].append(part.episode + episode_offset)
            step_offset += int(part.step.max(initial=-1)) + 1
            episode_offset += int(part.episode.max(initial=-1)) + 1
        return Dataset(**{name: np.concatenate(values) for name, values in fields.items()})


def _stack(observations: list[Any]) -> Any:
    if isinstance(observations[0], dict):
        return {key: np.stack([o[key] for o in observations]) for key in observations[0]}
    return np.stack(observations)


class Collector:
    """Plays ``len(envs)`` PettingZoo envs in lockstep and records the sequential policy's decisions.

    :param joint: the sequential model's joint policy (its encoder defines the own observations).
    :param envs: PettingZoo parallel envs of the same kind.
    :param seed: seeds the episodes (and nothing else).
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
        self._uses_masks = "action_masks" in inspect.signature(joint.model.predict).parameters
        self._state: list[tuple[dict, dict, list[str]]] = []
        self._episode_ids: list[int] = []
        self._next_episode = 0
        self._next_step = 0
        for index in range(len(self.envs)):
            self._state.append(self._reset(index))

    def _reset(self, index: int) -> tuple[dict, dict, list[str]]:
        env = self.envs[index]
        observations, infos = env.reset(seed=int(self._rng.integers(2**31 - 1)))
        if len(self._episode_ids) <= index:
            self._episode_ids.append(self._next_episode)
        else:
            self._episode_ids[index] = self._next_episode
        self._next_episode += 1
        return observations, infos, live_agents(self.encoder.agents, env.agents)

    def _play_rounds(self, rounds: list[Round], model: BaseAlgorithm, deterministic: bool) -> None:
        """Complete the rounds, querying the model once per sub-step for all of them."""
        while True:
            pending = [r for r in rounds if not r.complete]
            if not pending:
                return
            batch = _stack([r.observation() for r in pending])
            kwargs: dict[str, Any] = {}
            if self._uses_masks:
                kwargs["action_masks"] = np.stack([r.action_mask() for r in pending])
            actions, _ = model.predict(batch, deterministic=deterministic, **kwargs)
            for current, action in zip(pending, actions, strict=True):
                current.act(action)

    def collect(
        self,
        n_samples: int,
        label_deterministic: bool,
        behaviour: bool | Behaviour | None = None,
        progress: Any = None,
    ) -> Dataset:
        """Record at least ``n_samples`` agent decisions.

        :param n_samples: agent decisions to record (a real step of ``k`` live agents gives ``k``).
        :param label_deterministic: label with the sequential policy's greedy (``True``) or
            sampled joint action.
        :param behaviour: who moves the env: ``None`` (the labelled joint action), ``True`` /
            ``False`` (the sequential policy, greedy / sampled, drawn separately from the label),
            or a callable (e.g. the decentralized policy, for DAgger).
        :param progress: a tqdm bar to advance by the decisions recorded.
        """
        rows: dict[str, list[Any]] = {"own": [], "agent": [], "target": [], "mask": [], "step": [], "episode": []}
        count = 0
        model = self.joint.model
        while count < n_samples:
            labels, behaviours = [], []
            for observations, infos, live in self._state:
                labels.append(self.joint.new_round(observations, infos, agents=live))
                if isinstance(behaviour, bool):
                    behaviours.append(self.joint.new_round(observations, infos, agents=live))
            self._play_rounds(labels, model, label_deterministic)
            if isinstance(behaviour, bool):
                self._play_rounds(behaviours, model, behaviour)
            for index, current in enumerate(labels):
                observations, infos, live = self._state[index]
                for agent in current.order:
                    row = self._row(agent, observations[agent], infos, current.joint_action[agent])
                    for name, value in row.items():
                        rows[name].append(value)
                    rows["step"].append(self._next_step)
                    rows["episode"].append(self._episode_ids[index])
                    count += 1
                self._next_step += 1
                if behaviour is None:
                    actions = current.joint_action
                elif isinstance(behaviour, bool):
                    actions = behaviours[index].joint_action
                else:
                    actions = behaviour({a: observations[a] for a in live}, infos)
                self._state[index] = self._advance(index, actions)
            if progress is not None:
                progress.update(sum(len(r.order) for r in labels))
        return Dataset(
            own=np.stack(rows["own"]).astype(np.float32),
            agent=np.asarray(rows["agent"], dtype=np.int64),
            target=np.stack(rows["target"]),
            mask=np.stack(rows["mask"]),
            step=np.asarray(rows["step"], dtype=np.int64),
            episode=np.asarray(rows["episode"], dtype=np.int64),
        )

    def _row(self, agent: str, observation: Any, infos: dict, executed: Any) -> dict[str, Any]:
        # The own observation and mask exactly as the agent will see them at decentralized
        # execution (the encoder's rules, given only this agent's data).
        own, mask = self.encoder.agent_input(agent, observation, infos.get(agent))
        encoding = self.encoder.encode_action(agent, executed)
        if self.encoder.action_kind == "box":
            space = self.encoder.agent_action_spaces[agent]
            dims = np.zeros(self.encoder.action_encoding_dim, dtype=bool)
            dims[: int(space.shape[0])] = True  # type: ignore[index]
            return {"own": own, "agent": self.encoder.agent_index[agent], "target": encoding, "mask": dims}
        offsets = self.encoder.component_offsets
        choice = np.array([int(np.argmax(encoding[offsets[c] : offsets[c + 1]])) for c in range(len(offsets) - 1)])
        return {"own": own, "agent": self.encoder.agent_index[agent], "target": choice, "mask": mask}

    def _advance(self, index: int, actions: dict[str, Any]) -> tuple[dict, dict, list[str]]:
        env = self.envs[index]
        observations, _, terminations, truncations, infos = env.step(actions)
        live = live_agents(self.encoder.agents, env.agents, terminations, truncations)
        if not live:
            return self._reset(index)
        return observations, infos, live
