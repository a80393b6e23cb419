"""Network layers that read the sequential observation: attention over the previous agents' actions.

:class:`AgentAttentionExtractor` is the paper's MHA module (Sec. 4.2, Fig. 2) as an SB3
``BaseFeaturesExtractor``, so every SB3 / sb3-contrib algorithm takes it through
``policy_kwargs``. It reads the observation by the env's
:class:`~seqmarl.sequential.layout.ObservationLayout` (a small value that is saved with the
model, not a pickled encoder).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, NatureCNN
from torch import nn

from seqmarl.sequential.encoding import SequentialEncoder
from seqmarl.sequential.layout import ObservationLayout
from seqmarl.sequential.vec_env import sequential_parts


def layout_of(env: Any) -> ObservationLayout:
    """The observation layout of a sequential env, a VecEnv of them, an encoder or a layout.

    :raises TypeError: for anything that is not (built on) a sequential env.
    """
    if isinstance(env, ObservationLayout):
        return env
    if isinstance(env, Mapping):
        return ObservationLayout.from_dict(env)
    if isinstance(env, SequentialEncoder):
        return env.observation_layout
    parts = sequential_parts(env)
    if parts is not None:
        return parts[0].observation_layout
    raise TypeError(
        f"{type(env).__name__} is not a SequentialEnv (nor a vec env of them): the extractor reads the sequential "
        "observation layout. Wrap the PettingZoo env with seqmarl.SequentialEnv (or "
        "make_sequential_vec_env) and pass that env, or its `encoder`."
    )


def _layout_argument(cls: type, layout: Any) -> ObservationLayout:
    """The layout an extractor is given (``layout=``: an ``ObservationLayout`` or its ``to_dict()``)."""
    if layout is None:
        raise TypeError(
            f"{cls.__name__} needs the env's encoder (its observation layout): use "
            f"policy_kwargs={cls.__name__}.policy_kwargs(env), or pass "
            "features_extractor_kwargs=dict(layout=env.encoder.observation_layout)."
        )
    if not isinstance(layout, ObservationLayout | Mapping):
        raise TypeError(
            f"layout must be the env's ObservationLayout (env.encoder.observation_layout), got {type(layout).__name__}."
        )
    return layout_of(layout)


def _check_space(observation_space: spaces.Space, layout: ObservationLayout) -> None:
    if isinstance(observation_space, spaces.Dict):
        ok = layout.observation_mode == "dict" and set(observation_space.spaces) == set(layout.parts)
    else:
        ok = layout.observation_mode == "flat" and observation_space.shape == (layout.obs_dim,)
    if not ok:
        raise ValueError(
            f"The model's observation space {observation_space} is not this SequentialEnv's (the layout the "
            f"extractor was given: {layout}): the extractor only reads observations of that env."
        )


def agent_position_code(index: th.Tensor, dim: int) -> th.Tensor:
    """Fixed sinusoidal code of agent indices (no parameters, so nothing grows with ``n_agents``).

    :param index: integer tensor of agent indices, any shape.
    :param dim: code size (even).
    :return: float tensor of shape ``(*index.shape, dim)``.
    """
    half = dim // 2
    # Periods from 4 to ~4 * 64**(1): distinct codes for hundreds of agents.
    freqs = th.exp(-math.log(64.0) * th.arange(half, dtype=th.float32, device=index.device) / max(half, 1))
    angles = index.to(th.float32)[..., None] * (0.5 * math.pi) * freqs
    return th.cat([th.sin(angles), th.cos(angles)], dim=-1)


class AgentAttentionExtractor(BaseFeaturesExtractor):
    """Attention from the acting agent over the agents that already acted this round.

    Each agent slot of the sequential observation (acted flag + action encoding) plus a fixed
    code of the agent's index becomes a token. The query is built from the acting agent (its
    index code and its own-observation features); keys/values are the tokens of the agents that
    already acted this round, plus one learned "nobody" token so that the first agent of a round
    gets a defined output. Agents that have not acted yet (the acting agent included) or that
    departed are masked out and their tokens are zeroed: they cannot change the output.
    The output is ``[own-observation features, attention features]``; no parameter depends on
    the number of agents (only the first layer's input grows with the env's own observation).

    .. code-block:: python

        env = SequentialEnv(simple_spread_v3.parallel_env(N=3))
        model = PPO("MlpPolicy", env, policy_kwargs=AgentAttentionExtractor.policy_kwargs(env))
        model.learn(10_000)

    :param observation_space: the sequential env's observation space (flat or dict mode).
    :param layout: the env's observation layout (``env.encoder.observation_layout``, or its
        ``to_dict()``), the single source of where the parts are.
    :param n_heads: attention heads (paper, Table 8: 3).
    :param latent_dim: size of each head's query/key/value (paper: 4).
    :param features_dim: output size, own features plus ``n_heads * latent_dim`` attention features.
    :param own_hidden: hidden sizes of the own-observation branch.
    :param id_dim: size of the fixed agent-index code (even).
    :param cnn_features: with image observations (dict mode), the output size of the NatureCNN
        that reads them before the own-observation branch.
    """

    agent_codes: th.Tensor

    def __init__(
        self,
        observation_space: spaces.Space,
        layout: ObservationLayout | Mapping[str, Any] | None = None,
        n_heads: int = 3,
        latent_dim: int = 4,
        features_dim: int = 128,
        own_hidden: tuple[int, ...] | list[int] = (64,),
        id_dim: int = 8,
        cnn_features: int = 256,
    ) -> None:
        layout = _layout_argument(type(self), layout)
        if not layout.share_actions:
            raise ValueError(
                "This SequentialEnv hides the previous agents' actions (share_actions=False): there is "
                "nothing to attend over. Use share_actions=True, or the default MlpPolicy for the baseline."
            )
        if not layout.agent_id:
            raise ValueError(
                "This SequentialEnv leaves the acting agent's id out (agent_id=False), which the attention "
                "extractor's queries are made from: use agent_id=True, or the default MlpPolicy."
            )
        _check_space(observation_space, layout)
        if n_heads < 1 or latent_dim < 1 or id_dim < 2 or id_dim % 2:
            raise ValueError("n_heads and latent_dim must be >= 1, id_dim an even number >= 2.")
        attention_dim = n_heads * latent_dim
        own_dim = features_dim - attention_dim
        if own_dim < 1:
            raise ValueError(
                f"features_dim={features_dim} leaves no room for own-observation features next to the "
                f"{attention_dim} attention features (n_heads * latent_dim): increase features_dim."
            )
        super().__init__(observation_space, features_dim)
        self.layout = layout
        self.n_heads, self.latent_dim, self.id_dim = n_heads, latent_dim, id_dim
        self.attention_dim, self.own_dim = attention_dim, own_dim
        self.register_buffer("agent_codes", agent_position_code(th.arange(layout.n_agents), id_dim), persistent=False)

        layers: list[nn.Module] = []
        # an image observation (dict mode) goes through SB3's NatureCNN first: attention over a CNN
        self.cnn: NatureCNN | None = None
        own_features = layout.own_obs_dim
        if layout.image_shape is not None:
            image_space = spaces.Box(0, 255, layout.image_shape, dtype=np.uint8)
            self.cnn = NatureCNN(image_space, features_dim=cnn_features)
            own_features = cnn_features
        in_dim = own_features + id_dim + layout.state_dim
        for size in own_hidden:
            layers += [nn.Linear(in_dim, size), nn.ReLU()]
            in_dim = size
        layers += [nn.Linear(in_dim, own_dim), nn.ReLU()]
        self.own_net = nn.Sequential(*layers)

        self.token_net = nn.Linear(layout.slot_dim + id_dim, attention_dim)
        self.nobody = nn.Parameter(th.zeros(attention_dim))
        self.query_net = nn.Linear(own_dim + id_dim, attention_dim)
        self.key_net = nn.Linear(attention_dim, attention_dim)
        self.value_net = nn.Linear(attention_dim, attention_dim)
        self.out_net = nn.Linear(attention_dim, attention_dim)

    @classmethod
    def policy_kwargs(cls, env: Any, **extractor_kwargs: Any) -> dict[str, Any]:
        """``policy_kwargs`` that plug this extractor into any SB3 policy for ``env``.

        :param env: a ``SequentialEnv``, a VecEnv of them, their encoder or its layout.
        :param extractor_kwargs: ``n_heads``, ``latent_dim``, ``features_dim``, ``own_hidden``, ``id_dim``.
        """
        return {
            "features_extractor_class": cls,
            "features_extractor_kwargs": {"layout": layout_of(env).to_dict(), **extractor_kwargs},
        }

    def branches(self, observations: Any) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """The extractor's parts, for policies that treat them separately (regularized T-PPO).

        :return: ``(own features, attention features, attention weights)``; the weights have
            shape ``(batch, n_heads, 1 + n_agents)``, column 0 being the "nobody" token.
        """
        parts = self.layout.split(observations)
        agent_id = parts["agent_id"].float()
        acting = agent_id.argmax(dim=-1)
        acting_code = self.agent_codes[acting]
        image = parts["observation"].float()  # SB3 has divided an image by 255 already
        own_inputs = [image if self.cnn is None else self.cnn(image), acting_code]
        if "state" in parts:
            own_inputs.append(parts["state"].float())
        own = self.own_net(th.cat(own_inputs, dim=-1))

        slots = parts["slots"].float()  # (batch, n_agents, slot_dim); column 0 = acted
        acted = slots[..., 0] > 0.5
        batch = slots.shape[0]
        codes = self.agent_codes.unsqueeze(0).expand(batch, -1, -1)
        # Zeroing the tokens of agents that did not act makes them inert even before masking.
        tokens = th.cat([slots, codes], dim=-1) * acted.unsqueeze(-1).float()
        embedded = th.cat([self.nobody.expand(batch, 1, -1), self.token_net(tokens)], dim=1)
        valid = th.cat([th.ones(batch, 1, dtype=th.bool, device=acted.device), acted], dim=1)

        def heads(x: th.Tensor) -> th.Tensor:  # (batch, tokens, H*d) -> (batch, H, tokens, d)
            return x.view(batch, -1, self.n_heads, self.latent_dim).transpose(1, 2)

        query = heads(self.query_net(th.cat([own, acting_code], dim=-1)).unsqueeze(1))
        keys, values = heads(self.key_net(embedded)), heads(self.value_net(embedded))
        scores = (query @ keys.transpose(-1, -2)).squeeze(2) / math.sqrt(self.latent_dim)
        scores = scores.masked_fill(~valid.unsqueeze(1), float("-inf"))
        weights = th.softmax(scores, dim=-1)  # (batch, H, 1 + n)
        # Masked weights are exactly 0; where() also keeps a NaN/inf token from leaking as 0 * inf.
        values = th.where(valid[:, None, :, None], values, th.zeros_like(values))
        attended = (weights.unsqueeze(-1) * values).sum(dim=2)  # (batch, H, d)
        attention = self.out_net(attended.reshape(batch, self.attention_dim))
        return own, attention, weights

    def forward(self, observations: Any) -> th.Tensor:
        own, attention, _ = self.branches(observations)
        return th.cat([own, attention], dim=-1)


class ActionConditionedExtractor(BaseFeaturesExtractor):
    """The sequential observation plus the own observation multiplied by who acts and what was chosen.

    Output: ``[observation, vec(own (outer product) (1, agent_id, slots))]``. The outer product gives the
    policy and the critic one feature per (own-observation entry, previous action) pair, so a later
    agent's answer to each earlier choice is learned by its own weights instead of being
    averaged over choices by a shared MLP. Without it, a plain MLP starts by giving every agent of
    a round the same action per observation (measured on the paper's multi-task game: the second
    agent's policy after a_1 = 0 tracked the first agent's), which is exactly the coordination
    trap of decentralized learners. Feature count grows as own_dim * n_agents * slot_dim: meant
    for small games; use :class:`AgentAttentionExtractor` for many agents.

    .. code-block:: python

        model = PPO("MlpPolicy", env, policy_kwargs=ActionConditionedExtractor.policy_kwargs(env))

    :param observation_space: the sequential env's observation space (flat or dict mode).
    :param layout: the env's observation layout (``env.encoder.observation_layout`` or its ``to_dict()``).
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        layout: ObservationLayout | Mapping[str, Any] | None = None,
    ) -> None:
        layout = _layout_argument(type(self), layout)
        _check_space(observation_space, layout)
        if layout.image_shape is not None:
            raise ValueError(
                "ActionConditionedExtractor multiplies every observation entry by every previous action: with "
                "image observations use AgentAttentionExtractor (a CNN, then attention) or MultiInputPolicy."
            )
        n = layout.n_agents
        context = 1 + n * layout.agent_id + (n * layout.slot_dim if layout.share_actions else 0)
        super().__init__(observation_space, features_dim=layout.obs_dim + layout.own_obs_dim * context)
        self.layout = layout

    @classmethod
    def policy_kwargs(cls, env: Any) -> dict[str, Any]:
        """``policy_kwargs`` that plug this extractor into any SB3 policy for ``env``."""
        return {"features_extractor_class": cls, "features_extractor_kwargs": {"layout": layout_of(env).to_dict()}}

    def forward(self, observations: Any) -> th.Tensor:
        if isinstance(observations, dict):
            flat = th.cat([observations[name].flatten(1) for name in self.layout.parts], dim=1)
        else:
            flat = observations
        parts = self.layout.split(flat)
        own = parts["observation"]
        context = [th.ones_like(own[:, :1])] + ([parts["agent_id"]] if self.layout.agent_id else [])
        if "slots" in parts:
            context.append(parts["slots"].flatten(1))
        outer = own.unsqueeze(2) * th.cat(context, dim=1).unsqueeze(1)
        return th.cat([flat, outer.flatten(1)], dim=1)
