"""Helpers of the interrupt tests: a callback and an env that send this process signals at set moments."""

from __future__ import annotations

import os
import signal
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from tests.toy_envs import ToyEnv


def send(signals: int, signum: int = signal.SIGINT) -> None:
    for _ in range(signals):
        os.kill(os.getpid(), signum)


class SignalAtStep(BaseCallback):
    """Sends ``signals`` signals to this process at SB3 timestep ``timestep`` (during training)."""

    def __init__(self, timestep: int, signals: int = 1, signum: int = int(signal.SIGINT), verbose: int = 0) -> None:
        super().__init__(verbose)
        self.timestep, self.signals, self.signum, self.sent = timestep, signals, signum, False

    def _on_step(self) -> bool:
        if not self.sent and self.num_timesteps >= self.timestep:
            self.sent = True
            send(self.signals, self.signum)
        return True


class InterruptingToy(ToyEnv):
    """A toy env that signals this process during its second evaluation.

    The evaluation env resets with seeds ``seed, seed + 1, ...`` at every evaluation; a training
    copy resets with ``seed + rank`` once. So an instance that sees ``trigger`` twice is the
    evaluation env, in its second evaluation.
    """

    def __init__(self, trigger: int = -1, signals: int = 1, **kwargs: Any) -> None:
        super().__init__(n_agents=2, episode_length=2, **kwargs)
        self.trigger, self.signals, self.seen = trigger, signals, 0

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed == self.trigger:
            self.seen += 1
            if self.seen == 2:
                send(self.signals)
        return super().reset(seed=seed, options=options)
