"""The base of seqmarl's rollout buffers: one class to name, the variant each algorithm needs.

SB3 builds ``rollout_buffer_class(buffer_size, observation_space, action_space, ...)``. Dict
observations need a ``DictRolloutBuffer``; MaskablePPO needs sb3-contrib's maskable buffers
(which PPO and A2C use like plain ones) for discrete actions. A buffer that derives from
:class:`VariantRolloutBuffer` and lists its variants in :attr:`~VariantRolloutBuffer.variants`
is built as the right one, so a zoo entry names a single class for every algorithm.
"""

from __future__ import annotations

from typing import Any, ClassVar

from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback


class VariantRolloutBuffer(RolloutBuffer):
    """An SB3 ``RolloutBuffer`` whose construction picks its dict / maskable variant.

    A buffer family sets, on its root class only, ``variants = {(dict observations, maskable
    actions): class}`` (the plain case is the root itself); building the root builds the variant.
    """

    #: ``{(observation space is a Dict, actions are discrete): variant class}`` of the root class
    variants: ClassVar[dict[tuple[bool, bool], type[RolloutBuffer]]] = {}
    #: callbacks the buffer needs while rollouts are collected (the zoo adds those an entry leaves out)
    required_callbacks: ClassVar[tuple[type[BaseCallback], ...]] = ()

    def __new__(
        cls, buffer_size: int, observation_space: spaces.Space, action_space: spaces.Space, *args: Any, **kwargs: Any
    ) -> VariantRolloutBuffer:
        maskable = isinstance(action_space, spaces.Discrete | spaces.MultiDiscrete | spaces.MultiBinary)
        # only the root lists variants: a variant built directly stays itself
        variant = cls.__dict__.get("variants", {}).get((isinstance(observation_space, spaces.Dict), maskable))
        return super().__new__(variant or cls)
