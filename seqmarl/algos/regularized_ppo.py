"""Regularized T-PPO (the paper's Sec. 4.2, Fig. 2): main branch + MHA branch, KL and L1 terms.

The actor's logits (and the critic's value) are a sum of two parts: a *main* part that sees only
the acting agent's own observation, and an *MHA* part that also sees the attention over the
previous agents' actions (:class:`~seqmarl.AgentAttentionExtractor`). Training samples from the
combined policy ``pi_T``; two regularizers keep agents from over-relying on the others:

- ``kl_coef * KL(pi_T || pi_main)``, with ``pi_main`` the policy of the main part alone;
- ``l1_coef * |V_mha|``, the L1 norm of the critic's MHA part.

Paper defaults (Table 8): 3 heads, latent dimension 4, weight 0.001, entropy weight 0.01.

.. code-block:: python

    env = make_sequential_vec_env(lambda: simple_spread_v3.parallel_env(), n_envs=8)
    model = RegularizedPPO("AttentionPolicy", env, gamma=transformed_gamma(0.99, 3))
    model.learn(100_000)   # JointPolicy, evaluate_joint and distill work as with PPO

This is optional: plain ``PPO("MlpPolicy", env, policy_kwargs=AgentAttentionExtractor.policy_kwargs(env))``
is the unregularized T-PPO.
"""

from __future__ import annotations

import copy
from typing import Any, ClassVar

import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.distributions import Distribution
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from torch import nn

from seqmarl.torch_layers import AgentAttentionExtractor, layout_of


def _mlp(in_dim: int, sizes: list[int], activation: type[nn.Module]) -> tuple[nn.Sequential, int]:
    layers: list[nn.Module] = []
    for size in sizes:
        layers += [nn.Linear(in_dim, size), activation()]
        in_dim = size
    return nn.Sequential(*layers), in_dim


