"""T-DQN and T-QR-DQN with action masks: the acting agent's valid actions, wherever DQN chooses one.

Why: the sequential env's common action space is the largest agent's (``matrix-hetero``: 3 and
5 actions → ``Discrete(5)``), and envs such as SMAX forbid some actions at some steps. Plain
``DQN`` / ``QRDQN`` may choose an invalid action, which the env then maps to a valid one (the
documented ``c mod k`` rule); the Q-value of the choice and of the action executed are then
two different things, and the target's max runs over actions that cannot be taken. Here the
mask of the acting agent at this sub-step, the one that sb3-contrib's ``MaskablePPO`` reads
(``env.action_masks()``, i.e. :meth:`seqmarl.SequentialEnv.action_masks`: one source of truth),
is respected in the three places DQN chooses:

- **acting greedily**: the policies' ``predict(..., action_masks=...)`` (as sb3-contrib's
  maskable policies) take the argmax of the Q-values (QR-DQN: of the quantiles' mean) over
  valid actions only;
- **ε-exploration and the warm-up** (``learning_starts``): random draws among the valid actions
  (gymnasium's ``Discrete.sample(mask=...)``, from the action space's seeded generator);
- **the target's max**: :class:`MaskableReplayBuffer` keeps each transition's next-state
  mask, and the target is ``r + gamma * max over valid a' of Q_target(s', a')`` (QR-DQN: the
  quantiles of the valid action with the largest mean).

How, and what had to be subclassed: the greedy argmax is the policy's (an extension point:
:class:`MaskableDQNPolicy`, :class:`MaskableQRDQNPolicy`) and the next-state masks are the
replay buffer's (``replay_buffer_class``). But SB3 draws ε-random actions in ``DQN.predict``
with ``action_space.sample()``, draws warm-up actions in ``_sample_action``, and takes the
target's max inside ``DQN.train``; no constructor argument reaches them. So
:class:`MaskableDQN` and :class:`MaskableQRDQN` are thin subclasses that override exactly
those (plus ``_store_transition``, to hand the next states' masks to the buffer); everything
else (exploration schedule, target updates, loss, gradient clipping, logging, save/load) is
SB3's / sb3-contrib's, unmodified. They are to DQN what ``MaskablePPO`` is to PPO.

.. code-block:: python

    env = make_sequential_vec_env(lambda: seqmarl.envs.make("matrix-hetero"), n_envs=4, seed=0)
    model = MaskableDQN("MlpPolicy", env, gamma=transformed_gamma(0.99, env.n_agents), seed=0)
    model.learn(10_000)   # never chooses an action the acting agent does not have

The next state of a transition that ends an episode is the terminal observation, but the env
has already reset by then and reports the reset state's masks: the stored mask is the one the
sequential env puts beside the terminal observation (``info["terminal_action_mask"]``). It
enters a target only when SB3 bootstraps a time-limit truncation (``handle_timeout_termination``).
An env without that key (not seqmarl's) gives the mask it reports after the step.
"""

from __future__ import annotations

from typing import Any, ClassVar, NamedTuple, cast

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib import QRDQN
from sb3_contrib.common.maskable.utils import get_action_masks, is_masking_supported
from sb3_contrib.common.utils import quantile_huber_loss
from sb3_contrib.qrdqn import policies as qrdqn_policies
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs
from stable_baselines3.common.vec_env import VecNormalize
from stable_baselines3.dqn import policies as dqn_policies
from torch.nn import functional as F

# ---------------------------------------------------------------------------------------------- policies


