"""``DecentralizedPolicy``: one policy per agent that acts on the agent's own observation only."""

from __future__ import annotations

import hashlib
import io
import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch as th
from gymnasium import spaces
from torch import nn

from seqmarl import checks
from seqmarl.evaluation import EpisodeEndCallback, play_episodes
from seqmarl.files import read_archive, write_archive
from seqmarl.sequential.encoding import SequentialEncoder
from seqmarl.sequential.env import SequentialEnv
from seqmarl.sequential.options import SequentialOptions, TeamReward
from seqmarl.sequential.parallel import as_parallel_env
from seqmarl.sequential.serialization import space_from_dict, space_to_dict
from seqmarl.sequential.teams import learner_agents

BoxLoss = Literal["gaussian", "mse"]
_FORMAT = "seqmarl.DecentralizedPolicy"
_VERSION = 2
_META, _WEIGHTS = "policy.json", "weights.pt"


@dataclass
class DistillInfo:
    """What :func:`~seqmarl.distill` measured.

    :param curve: one entry per epoch: ``phase`` (``"bc"`` or ``"dagger-<k>"``), ``epoch``,
        ``train_loss``, ``valid_loss``, ``valid_agreement``.
    :param agreement: share of validation actions equal to the sequential policy's (Box: within
        0.1 in the [-1, 1]-normalized action space), with the restored best weights.
    :param joint_agreement: share of validation real steps on which every agent agrees.
    :param n_samples: agent decisions collected (BC and DAgger together).
    :param n_train: training decisions; ``n_valid`` validation decisions.
    :param collect_s: wall seconds spent rolling out the sequential policy; ``train_s`` training.
    :param wall_s: total wall seconds of :func:`~seqmarl.distill`; ``cpu_s`` its process CPU seconds.
    """

    curve: list[dict[str, Any]] = field(default_factory=list)
    agreement: float = float("nan")
    joint_agreement: float = float("nan")
    n_samples: int = 0
    n_train: int = 0
    n_valid: int = 0
    collect_s: float = 0.0
    train_s: float = 0.0
    wall_s: float = 0.0
    cpu_s: float = 0.0


class AgentNetworks(nn.Module):
    """Per-agent networks on padded own observations: one shared MLP with the agent id, or one each.

    Outputs logits (``Discrete``/``MultiDiscrete``, over the common action encoding) or the mean
    of a Gaussian in the [-1, 1]-normalized common ``Box``.
    """

    obs_mean: th.Tensor
    obs_std: th.Tensor

    def __init__(self, obs_dim: int, out_dim: int, n_agents: int, shared: bool, net_arch: Sequence[int]) -> None:
        super().__init__()
        self.shared, self.n_agents, self.out_dim = shared, n_agents, out_dim
        in_dim = obs_dim + (n_agents if shared else 0)

        def mlp() -> nn.Sequential:
            layers: list[nn.Module] = []
            size = in_dim
            for hidden in net_arch:
                layers += [nn.Linear(size, hidden), nn.ReLU()]
                size = hidden
            layers.append(nn.Linear(size, out_dim))
            return nn.Sequential(*layers)

        self.nets = nn.ModuleList([mlp()] if shared else [mlp() for _ in range(n_agents)])
        self.log_std = nn.Parameter(th.zeros(n_agents, out_dim))
        self.register_buffer("obs_mean", th.zeros(obs_dim))
        self.register_buffer("obs_std", th.ones(obs_dim))

    def forward(self, own: th.Tensor, agent: th.Tensor) -> th.Tensor:
        x = (own - self.obs_mean) / self.obs_std
        if self.shared:
            return self.nets[0](th.cat([x, nn.functional.one_hot(agent, self.n_agents).to(x.dtype)], dim=-1))
        out = own.new_zeros((own.shape[0], self.out_dim))
        for index in th.unique(agent).tolist():
            rows = agent == index
            out[rows] = self.nets[index](x[rows])
        return out


