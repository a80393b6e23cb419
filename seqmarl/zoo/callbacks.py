"""Training callbacks for sequential runs (SB3 ``BaseCallback`` subclasses)."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from seqmarl.envs.matrix_game import MatrixGame
from seqmarl.joint import JointPolicy


def real_env_steps(callback: BaseCallback) -> int:
    """Real env steps taken so far by the training env (summed over its copies)."""
    assert callback.training_env is not None
    return int(sum(callback.training_env.get_attr("real_steps")))


class MatrixScoreCallback(BaseCallback):
    """Scores the greedy joint policy exactly on a :class:`~seqmarl.envs.MatrixGame` during training.

    The score is the sum over tasks of the exact return of the greedy joint policy (the paper's
    Figure 1 plots this sum; 100 is optimal on the multi-task game). Scores are recorded every
    ``eval_freq`` real env steps in :attr:`history` as ``(real_steps, score)`` and logged as
    ``eval/matrix_score``.

    :param game: a matrix game like the training env's (only its exact analysis is used).
    :param eval_freq: real env steps between two scores.
    :param wrapper_kwargs: the ``SequentialEnv`` options used in training.
    :param stop_at_optimum: stop training once the optimum is reached.
    """

    def __init__(
        self,
        game: MatrixGame,
        eval_freq: int = 500,
        wrapper_kwargs: dict[str, Any] | None = None,
        stop_at_optimum: bool = False,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if eval_freq < 1:
            raise ValueError(f"eval_freq must be a positive number of real env steps, got {eval_freq}.")
        self.game = game
        self.eval_freq = eval_freq
        self.wrapper_kwargs = wrapper_kwargs or {}
        self.stop_at_optimum = stop_at_optimum
        self.optimum = float(game.optimal_task_values().sum())
        self.history: list[tuple[int, float]] = []
        self._next_eval = 0

    def score(self) -> float:
        """Exact greedy score of the model now."""
        policy = JointPolicy(self.model, self.game, **self.wrapper_kwargs)
        return float(self.game.score_deterministic(lambda obs: policy.predict(obs, deterministic=True)).sum())

    @property
    def first_optimal_step(self) -> int | None:
        """Real env steps at the first score that reached the optimum (``None``: never)."""
        for steps, value in self.history:
            if np.isclose(value, self.optimum):
                return steps
        return None

    def _on_training_start(self) -> None:
        self._next_eval = real_env_steps(self)

    def _on_step(self) -> bool:
        steps = real_env_steps(self)
        if steps < self._next_eval:
            return True
        self._next_eval = steps + self.eval_freq
        value = self.score()
        self.history.append((steps, value))
        self.logger.record("eval/matrix_score", value)
        if self.verbose:
            print(f"real steps {steps}: score {value:.2f} / {self.optimum:.2f}")
        return not (self.stop_at_optimum and np.isclose(value, self.optimum))

    def _on_training_end(self) -> None:
        # On-policy algorithms update once more after the last rollout step, so a score taken at
        # the last step may be stale: always score the final model.
        steps = real_env_steps(self)
        if self.history and self.history[-1][0] == steps:
            self.history.pop()
        self.history.append((steps, self.score()))


class EntropyScheduleCallback(BaseCallback):
    """Anneals PPO/A2C's ``ent_coef`` linearly from ``start`` to ``end`` over a fraction of training.

    An entropy bonus keeps every agent exploring early; annealing it to ``end`` lets the
    later agents of a round become (near-)greedy best responses, which is what the earlier
    agents' advantages should be judged against.

    :param start: entropy coefficient at the start of training.
    :param end: entropy coefficient from ``end_fraction`` of training on.
    :param end_fraction: fraction of ``total_timesteps`` over which to anneal.
    """

    def __init__(self, start: float, end: float = 0.0, end_fraction: float = 0.5, verbose: int = 0) -> None:
        super().__init__(verbose)
        if start < 0 or end < 0:
            raise ValueError(f"Entropy coefficients must be >= 0, got start={start}, end={end}.")
        if not 0.0 < end_fraction <= 1.0:
            raise ValueError(f"end_fraction must be in (0, 1], got {end_fraction}.")
        self.start, self.end, self.end_fraction = start, end, end_fraction
        self._total = 1

    def _on_training_start(self) -> None:
        if not hasattr(self.model, "ent_coef") or not isinstance(self.model.ent_coef, float | int):
            raise TypeError(
                f"{type(self.model).__name__} has no numeric ent_coef to anneal; use it with PPO, A2C or MaskablePPO."
            )
        self._total = max(1, int(self.locals.get("total_timesteps", 1)))
        self._update()

    def _update(self) -> None:
        progress = min(1.0, self.num_timesteps / (self._total * self.end_fraction))
        self.model.ent_coef = self.start + (self.end - self.start) * progress  # type: ignore[attr-defined]

    def _on_step(self) -> bool:
        self._update()
        return True