class MaskableQPolicyMixin:
    """Masked greedy actions for a Q-value policy: ``predict(..., action_masks=...)`` as sb3-contrib's.

    A policy class mixes it in before its SB3 / sb3-contrib policy and says, in
    :meth:`action_values`, what the values of the actions are.
    """

    def action_values(self, observation: PyTorchObs) -> th.Tensor:
        """The value of every action, shape ``(batch, n_actions)``: what the greedy action maximizes."""
        raise NotImplementedError

    def _predict(
        self, observation: PyTorchObs, deterministic: bool = True, action_masks: th.Tensor | None = None
    ) -> th.Tensor:
        values = self.action_values(observation)
        if action_masks is not None:
            values = values.masked_fill(~action_masks, -th.inf)
        return values.argmax(dim=1).reshape(-1)

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The greedy action of each observation among its valid actions (SB3's ``predict`` plus masks).

        :param action_masks: valid actions, shape ``(n_actions,)`` or ``(batch, n_actions)``;
            ``None``: every action (SB3's behaviour).
        """
        policy: Any = self  # a BasePolicy: the mixin comes first in the policy classes below
        policy.set_training_mode(False)
        obs_tensor, vectorized = policy.obs_to_tensor(observation)
        masks = None
        if action_masks is not None:
            masks = th.as_tensor(masks_array(action_masks, int(policy.action_space.n)), device=policy.device)
        with th.no_grad():
            actions = self._predict(obs_tensor, deterministic=deterministic, action_masks=masks)
        result = actions.cpu().numpy().reshape(-1)  # Discrete actions: one integer per observation
        return (result if vectorized else result.squeeze(axis=0)), state


class MaskableDQNPolicy(MaskableQPolicyMixin, dqn_policies.DQNPolicy):
    """SB3's ``DQNPolicy`` (``MlpPolicy``) whose greedy action respects action masks."""

    def action_values(self, observation: PyTorchObs) -> th.Tensor:
        return self.q_net(observation)


class MaskableDQNCnnPolicy(MaskableQPolicyMixin, dqn_policies.CnnPolicy):
    """SB3's DQN ``CnnPolicy`` whose greedy action respects action masks."""

    def action_values(self, observation: PyTorchObs) -> th.Tensor:
        return self.q_net(observation)


class MaskableDQNMultiInputPolicy(MaskableQPolicyMixin, dqn_policies.MultiInputPolicy):
    """SB3's DQN ``MultiInputPolicy`` (dict observations) whose greedy action respects action masks."""

    def action_values(self, observation: PyTorchObs) -> th.Tensor:
        return self.q_net(observation)


class MaskableQRDQNPolicy(MaskableQPolicyMixin, qrdqn_policies.QRDQNPolicy):
    """sb3-contrib's ``QRDQNPolicy`` (``MlpPolicy``) whose greedy action respects action masks."""

    def action_values(self, observation: PyTorchObs) -> th.Tensor:
        return self.quantile_net(observation).mean(dim=1)


class MaskableQRDQNCnnPolicy(MaskableQPolicyMixin, qrdqn_policies.CnnPolicy):
    """sb3-contrib's QR-DQN ``CnnPolicy`` whose greedy action respects action masks."""

    def action_values(self, observation: PyTorchObs) -> th.Tensor:
        return self.quantile_net(observation).mean(dim=1)


class MaskableQRDQNMultiInputPolicy(MaskableQPolicyMixin, qrdqn_policies.MultiInputPolicy):
    """sb3-contrib's QR-DQN ``MultiInputPolicy`` (dict observations) whose greedy action respects masks."""

    def action_values(self, observation: PyTorchObs) -> th.Tensor:
        return self.quantile_net(observation).mean(dim=1)


def masks_array(action_masks: Any, n_actions: int) -> np.ndarray:
    """Masks as a boolean ``(batch, n_actions)`` array (MaskablePPO accepts them flat, too).

    :raises ValueError: if their size is not a multiple of ``n_actions``, or a row allows nothing.
    """
    masks = np.asarray(action_masks, dtype=bool)
    if masks.size == 0 or masks.size % n_actions:
        raise ValueError(
            f"action_masks must have n_actions={n_actions} entries per observation, got shape {masks.shape}: "
            "pass env.action_masks() of the env the model acts in."
        )
    masks = masks.reshape(-1, n_actions)
    if not masks.any(axis=1).all():
        raise ValueError("An action mask allows no action at all: every acting agent needs a valid action.")
    return masks


# ---------------------------------------------------------------------------------------------- replay buffer


class MaskableReplayBufferSamples(NamedTuple):
    """SB3's ``ReplayBufferSamples`` plus the next states' masks."""

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    next_action_masks: th.Tensor
    discounts: th.Tensor | None = None


class MaskableDictReplayBufferSamples(NamedTuple):
    """SB3's ``DictReplayBufferSamples`` plus the next states' masks."""

    observations: dict[str, th.Tensor]
    actions: th.Tensor
    next_observations: dict[str, th.Tensor]
    dones: th.Tensor
    rewards: th.Tensor
    next_action_masks: th.Tensor
    discounts: th.Tensor | None = None


class MaskableReplayBuffer(ReplayBuffer):
    """SB3's ``ReplayBuffer`` that also keeps each transition's next-state action mask.

    :class:`MaskableDQN` / :class:`MaskableQRDQN` use it by default (``replay_buffer_class``);
    built for a ``Dict`` observation space it is a :class:`MaskableDictReplayBuffer`. The masks
    of a step are handed over with :meth:`set_next_action_masks` right before ``add`` (the
    algorithms do it), because SB3 calls ``add`` with a fixed signature.
    """

    def __new__(cls, *args: Any, **kwargs: Any) -> Any:
        # no required arguments: pickle (save_replay_buffer / load_replay_buffer) calls cls.__new__(cls)
        observation_space = args[1] if len(args) > 1 else kwargs.get("observation_space")
        if cls is MaskableReplayBuffer and isinstance(observation_space, spaces.Dict):
            cls = MaskableDictReplayBuffer
        return super().__new__(cls)

    def __init__(
        self, buffer_size: int, observation_space: spaces.Space, action_space: spaces.Space, *args: Any, **kwargs: Any
    ) -> None:
        if not isinstance(action_space, spaces.Discrete):
            raise TypeError(f"{type(self).__name__} needs Discrete actions (DQN's), got {action_space}.")
        super().__init__(buffer_size, observation_space, action_space, *args, **kwargs)
        self.n_actions = int(action_space.n)
        #: valid actions of each transition's next state, ``(buffer_size, n_envs, n_actions)``
        self.next_action_masks = np.ones((self.buffer_size, self.n_envs, self.n_actions), dtype=bool)
        self._pending_masks: np.ndarray | None = None

    def set_next_action_masks(self, masks: np.ndarray) -> None:
        """The next states' masks of the transitions the next :meth:`add` stores, ``(n_envs, n_actions)``."""
        masks = np.asarray(masks, dtype=bool)
        if masks.shape != (self.n_envs, self.n_actions):
            raise ValueError(
                f"Next-state masks must have shape (n_envs, n_actions) = {(self.n_envs, self.n_actions)}, "
                f"got {masks.shape}."
            )
        self._pending_masks = masks

    def add(self, *args: Any, **kwargs: Any) -> None:
        if self._pending_masks is None:
            raise RuntimeError(
                f"{type(self).__name__}.add needs the next states' action masks first "
                "(set_next_action_masks): train with MaskableDQN or MaskableQRDQN, which hand them over."
            )
        self.next_action_masks[self.pos] = self._pending_masks  # before add() moves pos on
        self._pending_masks = None
        super().add(*args, **kwargs)

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> Any:
        # SB3 draws the env index of every sample inside _get_samples: the masks must use the same
        # draw, so this is SB3's ReplayBuffer._get_samples with the masks added.
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        if self.optimize_memory_usage:
            next_obs = self._normalize_obs(self.observations[(batch_inds + 1) % self.buffer_size, env_indices, :], env)
        else:
            next_obs = self._normalize_obs(self.next_observations[batch_inds, env_indices, :], env)
        data = (
            self._normalize_obs(self.observations[batch_inds, env_indices, :], env),
            self.actions[batch_inds, env_indices, :],
            next_obs,
            # only the dones that are not time-limit truncations (SB3's rule)
            (self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])).reshape(-1, 1),
            self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env),
        )
        observations, actions, next_observations, dones, rewards = (self.to_torch(cast(np.ndarray, d)) for d in data)
        return MaskableReplayBufferSamples(
            observations=observations,
            actions=actions,
            next_observations=next_observations,
            dones=dones,
            rewards=rewards,
            next_action_masks=th.as_tensor(self.next_action_masks[batch_inds, env_indices], device=self.device),
        )


