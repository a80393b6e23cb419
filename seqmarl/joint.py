"""``JointPolicy``: a sequentially trained model acting in the original PettingZoo env.

The joint policy drives the same round engine as training (:class:`~seqmarl.sequential.round.RoundBatch`,
the same encoder and options), so every agent sees at execution exactly what it saw in
training. :meth:`JointPolicy.save` writes one zip that is the SB3 model plus the options and
a description of the encoder; :meth:`JointPolicy.load` restores both.
"""

from __future__ import annotations

import inspect
import itertools
import json
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm

from seqmarl import checks
from seqmarl.files import atomic_path, read_archive
from seqmarl.sequential.encoding import SequentialEncoder
from seqmarl.sequential.options import SequentialOptions, TeamRewardFn
from seqmarl.sequential.parallel import as_parallel_env
from seqmarl.sequential.round import RoundBatch, live_agents
from seqmarl.sequential.serialization import import_object, import_path
from seqmarl.sequential.teams import learner_agents
from seqmarl.sequential.vec_env import sequential_parts

#: the zip entry that makes an SB3 model file a saved JointPolicy
POLICY_ENTRY = "seqmarl.json"
_FORMAT = "seqmarl.JointPolicy"
_VERSION = 1


def _same_space(a: spaces.Space, b: spaces.Space) -> bool:
    if type(a) is not type(b):
        return False
    if isinstance(a, spaces.Dict):
        assert isinstance(b, spaces.Dict)
        return a.spaces.keys() == b.spaces.keys() and all(_same_space(a[k], b[k]) for k in a.spaces)
    return a.shape == b.shape and (not isinstance(a, spaces.Discrete) or a == b)


