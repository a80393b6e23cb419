"""Vectorized sequential envs for Stable-Baselines3."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from seqmarl.sequential.batched import SequentialVecEnv
from seqmarl.sequential.env import SequentialEnv, new_parallel_env


def make_sequential_vec_env(
    env_fn: Callable[[], Any],
    n_envs: int = 1,
    seed: int | None = None,
    vec_env_cls: type[SequentialVecEnv] | type[DummyVecEnv] | type[SubprocVecEnv] | None = None,
    wrapper_kwargs: dict[str, Any] | None = None,
    vec_env_kwargs: dict[str, Any] | None = None,
    monitor_dir: str | None = None,
) -> VecEnv:
    """``n_envs`` copies of ``SequentialEnv(env_fn())`` in an SB3 VecEnv, like SB3's ``make_vec_env``.

    By default a :class:`~seqmarl.SequentialVecEnv` (batched, the fastest; ``vec_env_kwargs``
    such as ``{"n_workers": 2}`` step the PettingZoo envs in worker processes). With
    ``vec_env_cls=DummyVecEnv`` or ``SubprocVecEnv`` each copy is a ``Monitor(SequentialEnv(...))``
    instead; the two give the same trajectories. Either way ``ep_rew_mean`` is the team return
    and ``ep_len_mean`` counts sub-steps.

    .. code-block:: python

        vec_env = make_sequential_vec_env(lambda: simple_spread_v3.parallel_env(), n_envs=8, seed=0)
        model = PPO("MlpPolicy", vec_env, gamma=transformed_gamma(0.99, 3))

    :param env_fn: a factory returning a *new* PettingZoo env on every call.
    :param n_envs: number of env copies.
    :param seed: copy ``i`` is reset with ``seed + i`` on the first reset.
    :param vec_env_cls: ``SequentialVecEnv`` (default), ``DummyVecEnv`` or ``SubprocVecEnv``.
    :param wrapper_kwargs: options of :class:`SequentialEnv` (``order``, ``team_reward``...).
    :param vec_env_kwargs: keyword arguments of the VecEnv class.
    :param monitor_dir: where ``Monitor`` writes its CSV files (``None``: not written).
    :return: the VecEnv.
    """
    if not callable(env_fn):
        raise TypeError(
            f"env_fn must be a factory that builds a new PettingZoo env, got {type(env_fn).__name__}: "
            "pass e.g. `lambda: my_module.parallel_env()`."
        )
    if n_envs < 1:
        raise ValueError(f"n_envs must be at least 1, got {n_envs}.")
    wrapper_kwargs = wrapper_kwargs or {}
    if vec_env_cls is None or (isinstance(vec_env_cls, type) and issubclass(vec_env_cls, SequentialVecEnv)):
        cls_ = SequentialVecEnv if vec_env_cls is None else vec_env_cls
        batched = cls_([env_fn] * n_envs, **wrapper_kwargs, monitor_dir=monitor_dir, **(vec_env_kwargs or {}))
        if seed is not None:
            batched.seed(seed)
            batched.action_space.seed(seed)
        return batched
    if monitor_dir is not None:
        os.makedirs(monitor_dir, exist_ok=True)
    # Identities of the PettingZoo envs built in this process: DummyVecEnv's own check cannot see
    # them, because SequentialEnv is its own `unwrapped`.
    seen: set[int] = set()

    def make(rank: int) -> Callable[[], Monitor]:
        def _init() -> Monitor:
            par_env = new_parallel_env(env_fn, seen)
            env = SequentialEnv(par_env, **wrapper_kwargs)
            if seed is not None:
                env.action_space.seed(seed + rank)
            filename = None if monitor_dir is None else os.path.join(monitor_dir, str(rank))
            return Monitor(env, filename=filename)

        return _init

    vec_env = vec_env_cls([make(i) for i in range(n_envs)], **(vec_env_kwargs or {}))
    if seed is not None:
        vec_env.seed(seed)
    return vec_env