def evaluate_decentralized(
    policy: DecentralizedPolicy,
    env: Any,
    n_eval_episodes: int = 10,
    deterministic: bool = True,
    seed: int | None = None,
    return_episode_rewards: bool = False,
    episode_end_callback: EpisodeEndCallback | None = None,
) -> tuple[float, float] | tuple[list[float], list[int]]:
    """Team return of a decentralized policy in the original PettingZoo env.

    The counterpart of :func:`~seqmarl.evaluate_joint`, with the same episode seeding
    (episode ``i`` is reset with ``seed + i``) and team reward.

    :param episode_end_callback: called with each episode's last info dict (e.g. :class:`~seqmarl.evaluation.WinRate`).
    :return: ``(mean, std)`` of the team return, or ``(returns, lengths)``.
    """
    checks.count("n_eval_episodes", n_eval_episodes)
    par_env = policy.check_env(env)

    def act(observations: Mapping[str, Any], infos: Mapping[str, Any], live: list[str]) -> dict[str, Any]:
        return policy.predict({a: observations[a] for a in live}, deterministic, infos=infos)

    returns, lengths = play_episodes(
        par_env,
        policy.possible_agents,
        act,
        policy.options,
        n_eval_episodes,
        seed,
        episode_end_callback=episode_end_callback,
    )
    if return_episode_rewards:
        return returns, lengths
    return float(np.mean(returns)), float(np.std(returns))