class MaskableDictReplayBuffer(MaskableReplayBuffer, DictReplayBuffer):
    """:class:`MaskableReplayBuffer` for dict observations (SB3's ``DictReplayBuffer`` plus masks)."""

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> Any:
        # SB3's DictReplayBuffer._get_samples with the masks of the same env-index draw
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        obs = self._normalize_obs({key: o[batch_inds, env_indices, :] for key, o in self.observations.items()}, env)
        next_obs = self._normalize_obs(
            {key: o[batch_inds, env_indices, :] for key, o in self.next_observations.items()}, env
        )
        assert isinstance(obs, dict) and isinstance(next_obs, dict)
        dones = self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])
        return MaskableDictReplayBufferSamples(
            observations={key: self.to_torch(o) for key, o in obs.items()},
            actions=self.to_torch(self.actions[batch_inds, env_indices]),
            next_observations={key: self.to_torch(o) for key, o in next_obs.items()},
            dones=self.to_torch(dones).reshape(-1, 1),
            rewards=self.to_torch(self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env)),
            next_action_masks=th.as_tensor(self.next_action_masks[batch_inds, env_indices], device=self.device),
        )


def masked_max(values: th.Tensor, masks: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """Max and argmax of ``values`` ``(batch, n_actions)`` over each row's valid actions.

    The invalid entries become the dtype's lowest finite value, not ``-inf``: a target multiplies
    the max by ``1 - done``, and ``0 * -inf`` would be NaN.
    """
    return values.masked_fill(~masks, th.finfo(values.dtype).min).max(dim=1)


# ---------------------------------------------------------------------------------------------- algorithms


class _MaskableOffPolicy(OffPolicyAlgorithm):
    """What :class:`MaskableDQN` and :class:`MaskableQRDQN` change in SB3's DQN loop, once for both:
    the buffer, warm-up and ε-random actions among the valid ones, and the next states' masks."""

    exploration_rate: float
    action_space: spaces.Discrete

    def _setup_model(self) -> None:
        if not isinstance(self.action_space, spaces.Discrete):
            raise TypeError(f"{type(self).__name__} needs Discrete actions, got {self.action_space}.")
        if getattr(self, "n_steps", 1) > 1:
            raise ValueError(
                f"{type(self).__name__} has no n-step returns (n_steps={self.n_steps}): the masked target max "
                "is a 1-step target. Use n_steps=1."
            )
        if self.replay_buffer_class is None:
            self.replay_buffer_class = MaskableReplayBuffer
        elif not issubclass(self.replay_buffer_class, MaskableReplayBuffer):
            raise ValueError(
                f"{type(self).__name__} needs a replay buffer that keeps the next states' masks: "
                f"replay_buffer_class must derive from seqmarl.algos.MaskableReplayBuffer, got "
                f"{self.replay_buffer_class.__name__}."
            )
        super()._setup_model()
        if not isinstance(self.policy, MaskableQPolicyMixin):
            raise TypeError(
                f"{type(self).__name__} needs a maskable policy (e.g. 'MlpPolicy', i.e. "
                f"{type(self).policy_aliases['MlpPolicy'].__name__}), got {type(self.policy).__name__}."
            )

    def _setup_learn(self, *args: Any, **kwargs: Any) -> Any:
        if self.env is None or not is_masking_supported(self.env):
            raise ValueError(
                f"{type(self).__name__} reads the valid actions from env.action_masks(), which this env "
                "does not have: train on a seqmarl.SequentialEnv / SequentialVecEnv (or wrap a gymnasium env "
                "in sb3_contrib's ActionMasker)."
            )
        return super()._setup_learn(*args, **kwargs)

    def _env_masks(self) -> np.ndarray:
        """The acting agents' masks of the training env now (what MaskablePPO reads), ``(n_envs, n_actions)``."""
        assert self.env is not None
        return get_action_masks(self.env)

    def _random_valid_actions(self, masks: np.ndarray) -> np.ndarray:
        """One uniform draw among each row's valid actions, from the action space's seeded generator."""
        return np.array([self.action_space.sample(mask=row.astype(np.int8)) for row in masks])

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """DQN's ε-greedy ``predict``, both the random and the greedy action among the valid ones.

        :param action_masks: valid actions, shape ``(n_actions,)`` or ``(batch, n_actions)``
            (``env.action_masks()``); ``None``: every action, as SB3's DQN.
        """
        if deterministic or np.random.rand() >= self.exploration_rate:  # SB3's one coin for the batch
            return self.policy.predict(observation, state, episode_start, deterministic, action_masks=action_masks)  # type: ignore[call-arg]
        vectorized = self.policy.is_vectorized_observation(observation)
        first = next(iter(observation.values())) if isinstance(observation, dict) else observation
        n_batch = first.shape[0] if vectorized else 1
        n_actions = int(self.action_space.n)
        masks = np.ones((n_batch, n_actions), bool) if action_masks is None else masks_array(action_masks, n_actions)
        if masks.shape[0] != n_batch:
            raise ValueError(f"action_masks has {masks.shape[0]} rows for {n_batch} observations.")
        actions = self._random_valid_actions(masks)
        return (actions if vectorized else actions[0]), state

    def _sample_action(
        self, learning_starts: int, action_noise: Any = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        masks = self._env_masks()
        if self.num_timesteps < learning_starts:  # SB3's warm-up: uniform actions, here the valid ones
            actions = self._random_valid_actions(masks)
        else:
            assert self._last_obs is not None, "self._last_obs was not set"
            actions, _ = self.predict(self._last_obs, deterministic=False, action_masks=masks)
        return actions, actions  # discrete actions: the buffer stores what is executed

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        # after env.step: the env's masks are the next states', except where an episode ended and the
        # env has reset: there the terminal state's, which the sequential env hands over in the info
        assert isinstance(replay_buffer, MaskableReplayBuffer)
        masks = self._env_masks()
        for i in np.flatnonzero(dones):
            terminal = infos[i].get("terminal_action_mask")
            if terminal is not None:
                masks[i] = terminal
        replay_buffer.set_next_action_masks(masks)
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)


class MaskableDQN(_MaskableOffPolicy, DQN):
    """SB3's ``DQN`` that acts, explores and bootstraps among the acting agent's valid actions.

    Same arguments as ``DQN`` (``replay_buffer_class`` defaults to :class:`MaskableReplayBuffer`;
    ``n_steps`` must be 1). ``predict`` takes ``action_masks`` like sb3-contrib's MaskablePPO, so
    :class:`~seqmarl.JointPolicy` and the evaluation pass the masks. See the module docstring.

    .. code-block:: python

        model = MaskableDQN("MlpPolicy", SequentialEnv(seqmarl.envs.make("matrix-hetero")), seed=0)
        model.learn(5_000)
        action, _ = model.predict(obs, action_masks=env.action_masks())
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MaskableDQNPolicy,
        "CnnPolicy": MaskableDQNCnnPolicy,
        "MultiInputPolicy": MaskableDQNMultiInputPolicy,
    }

    def next_values(self, replay_data: MaskableReplayBufferSamples | MaskableDictReplayBufferSamples) -> th.Tensor:
        """The target network's max Q-value over each next state's valid actions, shape ``(batch, 1)``."""
        values, _ = masked_max(self.q_net_target(replay_data.next_observations), replay_data.next_action_masks)
        return values.reshape(-1, 1)

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        # SB3's DQN.train; the one change: the target's max runs over the next states' valid actions
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        losses = []
        buffer = self.replay_buffer
        assert buffer is not None
        for _ in range(gradient_steps):
            replay_data = cast(MaskableReplayBufferSamples, buffer.sample(batch_size, self._vec_normalize_env))
            with th.no_grad():
                next_q_values = self.next_values(replay_data)
                target_q_values = replay_data.rewards + (1 - replay_data.dones) * self.gamma * next_q_values
            current_q_values = th.gather(self.q_net(replay_data.observations), dim=1, index=replay_data.actions.long())
            loss = F.smooth_l1_loss(current_q_values, target_q_values)
            losses.append(loss.item())
            self.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", np.mean(losses))


class MaskableQRDQN(_MaskableOffPolicy, QRDQN):
    """sb3-contrib's ``QRDQN`` that acts, explores and bootstraps among the acting agent's valid actions.

    Same arguments as ``QRDQN`` (``replay_buffer_class`` defaults to :class:`MaskableReplayBuffer`);
    the greedy next action of the target is the valid one with the largest mean quantile.

    .. code-block:: python

        model = MaskableQRDQN("MlpPolicy", env, policy_kwargs={"n_quantiles": 25}, seed=0)
        model.learn(5_000)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MaskableQRDQNPolicy,
        "CnnPolicy": MaskableQRDQNCnnPolicy,
        "MultiInputPolicy": MaskableQRDQNMultiInputPolicy,
    }

    def next_values(self, replay_data: MaskableReplayBufferSamples | MaskableDictReplayBufferSamples) -> th.Tensor:
        """The target's quantiles of each next state's valid action with the largest mean, ``(batch, n_quantiles)``."""
        next_quantiles = self.quantile_net_target(replay_data.next_observations)
        _, greedy = masked_max(next_quantiles.mean(dim=1), replay_data.next_action_masks)
        index = greedy.reshape(-1, 1, 1).expand(-1, self.n_quantiles, 1)
        return next_quantiles.gather(dim=2, index=index).squeeze(dim=2)

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        # sb3-contrib's QRDQN.train; the one change: the target's greedy action is a valid one
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        losses = []
        buffer = self.replay_buffer
        assert buffer is not None
        for _ in range(gradient_steps):
            replay_data = cast(MaskableReplayBufferSamples, buffer.sample(batch_size, self._vec_normalize_env))
            with th.no_grad():
                next_quantiles = self.next_values(replay_data)
                target_quantiles = replay_data.rewards + (1 - replay_data.dones) * self.gamma * next_quantiles
            current_quantiles = self.quantile_net(replay_data.observations)
            actions = replay_data.actions[..., None].long().expand(batch_size, self.n_quantiles, 1)
            current_quantiles = th.gather(current_quantiles, dim=2, index=actions).squeeze(dim=2)
            loss = quantile_huber_loss(current_quantiles, target_quantiles, sum_over_quantiles=True)
            losses.append(loss.item())
            self.policy.optimizer.zero_grad()
            loss.backward()
            if self.max_grad_norm is not None:
                th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", np.mean(losses))
