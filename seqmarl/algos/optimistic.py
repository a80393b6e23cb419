"""Optimistic T-PPO: PPO whose critic learns an upper expectile of the return (issue 3).

Why: in the sequential MDP, an early agent's action is judged by the critic at the next
sub-step, i.e. by the later agents' *current* policy. While a later agent still explores, a
"risky" optimal action of an early agent (one that needs an exact answer from the next agent)
looks worse than a "safe" one, and PPO abandons it before the later agent has learned the
answer. Q-learning escapes because its backup takes the max over the next agent's action
(the paper's Appendix A.5). An upper expectile (tau close to 1) of the sampled continuations
approximates that max without a Q-function: with TD(0) advantages (``gae_lambda=0``) the early
agent's advantage becomes ``gamma * V_tau(s, a_1) - V_tau(s)``, optimistic about what the next
agents can still do, while the last agent's policy gradient is unchanged but for its baseline.

How: only the critic's regression targets change. PPO's value loss is a squared error to
``returns``; setting ``returns = V + w * A`` with ``w = 2 tau`` for positive and ``2 (1 - tau)``
for negative advantages ``A`` makes its gradient the expectile regression gradient. The
policy loss, clipping and everything else are SB3's PPO, unmodified; ``tau = 0.5`` gives back
plain PPO exactly.

.. code-block:: python

    model = PPO("MlpPolicy", env, gae_lambda=0.0,
                rollout_buffer_class=ExpectileRolloutBuffer, rollout_buffer_kwargs={"tau": 0.97})

Caveat: the optimism also covers the env's own randomness (the return's noise), not only the
agents' choices; keep tau at 0.5 for envs with very noisy rewards or transitions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from sb3_contrib.common.maskable.buffers import MaskableDictRolloutBuffer, MaskableRolloutBuffer
from stable_baselines3.common.buffers import DictRolloutBuffer

from seqmarl.algos.buffer_variants import VariantRolloutBuffer


class ExpectileRolloutBuffer(VariantRolloutBuffer):
    """SB3 ``RolloutBuffer`` whose value targets are the ``tau``-expectile regression targets.

    Pass it to PPO, A2C or MaskablePPO as ``rollout_buffer_class`` (``rollout_buffer_kwargs``
    gives ``tau``), with flat or dict observations: the buffer built is the one the algorithm
    needs (a ``DictRolloutBuffer`` for dict observations; for Discrete / MultiDiscrete actions
    sb3-contrib's maskable buffers, which PPO and A2C use like plain ones and MaskablePPO
    requires), with the expectile targets. Advantages are GAE(lambda) as usual, computed from the
    optimistic values.

    :param tau: expectile in [0.5, 1): 0.5 is the mean (plain PPO), values near 1 approach the max.
    :param args: forwarded to the buffer (SB3's ``buffer_size, observation_space, action_space``...).
    :param kwargs: forwarded to the buffer.
    """

    def __init__(self, *args: Any, tau: float = 0.97, **kwargs: Any) -> None:
        if not 0.5 <= tau < 1.0:
            raise ValueError(f"tau must be in [0.5, 1) (0.5 = plain PPO), got {tau}.")
        super().__init__(*args, **kwargs)
        self.tau = tau

    def compute_returns_and_advantage(self, last_values: th.Tensor, dones: np.ndarray) -> None:
        super().compute_returns_and_advantage(last_values, dones)
        weights = np.where(self.advantages > 0, 2.0 * self.tau, 2.0 * (1.0 - self.tau)).astype(np.float32)
        self.returns = self.values + weights * self.advantages


class ExpectileDictRolloutBuffer(ExpectileRolloutBuffer, DictRolloutBuffer):
    """:class:`ExpectileRolloutBuffer` for dict observations (built by it when the observations are a ``Dict``)."""


class MaskableExpectileRolloutBuffer(ExpectileRolloutBuffer, MaskableRolloutBuffer):
    """:class:`ExpectileRolloutBuffer` that also stores action masks (MaskablePPO; discrete actions)."""


class MaskableExpectileDictRolloutBuffer(ExpectileRolloutBuffer, MaskableDictRolloutBuffer):
    """:class:`ExpectileRolloutBuffer` for dict observations that also stores action masks."""


ExpectileRolloutBuffer.variants = {
    (True, False): ExpectileDictRolloutBuffer,
    (False, True): MaskableExpectileRolloutBuffer,
    (True, True): MaskableExpectileDictRolloutBuffer,
}