class JointPolicy:
    """The joint policy of a model trained under the sequential transformation.

    Given the PettingZoo observation dict of one real step, the agents choose their actions one
    after another, exactly as in training (same encoder, same acting order, same masks).

    .. code-block:: python

        policy = JointPolicy(model, env)             # env: the SequentialEnv / vec env it trained on
        policy.save("policy.zip")
        policy = JointPolicy.load("policy.zip")       # order and encoding restored
        actions = policy.predict(observations, infos=infos)  # {agent: action} in the raw env

    :param model: an SB3 / sb3-contrib model trained on a sequential env.
    :param env: the ``SequentialEnv`` / ``SequentialVecEnv`` it was trained on (its options and
        encoder are used), or the PettingZoo env (then wrapped with ``options``).
    :param options: the :class:`~seqmarl.SequentialOptions` the model was trained with, when
        ``env`` is a PettingZoo env (or give them as keywords: ``order="random"``...).
    :param seed: seed of the generator that draws ``order="random"`` permutations.
    :param encoder: the encoder itself, instead of an ``env`` (what :meth:`load` uses).
    """

    def __init__(
        self,
        model: BaseAlgorithm,
        env: Any = None,
        options: SequentialOptions | Mapping[str, Any] | None = None,
        *,
        seed: int | None = None,
        encoder: SequentialEncoder | None = None,
        **option_keywords: Any,
    ) -> None:
        if not isinstance(model, BaseAlgorithm):
            raise TypeError(f"model must be a Stable-Baselines3 algorithm, got {type(model).__name__}.")
        if hasattr(model.policy, "lstm_actor"):
            # sb3-contrib's recurrent policies: predict() without the LSTM state would restart it at every
            # sub-step, a silently different policy from the one trained
            raise TypeError(
                f"{type(model).__name__} has a recurrent policy, whose LSTM state JointPolicy does not carry "
                "between sub-steps (each call would start from a fresh state): evaluate it with SB3's "
                "evaluate_policy on the SequentialEnv, or train a feed-forward policy for JointPolicy."
            )
        parts = sequential_parts(env) if env is not None else None
        if parts is not None:
            if options is not None or option_keywords or encoder is not None:
                raise ValueError(
                    "Options were given with an already built SequentialEnv (or vec env), which has its own: "
                    "pass them to SequentialEnv / SequentialVecEnv instead."
                )
            encoder, resolved = parts
        else:
            resolved = SequentialOptions.build(options, **option_keywords)
            if encoder is None:
                if env is None:
                    raise TypeError("JointPolicy needs the env the model was trained on (or its encoder).")
                encoder = SequentialEncoder.from_parallel_env(as_parallel_env(env), resolved)
        if not _same_space(model.observation_space, encoder.observation_space) or not _same_space(
            model.action_space, encoder.action_space
        ):
            raise ValueError(
                f"The model's spaces (observation {model.observation_space}, action {model.action_space}) "
                f"do not match this SequentialEnv's (observation {encoder.observation_space}, action "
                f"{encoder.action_space}). Use the env and options the model was trained with."
            )
        self.model = model
        self.encoder = encoder
        self.options = resolved
        self._agent_set = frozenset(encoder.agents)
        self._uses_masks = "action_masks" in inspect.signature(model.predict).parameters
        self._rng = np.random.default_rng(checks.seed("seed", seed))

    @property
    def possible_agents(self) -> tuple[str, ...]:
        return self.encoder.agents

    @property
    def team_reward_fn(self) -> TeamRewardFn:
        """The team-reward aggregation of a step's reward dict (the ``team_reward`` option)."""
        return self.options.team_reward_fn

    # ------------------------------------------------------------------ rounds
    def new_rounds(
        self,
        observations: Sequence[Mapping[str, Any]],
        infos: Sequence[Mapping[str, Any] | None] | None = None,
        states: Sequence[Any] | None = None,
        agents: Sequence[Sequence[str] | None] | None = None,
        orders: Sequence[Sequence[str]] | None = None,
    ) -> RoundBatch:
        """Begin one round per observation dict (e.g. one per env copy), nobody acted yet.

        :param observations: one PettingZoo observation dict per round.
        :param infos: one info dict per round (action masks in infos are honoured).
        :param states: one ``state()`` per round, needed when the model observes it.
        :param agents: each round's live agents (default: the keys of its observations).
        :param orders: each round's acting order (default: drawn by the ``order`` option, in the
            given order of rounds, from this policy's generator).
        """
        n = len(observations)
        for name, values in (("infos", infos), ("states", states), ("agents", agents), ("orders", orders)):
            if values is not None and len(values) != n:
                raise ValueError(f"{name} has {len(values)} entries for {n} observation dicts.")
        if self.encoder.includes_state and states is None:
            raise ValueError("This policy observes the global state: pass state=env.state().")
        if self.options.learners is None and not all(self._agent_set.issuperset(obs.keys()) for obs in observations):
            raise ValueError(self._observation_mismatch(observations))  # agents it would silently skip
        if orders is None:
            given = [None] * n if agents is None else list(agents)
            lives = [
                live_agents(self.encoder.agents, list(obs) if names is None else names)
                for obs, names in zip(observations, given, strict=True)
            ]
            orders = [self.options.draw_order(live, self._rng) for live in lives]
        rounds = RoundBatch(self.encoder, n)
        try:
            rounds.begin(range(n), [list(order) for order in orders], observations, list(infos or [None] * n), states)
        except ValueError as exc:  # e.g. numpy's reshape error for observations of another env
            mismatch = self._observation_mismatch(observations)
            if mismatch is None:
                raise
            raise ValueError(mismatch) from exc
        return rounds

    def _observation_mismatch(self, observations: Sequence[Mapping[str, Any]]) -> str | None:
        """What makes observation dicts unfit for this policy (other agents, or other shapes), if anything."""
        expected = list(self.encoder.agents)
        for observation in observations:
            names = list(observation)
            if self.options.learners is None and any(a not in expected for a in names):
                return (
                    f"The observations are of the agents {names}, but this policy acts for {expected} "
                    f"({len(expected)} agents): use the env (and agent count) the policy was trained on."
                )
            for agent in expected:
                space = self.encoder.observation_spaces.get(agent)
                if agent not in observation or not isinstance(space, spaces.Box):
                    continue
                shape = np.shape(observation[agent])
                if shape != space.shape:
                    return (
                        f"Agent {agent!r}'s observation has shape {shape}, but this policy was trained with "
                        f"{space.shape} (its agents: {expected}): use the env (and agent count) it was trained on."
                    )
        return None

    def play_rounds(self, rounds: RoundBatch, deterministic: bool = True) -> None:
        """Complete the rounds, querying the model once per sub-step for all unfinished ones.

        :param rounds: rounds from :meth:`new_rounds`; completed in place.
        :param deterministic: greedy actions (``True``) or samples of the policy.
        """
        while True:
            pending = rounds.pending()
            if not pending.size:
                return
            kwargs: dict[str, Any] = {}
            if self._uses_masks:
                kwargs["action_masks"] = rounds.action_masks(pending)
            actions, _ = self.model.predict(rounds.observe(pending), deterministic=deterministic, **kwargs)
            rounds.act(actions, pending)

    def predict(
        self,
        observations: Mapping[str, Any],
        deterministic: bool = True,
        infos: Mapping[str, Any] | None = None,
        state: Any = None,
        agents: Sequence[str] | None = None,
    ) -> dict[str, Any]:
        """Actions of the live agents for one real env step.

        :param observations: the PettingZoo observation dict.
        :param deterministic: greedy actions (``True``) or samples of the policy.
        :param infos: the PettingZoo info dict (action masks in infos are honoured).
        :param state: the env's ``state()``, needed when the model observes it.
        :param agents: the live agents (default: the keys of ``observations``). Pass
            ``env.agents`` in envs whose agents leave: PettingZoo's ``step`` also returns the last
            observation of an agent that just left, which would otherwise get a turn.
        :return: ``{agent: action}`` in each agent's own action space.
        """
        states = None if state is None and not self.encoder.includes_state else [state]
        return self.predict_batch([observations], deterministic, [infos], states, [agents])[0]

    def predict_batch(
        self,
        observations: Sequence[Mapping[str, Any]],
        deterministic: bool = True,
        infos: Sequence[Mapping[str, Any] | None] | None = None,
        states: Sequence[Any] | None = None,
        agents: Sequence[Sequence[str] | None] | None = None,
    ) -> list[dict[str, Any]]:
        """:meth:`predict` for several real steps at once (e.g. one per env copy).

        Rounds are drawn in the given order (so ``order="random"`` permutations come from the
        generator as ``len(observations)`` calls of :meth:`predict` would draw them) and played
        with :meth:`play_rounds`: one model query per sub-step for all of them.

        :return: one ``{agent: action}`` per real step.
        """
        if states is not None and self.encoder.includes_state and any(s is None for s in states):
            raise ValueError("This policy observes the global state: pass state=env.state().")
        rounds = self.new_rounds(observations, infos, states, agents)
        self.play_rounds(rounds, deterministic)
        return rounds.joint_actions()

    # ------------------------------------------------------------------ exact distributions
    def action_probabilities(self, rounds: RoundBatch) -> np.ndarray:
        """The policy's distribution over the common (discrete) action space at a round's sub-step.

        :param rounds: one round, not complete. Value-based models (DQN, QR-DQN) are greedy:
            their distribution is one-hot.
        """
        if not isinstance(self.encoder.action_space, spaces.Discrete):
            raise TypeError("action_probabilities() needs a Discrete common action space.")
        policy = self.model.policy
        observation = rounds.observe()
        if hasattr(policy, "get_distribution"):
            obs_tensor, _ = policy.obs_to_tensor(observation)
            kwargs = {"action_masks": rounds.action_masks()} if self._uses_masks else {}
            with th.no_grad():
                dist = policy.get_distribution(obs_tensor, **kwargs)  # type: ignore[operator]
            return dist.distribution.probs.cpu().numpy().reshape(-1)
        action, _ = self.model.predict(observation, deterministic=True)
        probs = np.zeros(self.encoder.action_space.n)
        probs[int(np.asarray(action).reshape(-1)[0])] = 1.0
        return probs

    def joint_action_probabilities(
        self, observations: Mapping[str, Any], infos: Mapping[str, Any] | None = None, state: Any = None
    ) -> np.ndarray:
        """Exact joint action distribution of one real step, by enumerating the rounds.

        Defined for Discrete agents that are all live. Axis ``i`` is the ``i``-th agent of the
        rounds' own action (``possible_agents[i]``; with teams, the ``i``-th learner); common
        actions outside an agent's range count for the action they execute.
        With ``order="random"`` the result averages over all acting orders (uniform).

        :return: array of shape ``(k_1, ..., k_n)`` summing to 1.
        """
        live = live_agents(self.encoder.agents, list(observations))
        if live != list(self.encoder.agents):
            raise ValueError("joint_action_probabilities() needs every possible agent to be live.")
        agent_spaces = [self.encoder.actions.agent_spaces[a] for a in live]
        if not all(isinstance(s, spaces.Discrete) for s in agent_spaces):
            raise TypeError("joint_action_probabilities() needs Discrete agents.")
        shape = tuple(int(s.n) for s in agent_spaces)  # type: ignore[attr-defined]
        orders = (
            [list(p) for p in itertools.permutations(live)]
            if self.options.order == "random"
            else [self.options.draw_order(live, self._rng)]
        )
        total = np.zeros(shape)
        for order in orders:
            total += self._enumerate(observations, infos, state, order, prefix=[], prob=1.0, shape=shape)
        return total / len(orders)

    def _enumerate(
        self,
        observations: Mapping[str, Any],
        infos: Mapping[str, Any] | None,
        state: Any,
        order: list[str],
        prefix: list[int],
        prob: float,
        shape: tuple[int, ...],
    ) -> np.ndarray:
        rounds = self.new_rounds([observations], [infos], None if state is None else [state], orders=[order])
        for choice in prefix:
            rounds.act(np.array([choice]))
        result = np.zeros(shape)
        if rounds.complete[0]:
            joint = rounds.joint_actions()[0]
            spaces_ = self.encoder.actions.agent_spaces
            index = tuple(int(joint[a]) - int(spaces_[a].start) for a in self.encoder.agents)  # type: ignore[attr-defined]
            result[index] = prob
            return result
        for choice, p in enumerate(self.action_probabilities(rounds)):
            if p > 0.0:
                result += self._enumerate(observations, infos, state, order, [*prefix, choice], prob * p, shape)
        return result

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path) -> Path:
        """Save the model with the options and the encoder's description, in one zip.

        The file is the SB3 model's zip (``PPO.load`` still reads it) plus an entry
        ``seqmarl.json``; it is written atomically (never a partial file).

        :param path: the file (``.zip`` is added when it has no suffix, as SB3 does).
        :return: the path written.
        :raises ValueError: if an option is a callable that cannot be named by import path.
        """
        payload = {
            "format": _FORMAT,
            "version": _VERSION,
            "algorithm": import_path(type(self.model), "The model's class"),
            "options": self.options.to_dict(),
            "encoder": self.encoder.describe(),
        }
        path = Path(path)
        if not path.suffix:
            path = path.with_suffix(".zip")
        with atomic_path(path) as tmp:
            self.model.save(tmp)
            with zipfile.ZipFile(tmp, "a") as archive:
                archive.writestr(POLICY_ENTRY, json.dumps(payload, indent=1))
        return path

    @classmethod
    def load(
        cls, path: str | Path, env: Any = None, device: str | th.device = "auto", seed: int | None = None
    ) -> JointPolicy:
        """Load a policy written by :meth:`save`: the model, its options and its encoder.

        :param path: the file.
        :param env: optionally the env it will act in (PettingZoo, ``SequentialEnv`` or vec env),
            checked against the saved agents, spaces and options.
        :param device: torch device of the model.
        :param seed: seed of the generator of random acting orders.
        :raises ValueError: for a file that is not a saved policy, or an ``env`` that differs
            (naming the first mismatch).
        """
        path = Path(path)
        if not path.exists() and not path.suffix and path.with_suffix(".zip").exists():
            path = path.with_suffix(".zip")
        payload = read_policy_entry(path)
        if payload is None:
            raise ValueError(
                f"{path} is a Stable-Baselines3 model without seqmarl's options (not written by "
                "JointPolicy.save): load it with its algorithm (e.g. PPO.load) and build "
                "JointPolicy(model, env, order=..., ...) with the options it was trained with."
            )
        if payload.get("format") != _FORMAT or int(payload.get("version", 0)) > _VERSION:
            raise ValueError(
                f"{path} holds a {payload.get('format')!r} v{payload.get('version')} entry this seqmarl cannot read."
            )
        options = SequentialOptions.from_dict(payload["options"])
        encoder = SequentialEncoder.from_description(payload["encoder"])
        if env is not None:
            check_env_matches(env, encoder, options)
        algorithm = import_object(payload["algorithm"])
        try:
            model = algorithm.load(path, device=device)
        except Exception as exc:  # SB3 raises many kinds for a file it cannot read
            raise ValueError(f"{path} could not be loaded by {algorithm.__name__}.load: {exc}") from exc
        return cls(model, options=options, encoder=encoder, seed=seed)