class DecentralizedPolicy:
    """Decentralized execution: each agent acts on its own observation (and own action mask) only.

    Built by :func:`~seqmarl.distill` from a sequentially trained model. Own observations are
    flattened and padded by the same :class:`~seqmarl.SequentialEncoder` rules as in training.

    .. code-block:: python

        policy = seqmarl.distill(model, lambda: simple_spread_v3.parallel_env(), n_samples=50_000)
        actions = policy.predict(observations)        # {agent: action}, from own observations
        mean, std = policy.evaluate(simple_spread_v3.parallel_env(), n_eval_episodes=100)

    :param possible_agents: the env's ``possible_agents``.
    :param observation_spaces: each agent's observation space (as the PettingZoo env gives it).
    :param action_spaces: each agent's action space.
    :param shared: one network for all agents with the agent id as input (default), or one each.
    :param net_arch: hidden layer sizes.
    :param box_loss: ``"gaussian"`` (log-likelihood, learned std) or ``"mse"`` for ``Box`` actions.
    :param team_reward: how :meth:`evaluate` aggregates rewards (as ``SequentialEnv``'s option).
    :param device: torch device.
    :param options: the sequential options of the model it was distilled from, instead of
        ``team_reward`` (their team reward, and the ``learners`` / ``others`` of a team, are used).
    """

    def __init__(
        self,
        possible_agents: Sequence[str],
        observation_spaces: Mapping[str, spaces.Space],
        action_spaces: Mapping[str, spaces.Space],
        shared: bool = True,
        net_arch: Sequence[int] = (64, 64),
        box_loss: BoxLoss = "gaussian",
        team_reward: TeamReward = "mean",
        device: str | th.device = "cpu",
        options: SequentialOptions | None = None,
    ) -> None:
        if box_loss not in ("gaussian", "mse"):
            raise ValueError(f"box_loss must be 'gaussian' or 'mse', not {box_loss!r}.")
        self.observation_spaces = {a: observation_spaces[a] for a in possible_agents}
        self.action_spaces = {a: action_spaces[a] for a in possible_agents}
        # Only own_observation / action masks / action mapping are used: the same rules as training.
        self.encoder = SequentialEncoder(list(possible_agents), self.observation_spaces, self.action_spaces)
        self.shared, self.net_arch, self.box_loss = bool(shared), tuple(int(h) for h in net_arch), box_loss
        #: the options of evaluation: the team reward and, for a team, what the other agents do
        self.options = options if options is not None else SequentialOptions(team_reward=team_reward)
        self.team_reward = self.options.team_reward
        self.device = th.device(device)
        self.network = AgentNetworks(
            self.encoder.own_obs_dim,
            self.encoder.action_encoding_dim,
            self.encoder.n_agents,
            self.shared,
            self.net_arch,
        ).to(self.device)
        self._actions = self.encoder.actions
        self.info = DistillInfo()

    # ------------------------------------------------------------------ properties
    @property
    def possible_agents(self) -> tuple[str, ...]:
        return self.encoder.agents

    @property
    def discrete(self) -> bool:
        """Whether the agents have (Multi)Discrete actions (else ``Box``)."""
        return self.encoder.actions.kind != "box"

    # ------------------------------------------------------------------ inputs and outputs
    def agent_input(
        self, agent: str, observation: Any, info: Mapping[str, Any] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The network input of one agent: its padded own observation and its valid-action mask.

        Reads nothing but ``observation`` and ``info`` of this agent. Masks come from a
        ``Dict(observation, action_mask)`` observation or ``info["action_mask"]``, as in training.
        """
        if agent not in self.encoder.agent_index:
            raise ValueError(
                f"Unknown agent {agent!r}: this policy was distilled for {list(self.possible_agents)}. "
                "Use it in the env it was distilled in."
            )
        # The encoder applies exactly the training rules (flattening, padding, mask merging) and,
        # given only this agent's data, cannot see anyone else's.
        own, mask = self.encoder.agent_input(agent, observation, info)
        return np.asarray(own, dtype=np.float32), mask

    def outputs(self, own: np.ndarray, agent_index: np.ndarray) -> th.Tensor:
        """Raw network outputs (logits or Gaussian means) for a batch of own observations."""
        with th.no_grad():
            return self.network(
                th.as_tensor(own, dtype=th.float32, device=self.device),
                th.as_tensor(agent_index, dtype=th.long, device=self.device),
            )

    def common_actions(
        self, out: th.Tensor, masks: np.ndarray, agent_index: np.ndarray, deterministic: bool
    ) -> np.ndarray:
        """Actions in the common space from network outputs (``(batch, components)`` or ``(batch, dim)``)."""
        out = out.detach()
        if not self.discrete:
            mean = out
            if not deterministic:
                std = self.network.log_std.detach()[th.as_tensor(agent_index, device=self.device)].exp()
                mean = mean + std * th.randn_like(mean)
            return mean.clamp(-1.0, 1.0).cpu().numpy()
        logits = out.masked_fill(~th.as_tensor(masks, device=self.device), float("-inf"))
        offsets = self.encoder.component_offsets
        choices = []
        for c in range(len(offsets) - 1):
            part = logits[:, offsets[c] : offsets[c + 1]]
            if deterministic:
                choices.append(part.argmax(dim=-1))
            else:
                choices.append(th.distributions.Categorical(logits=part).sample())
        return th.stack(choices, dim=-1).cpu().numpy()

    def predict(
        self,
        observations: Mapping[str, Any],
        deterministic: bool = True,
        infos: Mapping[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Actions of the agents in ``observations``, each from its own observation only.

        :param observations: ``{agent: own observation}`` (the PettingZoo dict, or any subset).
        :param deterministic: greedy actions, or samples.
        :param infos: ``{agent: info}``; an agent's own ``"action_mask"`` is honoured.
        :return: ``{agent: action}`` in each agent's own action space.
        """
        return self.predict_batch([observations], deterministic, [infos])[0]

    def predict_batch(
        self,
        observations: Sequence[Mapping[str, Any]],
        deterministic: bool = True,
        infos: Sequence[Mapping[str, Any] | None] | None = None,
    ) -> list[dict[str, Any]]:
        """:meth:`predict` for several observation dicts (e.g. one per env copy), in one network call.

        Every agent of every dict is one row of the batch; rows are independent (each agent sees
        only its own observation and info), so the greedy actions are those of :meth:`predict`.

        :param observations: ``{agent: own observation}`` dicts.
        :param deterministic: greedy actions, or samples.
        :param infos: one ``{agent: info}`` dict (or ``None``) per observation dict.
        :return: one ``{agent: action}`` per observation dict.
        """
        if infos is not None and len(infos) != len(observations):
            raise ValueError(f"infos has {len(infos)} entries for {len(observations)} observation dicts.")
        own, masks, index, where = [], [], [], []
        for i, step_observations in enumerate(observations):
            if not isinstance(step_observations, Mapping):
                raise TypeError(
                    f"observations must be a dict {{agent: observation}}, got {type(step_observations).__name__}."
                )
            step_infos = infos[i] if infos is not None else None
            for agent in step_observations:
                info = step_infos.get(agent) if isinstance(step_infos, Mapping) else None
                agent_own, agent_mask = self.agent_input(agent, step_observations[agent], info)
                own.append(agent_own)
                masks.append(agent_mask)
                index.append(self.encoder.agent_index[agent])
                where.append((i, agent))
        results: list[dict[str, Any]] = [{} for _ in observations]
        if not own:
            return results
        index_array, mask_array = np.asarray(index, dtype=np.int64), np.stack(masks)
        out = self.outputs(np.stack(own), index_array)
        choices = self.common_actions(out, mask_array, index_array, deterministic)
        # The encoder's action rules (to_agent_action), applied to all rows at once.
        executed, _ = self._actions.to_agent(index_array, choices, mask_array)
        for row, (i, agent) in enumerate(where):
            results[i][agent] = self._actions.value(int(index_array[row]), executed[row])
        return results

    # ------------------------------------------------------------------ evaluation
    evaluate = evaluate_decentralized  # policy.evaluate(env, ...) is evaluate_decentralized(policy, env, ...)

    def check_env(self, env: Any) -> Any:
        """The PettingZoo env of ``env``, after checking it is the env this policy was made for.

        :raises ValueError: for other agents or other spaces.
        """
        par_env = env.parallel_env if isinstance(env, SequentialEnv) else as_parallel_env(env)
        if tuple(learner_agents(par_env.possible_agents, self.options)) != self.possible_agents:
            raise ValueError(
                f"The env's agents {list(par_env.possible_agents)} differ from the policy's "
                f"{list(self.possible_agents)}: use the env the policy was distilled in."
            )
        for agent in self.possible_agents:
            if par_env.observation_space(agent) != self.observation_spaces[agent] or (
                par_env.action_space(agent) != self.action_spaces[agent]
            ):
                raise ValueError(
                    f"Agent {agent!r} has other spaces in this env (observation {par_env.observation_space(agent)}, "
                    f"action {par_env.action_space(agent)}) than the policy was distilled for "
                    f"({self.observation_spaces[agent]}, {self.action_spaces[agent]})."
                )
        return par_env

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path) -> Path:
        """Save the networks, the spaces and the distillation record to one file, atomically.

        The file is a zip of ``policy.json`` (agents, spaces, settings, record and the SHA-256 of
        the weights) and ``weights.pt`` (the network's ``state_dict``, which :meth:`load` reads
        with torch's ``weights_only`` loader: no pickled Python objects).

        :return: the path written.
        """
        buffer = io.BytesIO()
        th.save(self.network.state_dict(), buffer)
        weights = buffer.getvalue()
        meta = {
            "format": _FORMAT,
            "version": _VERSION,
            "possible_agents": list(self.possible_agents),
            "observation_spaces": {a: space_to_dict(s) for a, s in self.observation_spaces.items()},
            "action_spaces": {a: space_to_dict(s) for a, s in self.action_spaces.items()},
            "config": {
                "shared": self.shared,
                "net_arch": list(self.net_arch),
                "box_loss": self.box_loss,
                "team_reward": self.options.to_dict()["team_reward"],
            },
            "options": self.options.to_dict(),
            "info": asdict(self.info),
            "weights_sha256": hashlib.sha256(weights).hexdigest(),
        }
        return write_archive(path, {_META: json.dumps(meta, indent=1).encode(), _WEIGHTS: weights})

    @classmethod
    def load(cls, path: str | Path, device: str | th.device = "cpu") -> DecentralizedPolicy:
        """Load a policy written by :meth:`save`.

        :raises ValueError: naming the file, if it is missing, truncated, corrupted (checksums and
            the weights' SHA-256) or not a saved ``DecentralizedPolicy``.
        """
        what = "a file written by DecentralizedPolicy.save()"
        entries = read_archive(path, what)
        if _META not in entries or _WEIGHTS not in entries:
            raise ValueError(f"{path} is not {what}: it is truncated or another file (no {_META} / {_WEIGHTS}).")
        try:
            meta = json.loads(entries[_META])
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path} is not {what}: its {_META} is not JSON ({exc}).") from exc
        if meta.get("format") != _FORMAT:
            raise ValueError(f"{path} is not {what}.")
        if int(meta.get("version", 0)) > _VERSION:
            raise ValueError(f"{path} was written by a newer seqmarl (format version {meta['version']}).")
        if hashlib.sha256(entries[_WEIGHTS]).hexdigest() != meta.get("weights_sha256"):
            raise ValueError(f"{path} is corrupted: its weights do not match their SHA-256.")
        config = dict(meta["config"])
        # callables (a team reward, the others' policy) are stored by import path
        config["team_reward"] = SequentialOptions.from_dict({"team_reward": config["team_reward"]}).team_reward
        if "options" in meta:
            config["options"] = SequentialOptions.from_dict(meta["options"])
        agents = meta["possible_agents"]
        policy = cls(
            agents,
            {a: space_from_dict(meta["observation_spaces"][a]) for a in agents},
            {a: space_from_dict(meta["action_spaces"][a]) for a in agents},
            device=device,
            **config,
        )
        state = th.load(io.BytesIO(entries[_WEIGHTS]), map_location=device, weights_only=True)
        policy.network.load_state_dict(state)
        policy.info = DistillInfo(**meta["info"])
        return policy