class MainMHANetwork(nn.Module):
    """SB3 ``mlp_extractor`` with a main and an MHA branch for the actor and for the critic.

    Its input is the :class:`~seqmarl.AgentAttentionExtractor` output ``[own, attention]``. The
    main branch reads ``own`` only; the MHA branch reads both. Each latent is
    ``[main latent, MHA latent]``: SB3's linear ``action_net`` / ``value_net`` on it are exactly
    the sum of a main part and an MHA part, which is what the regularizers act on.

    :param own_dim: size of the extractor's own-observation features (its first columns).
    :param features_dim: size of the extractor's output.
    :param net_arch: hidden sizes, a list (actor and critic) or ``dict(pi=[...], vf=[...])``.
    :param activation_fn: activation class.
    """

    def __init__(
        self,
        own_dim: int,
        features_dim: int,
        net_arch: list[int] | dict[str, list[int]],
        activation_fn: type[nn.Module] = nn.Tanh,
    ) -> None:
        super().__init__()
        pi_arch = list(net_arch.get("pi", []) if isinstance(net_arch, dict) else net_arch)
        vf_arch = list(net_arch.get("vf", []) if isinstance(net_arch, dict) else net_arch)
        self.own_dim = own_dim
        self.pi_main, pi_main_dim = _mlp(own_dim, pi_arch, activation_fn)
        self.pi_mha, pi_mha_dim = _mlp(features_dim, pi_arch, activation_fn)
        self.vf_main, vf_main_dim = _mlp(own_dim, vf_arch, activation_fn)
        self.vf_mha, vf_mha_dim = _mlp(features_dim, vf_arch, activation_fn)
        #: size of the main part of each latent (its first columns)
        self.main_dim_pi, self.main_dim_vf = pi_main_dim, vf_main_dim
        self.latent_dim_pi = pi_main_dim + pi_mha_dim
        self.latent_dim_vf = vf_main_dim + vf_mha_dim

    def forward(self, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        return th.cat([self.pi_main(features[..., : self.own_dim]), self.pi_mha(features)], dim=-1)

    def forward_critic(self, features: th.Tensor) -> th.Tensor:
        return th.cat([self.vf_main(features[..., : self.own_dim]), self.vf_mha(features)], dim=-1)


def _kl(p: Distribution, q: Distribution) -> th.Tensor:
    """Per-sample ``KL(p || q)`` of two SB3 distributions of the same kind."""
    dist_p, dist_q = p.distribution, q.distribution
    if isinstance(dist_p, list):  # MultiCategorical: independent components
        assert isinstance(dist_q, list)
        return th.stack([th.distributions.kl_divergence(a, b) for a, b in zip(dist_p, dist_q, strict=True)]).sum(0)
    kl = th.distributions.kl_divergence(dist_p, dist_q)  # type: ignore[arg-type]
    return kl.sum(-1) if kl.dim() > 1 else kl  # DiagGaussian: sum over action dims


class RegularizedAttentionPolicy(ActorCriticPolicy):
    """Actor-critic policy of the regularized T-PPO (main + MHA branches, KL / L1 regularizers).

    Needs :class:`~seqmarl.AgentAttentionExtractor` as features extractor (shared by actor and
    critic); :class:`RegularizedPPO` sets it up. Actions are sampled from the combined policy.

    :param kl_coef: weight of ``KL(pi_T || pi_main)`` (paper: 0.001).
    :param l1_coef: weight of the L1 norm of the critic's MHA part (paper: 0.001).
    :param args: forwarded to ``ActorCriticPolicy``.
    :param kwargs: forwarded to ``ActorCriticPolicy``.
    """

    def __init__(self, *args: Any, kl_coef: float = 1e-3, l1_coef: float = 1e-3, **kwargs: Any) -> None:
        if kl_coef < 0 or l1_coef < 0:
            raise ValueError(f"kl_coef and l1_coef must be >= 0, got {kl_coef} and {l1_coef}.")
        self.kl_coef, self.l1_coef = float(kl_coef), float(l1_coef)
        #: set by RegularizedPPO.train() to the entropy weight: the entropy term then carries the
        #: regularizers (see :meth:`evaluate_actions`)
        self.regularizer_scale: float | None = None
        #: (sum of KL, sum of |V_mha|, sum of entropy, samples) since the last reset, for logging
        self.regularizer_stats = [0.0, 0.0, 0.0, 0]
        super().__init__(*args, **kwargs)
        if not isinstance(self.features_extractor, AgentAttentionExtractor) or not self.share_features_extractor:
            raise TypeError(
                "RegularizedAttentionPolicy needs one shared AgentAttentionExtractor: pass "
                "policy_kwargs=AgentAttentionExtractor.policy_kwargs(env) (RegularizedPPO does this)."
            )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(kl_coef=self.kl_coef, l1_coef=self.l1_coef)
        return data

    def _build_mlp_extractor(self) -> None:
        extractor = self.features_extractor
        assert isinstance(extractor, AgentAttentionExtractor)
        self.mlp_extractor = MainMHANetwork(  # type: ignore[assignment]
            extractor.own_dim, self.features_dim, self.net_arch, self.activation_fn
        ).to(self.device)

    def _parts(self, obs: th.Tensor) -> tuple[Distribution, Distribution, th.Tensor, th.Tensor]:
        """Combined and main action distributions, the value and the critic's MHA part."""
        features = self.extract_features(obs)
        latent_pi, latent_vf = self.mlp_extractor(features)
        net = self.mlp_extractor
        assert isinstance(net, MainMHANetwork)
        # SB3 reuses one Distribution object per policy: copy it before building the second one.
        combined = copy.copy(self._get_action_dist_from_latent(latent_pi))
        main_only = th.cat([latent_pi[..., : net.main_dim_pi], th.zeros_like(latent_pi[..., net.main_dim_pi :])], -1)
        main = self._get_action_dist_from_latent(main_only)
        values = self.value_net(latent_vf)
        value_mha = latent_vf[..., net.main_dim_vf :] @ self.value_net.weight[:, net.main_dim_vf :].T
        return combined, main, values, value_mha

    def regularizers(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Per-sample ``KL(pi_T || pi_main)`` and ``|V_mha|`` (unweighted)."""
        combined, main, _, value_mha = self._parts(obs)
        return _kl(combined, main), value_mha.abs().sum(-1)

    def evaluate_actions(self, obs: Any, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
        combined, main, values, value_mha = self._parts(obs)
        log_prob = combined.log_prob(actions)
        entropy = combined.entropy()
        if self.regularizer_scale is None:
            return values, log_prob, entropy
        kl = _kl(combined, main)
        l1 = value_mha.abs().sum(-1)
        assert entropy is not None
        self.regularizer_stats[0] += float(kl.detach().sum())
        self.regularizer_stats[1] += float(l1.detach().sum())
        self.regularizer_stats[2] += float(entropy.detach().sum())
        self.regularizer_stats[3] += int(kl.numel())
        # RegularizedPPO.train() runs PPO's loss with ent_coef = 1, so its `- ent_coef * mean(entropy)`
        # becomes `- mean(w * entropy) + mean(kl_coef * KL + l1_coef * |V_mha|)` with the user's entropy
        # weight w: the penalties reach the loss whatever w is (0 included), without rewriting PPO.train().
        penalty = self.kl_coef * kl + self.l1_coef * l1
        return values, log_prob, self.regularizer_scale * entropy - penalty


class RegularizedPPO(PPO):
    """PPO with :class:`RegularizedAttentionPolicy`: the paper's regularized T-PPO.

    A thin subclass: it plugs in :class:`~seqmarl.AgentAttentionExtractor` (paper defaults: 3
    heads, latent dimension 4) and the main/MHA policy, uses entropy weight 0.01, and adds the
    KL / L1 regularizers to PPO's loss (through the entropy term: any ``ent_coef >= 0`` works,
    including an entropy schedule that ends at 0). Logged as ``train/kl_main``,
    ``train/l1_value_mha`` and ``train/policy_entropy`` (PPO's own ``train/entropy_loss`` then is
    ``-mean(ent_coef * entropy - penalties)``).

    .. code-block:: python

        model = RegularizedPPO("AttentionPolicy", vec_env, policy_kwargs=dict(kl_coef=1e-3))
        model.learn(50_000)
        model.save("t_ppo"); RegularizedPPO.load("t_ppo")

    :param policy: ``"AttentionPolicy"`` or a :class:`RegularizedAttentionPolicy` subclass.
    :param env: a ``SequentialEnv`` or a VecEnv of them.
    :param ent_coef: entropy weight (paper: 0.01), ``>= 0``.
    :param n_heads: attention heads, if ``policy_kwargs`` does not set the extractor.
    :param latent_dim: per-head latent size, likewise.
    :param kwargs: forwarded to ``PPO`` (``policy_kwargs`` may set ``kl_coef``, ``l1_coef``, ``net_arch``...).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"AttentionPolicy": RegularizedAttentionPolicy}

    def __init__(
        self,
        policy: str | type[RegularizedAttentionPolicy] = "AttentionPolicy",
        env: Any = None,
        ent_coef: float = 0.01,
        n_heads: int = 3,
        latent_dim: int = 4,
        **kwargs: Any,
    ) -> None:
        if not ent_coef >= 0:
            raise ValueError(f"ent_coef must be >= 0 (paper: 0.01), got {ent_coef}.")
        policy_kwargs = dict(kwargs.pop("policy_kwargs", None) or {})
        if env is not None and "features_extractor_class" not in policy_kwargs:
            policy_kwargs.update(
                AgentAttentionExtractor.policy_kwargs(layout_of(env), n_heads=n_heads, latent_dim=latent_dim)
            )
        super().__init__(policy, env, ent_coef=ent_coef, policy_kwargs=policy_kwargs, **kwargs)

    def train(self) -> None:
        policy = self.policy
        assert isinstance(policy, RegularizedAttentionPolicy)
        ent_coef = float(self.ent_coef)
        if not ent_coef >= 0:
            raise ValueError(f"ent_coef must be >= 0, got {ent_coef} (set by a schedule?).")
        policy.regularizer_scale = ent_coef
        policy.regularizer_stats = [0.0, 0.0, 0.0, 0]
        self.ent_coef = 1.0  # the entropy term now carries ent_coef itself and the penalties
        try:
            super().train()
        finally:
            self.ent_coef = ent_coef
            policy.regularizer_scale = None
        kl_sum, l1_sum, entropy_sum, count = policy.regularizer_stats
        if count:
            self.logger.record("train/kl_main", kl_sum / count)
            self.logger.record("train/l1_value_mha", l1_sum / count)
            # PPO's own train/entropy_loss includes the folded regularizers; this is the policy's.
            self.logger.record("train/policy_entropy", entropy_sum / count)