def read_policy_entry(path: str | Path) -> dict[str, Any] | None:
    """The ``seqmarl.json`` entry of a saved policy, or ``None`` for a plain SB3 zip.

    :raises ValueError: for a file that is not a readable zip, naming it.
    """
    what = "a readable saved model (an SB3 zip)"
    entries = read_archive(path, what)  # every entry's checksum
    if "data" not in entries:  # a truncated file may still show a zip nested in it (torch's weights)
        raise ValueError(f"{path} is not {what}: it is truncated, corrupted or no SB3 model file (no 'data' entry).")
    if POLICY_ENTRY not in entries:
        return None
    try:
        return json.loads(entries[POLICY_ENTRY])
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not a readable saved model: its {POLICY_ENTRY} is not JSON ({exc}).") from exc


def check_env_matches(env: Any, encoder: SequentialEncoder, options: SequentialOptions) -> None:
    """Check that ``env`` is (a sequential wrapper of) the env a policy was trained on.

    :raises ValueError: naming the first mismatch of agents, spaces or options.
    """
    parts = sequential_parts(env)
    if parts is not None:
        other, other_options = parts
        # the agents and spaces first: another env is named as such, not as another option
        spaces_of = other.observation_spaces, other.actions.agent_spaces
        encoder.check_spaces(other.agents, spaces_of[0].__getitem__, spaces_of[1].__getitem__)
        for name in SequentialOptions.keys():
            if getattr(other_options, name) != getattr(options, name):
                raise ValueError(
                    f"The env was wrapped with {name}={getattr(other_options, name)!r}, but the policy was "
                    f"trained with {name}={getattr(options, name)!r}: wrap it with the policy's options "
                    "(policy.options) or pass the PettingZoo env."
                )
        return
    par_env = as_parallel_env(env)
    agents = learner_agents(par_env.possible_agents, options)  # a team: the policy's agents are the learners
    encoder.check_spaces(agents, par_env.observation_space, par_env.action_space, getattr(par_env, "state_space", None))
