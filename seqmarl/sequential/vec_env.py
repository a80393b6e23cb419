"""``SequentialVecEnv``: Algorithm 1 over a batch of multi-agent envs, as one SB3 ``VecEnv``.

The same transformation as ``DummyVecEnv([Monitor(SequentialEnv(env)) ...])``, sub-step for
sub-step (tested), without its per-copy Python work at every sub-step: the round engine keeps
the rounds of all copies in arrays, and one call of the encoder builds every copy's
observation. Per-copy Python work is left where the PettingZoo API forces it: once per *real*
step, to read the envs' dicts.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn
from typing_extensions import Unpack

from seqmarl import checks
from seqmarl.sequential.backends import EnvBatch, LocalEnvBatch
from seqmarl.sequential.contract import ContractLevel
from seqmarl.sequential.encoding import SequentialEncoder
from seqmarl.sequential.engine import RoundEngine, TransformationAttributes
from seqmarl.sequential.env import SequentialEnv
from seqmarl.sequential.options import OptionKeywords, SequentialOptions
from seqmarl.sequential.parallel import new_parallel_env
from seqmarl.sequential.workers import SubprocEnvBatch

#: ``get_attr`` names answered by the vec env itself (as ``SequentialEnv`` would), not the PettingZoo env.
_WRAPPER_ATTRIBUTES = frozenset(
    {
        "encoder",
        "options",
        "n_agents",
        "observation_space",
        "action_space",
        "real_steps",
        "acting_agent",
        "render_mode",
        "metadata",
        "action_masks",
    }
)


class SequentialVecEnv(TransformationAttributes, VecEnv):
    """``n`` copies of a PettingZoo env under the sequential transformation, batched.

    Equivalent to ``DummyVecEnv`` of ``SequentialEnv`` copies (same observations, rewards, dones,
    infos, masks and random orders for the same seeds), but builds every copy's sub-step
    observation in one numpy call. With ``n_workers >= 1`` the PettingZoo envs step in worker
    processes; only the last sub-step of a round reaches them. Wrap it in SB3's ``VecMonitor``
    for episode statistics (:func:`make_sequential_vec_env` does).

    .. code-block:: python

        vec_env = VecMonitor(SequentialVecEnv([lambda: simple_spread_v3.parallel_env()] * 16))
        model = PPO("MlpPolicy", vec_env, gamma=transformed_gamma(0.99, 3))
        model.learn(100_000)

    :param env_fns: factories, each returning a new PettingZoo env; or an :class:`EnvBatch`
        (e.g. :class:`seqmarl.adapters.vmas.VmasEnvBatch`, a natively batched simulator).
    :param options: the transformation's :class:`~seqmarl.SequentialOptions`.
    :param n_workers: ``0`` steps the envs in this process; ``k >= 1`` in ``k`` worker processes.
    :param start_method: ``multiprocessing`` start method of the workers (see :class:`SubprocEnvBatch`).
    :param main_envs: with workers, how many envs this process steps itself while the workers
        step theirs (see :class:`SubprocEnvBatch`; on 2 cores: ``n_workers=1`` and ``main_envs`` a
        bit under half).
    :param spin_s: with workers, seconds each process busy-polls its pipe before blocking
        (see :class:`SubprocEnvBatch`; ``0``: block at once).
    :param check_env_contract: how strictly the envs' results are checked (as in :class:`~seqmarl.SequentialEnv`).
    :param keywords: the options as keywords (``order="random"``...), instead of ``options``.
    """

    def __init__(
        self,
        env_fns: Sequence[Callable[[], Any]] | EnvBatch,
        options: SequentialOptions | None = None,
        *,
        n_workers: int = 0,
        start_method: str | None = None,
        main_envs: int = 0,
        spin_s: float = 0.0,
        check_env_contract: ContractLevel = "cheap",
        **keywords: Unpack[OptionKeywords],
    ) -> None:
        self.options = SequentialOptions.build(options, **keywords)
        n_workers = checks.count("n_workers", n_workers, minimum=0)
        if isinstance(env_fns, EnvBatch):
            batch: EnvBatch = env_fns
        elif not isinstance(env_fns, Sequence) or not all(callable(fn) for fn in env_fns):
            raise TypeError(
                "env_fns must be a list of factories, each building a new PettingZoo env (e.g. "
                "[lambda: module.parallel_env()] * 8), or an EnvBatch."
            )
        elif n_workers > 0:
            batch = SubprocEnvBatch(list(env_fns), n_workers, start_method, main_envs, spin_s)
        elif main_envs or spin_s:
            raise ValueError("main_envs and spin_s need worker processes (n_workers >= 1).")
        else:
            batch = LocalEnvBatch(list(env_fns))
        try:
            self._engine = RoundEngine(batch, self.options, True, check_env_contract)
        except BaseException:
            batch.close()
            raise
        self.batch = batch
        self.encoder: SequentialEncoder = self._engine.encoder
        self._spec = batch.spec
        self._started = False
        self._pending: np.ndarray | None = None
        super().__init__(batch.num_envs, self.encoder.observation_space, self.encoder.action_space)
        self.metadata = self._spec.metadata or self.metadata

    @property
    def real_steps(self) -> np.ndarray:
        """Real env steps of each copy over its lifetime (``SequentialEnv.real_steps`` per copy)."""
        return self._engine.real_steps

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> VecEnvObs:
        indices = list(range(self.num_envs))
        seeds = list(self._seeds)  # a seeded reset also seeds the copy's acting orders (the engine's rule)
        options = [opts if opts else None for opts in self._options]
        self.reset_infos = self._engine.reset(indices, seeds, options)
        self._reset_seeds()
        self._reset_options()
        self._started = True
        return self._engine.observe()

    def step_async(self, actions: np.ndarray) -> None:
        array = np.asarray(actions)
        count = array.shape[0] if array.ndim else 1
        if count != self.num_envs:  # refused before anything is recorded
            given = "a single action" if not array.ndim else f"{count} action{'s' if count != 1 else ''}"
            expected = (self.num_envs, *(self.action_space.shape or ()))
            raise ValueError(
                f"SequentialVecEnv.step takes one action per env copy: {self.num_envs} actions "
                f"(num_envs={self.num_envs}), got {given} (an array of shape {array.shape}). Pass an "
                f"array of shape {expected}, row i the action of copy i (SB3 algorithms do this already)."
            )
        self._pending = array

    def step_wait(self) -> VecEnvStepReturn:
        if not self._started or self._pending is None:
            raise RuntimeError("Call reset() before step() (SB3 algorithms do this).")
        actions, self._pending = self._pending, None
        outcome = self._engine.step(actions)
        dones = np.zeros(self.num_envs, dtype=bool)
        if outcome.ended:
            for i in outcome.ended:
                info = outcome.infos[i]
                info["TimeLimit.truncated"] = not outcome.terminated[i]
                info["terminal_observation"] = outcome.final_observations[i]
            dones[outcome.ended] = True
            finished = sorted(outcome.ended)
            resets = self._engine.reset(finished, [None] * len(finished), [None] * len(finished))
            for i, reset_info in zip(finished, resets, strict=True):
                self.reset_infos[i] = reset_info
        return self._engine.observe(), outcome.rewards.astype(np.float32), dones, outcome.infos

    def action_masks(self) -> np.ndarray:
        """Valid actions of every copy's acting agent, shape ``(num_envs, n_actions)`` (MaskablePPO's format)."""
        return self._engine.action_masks()

    def close(self) -> None:
        self.batch.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        return self.batch.env_method("render", (), {}, range(self.num_envs))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        targets = self._get_indices(indices)
        if attr_name in _WRAPPER_ATTRIBUTES:
            return [self._wrapper_attr(attr_name, i) for i in targets]
        return self.batch.get_attr(attr_name, list(targets))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if attr_name in _WRAPPER_ATTRIBUTES:
            raise AttributeError(
                f"{attr_name!r} is a property of the sequential vec env; build a new one to change it."
            )
        self.batch.set_attr(attr_name, value, list(self._get_indices(indices)))

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        targets = list(self._get_indices(indices))
        if method_name == "action_masks":
            masks = self.action_masks()
            return [masks[i] for i in targets]
        return self.batch.env_method(method_name, method_args, method_kwargs, targets)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        # The copies are no gymnasium envs: nothing wraps them (episode statistics: VecMonitor).
        return [False for _ in self._get_indices(indices)]

    def _wrapper_attr(self, name: str, i: int) -> Any:
        if name == "real_steps":
            return int(self._engine.real_steps[i])
        if name == "acting_agent":
            return self._engine.acting_agents([i])[0] if self._started else None
        if name == "render_mode":
            return self._spec.render_mode
        if name == "metadata":
            return self._spec.metadata
        if name == "action_masks":  # a per-copy callable, as SequentialEnv's method (sb3-contrib checks for it)
            return lambda: self.action_masks()[i]
        return getattr(self, name)


def make_sequential_vec_env(
    env_fn: Callable[[], Any],
    n_envs: int = 1,
    seed: int | None = None,
    vec_env_cls: type[SequentialVecEnv] | type[DummyVecEnv] | type[SubprocVecEnv] | None = None,
    options: SequentialOptions | dict[str, Any] | None = None,
    vec_env_kwargs: dict[str, Any] | None = None,
    monitor_dir: str | None = None,
    check_env_contract: ContractLevel = "cheap",
) -> VecEnv:
    """``n_envs`` copies of ``SequentialEnv(env_fn())`` in an SB3 VecEnv, like SB3's ``make_vec_env``.

    By default a :class:`~seqmarl.SequentialVecEnv` (batched, the fastest; ``vec_env_kwargs``
    such as ``{"n_workers": 2}`` step the PettingZoo envs in worker processes) in SB3's
    ``VecMonitor``. With ``vec_env_cls=DummyVecEnv`` or ``SubprocVecEnv`` each copy is a
    ``Monitor(SequentialEnv(...))`` instead; the two give the same trajectories. Either way
    ``ep_rew_mean`` is the team return and ``ep_len_mean`` counts sub-steps.

    .. code-block:: python

        vec_env = make_sequential_vec_env(lambda: simple_spread_v3.parallel_env(), n_envs=8, seed=0)
        model = PPO("MlpPolicy", vec_env, gamma=transformed_gamma(0.99, 3))

    :param env_fn: a factory returning a *new* PettingZoo env on every call.
    :param n_envs: number of env copies.
    :param seed: copy ``i`` is reset with ``seed + i`` on the first reset.
    :param vec_env_cls: ``SequentialVecEnv`` (default), ``DummyVecEnv`` or ``SubprocVecEnv``.
    :param options: the :class:`~seqmarl.SequentialOptions` (or a dict of them).
    :param vec_env_kwargs: keyword arguments of the VecEnv class.
    :param monitor_dir: where SB3's monitors write their CSV files (``None``: not written):
        ``monitor.csv`` (``VecMonitor``) or ``<rank>.monitor.csv`` (``Monitor`` per copy), both
        read by SB3's ``load_results``.
    :param check_env_contract: how strictly the envs' results are checked (as in :class:`~seqmarl.SequentialEnv`).
    :return: the VecEnv.
    """
    if not callable(env_fn):
        raise TypeError(
            f"env_fn must be a factory that builds a new PettingZoo env, got {type(env_fn).__name__}: "
            "pass e.g. `lambda: my_module.parallel_env()`."
        )
    n_envs = checks.count("n_envs", n_envs)
    seed = checks.seed("seed", seed)
    resolved = SequentialOptions.build(options)
    if monitor_dir is not None:
        os.makedirs(monitor_dir, exist_ok=True)
    if vec_env_cls is None or (isinstance(vec_env_cls, type) and issubclass(vec_env_cls, SequentialVecEnv)):
        cls_ = SequentialVecEnv if vec_env_cls is None else vec_env_cls
        batched = cls_([env_fn] * n_envs, resolved, check_env_contract=check_env_contract, **(vec_env_kwargs or {}))
        if seed is not None:
            batched.seed(seed)
            batched.action_space.seed(seed)
        filename = None if monitor_dir is None else os.path.join(monitor_dir, "monitor.csv")
        return VecMonitor(batched, filename=filename)
    # Identities of the PettingZoo envs built in this process: DummyVecEnv's own check cannot see
    # them, because SequentialEnv is its own `unwrapped`.
    seen: set[int] = set()

    def make(rank: int) -> Callable[[], Monitor]:
        def _init() -> Monitor:
            env = SequentialEnv(new_parallel_env(env_fn, seen), resolved, check_env_contract)
            if seed is not None:
                env.action_space.seed(seed + rank)
            filename = None if monitor_dir is None else os.path.join(monitor_dir, str(rank))
            return Monitor(env, filename=filename)

        return _init

    vec_env = vec_env_cls([make(i) for i in range(n_envs)], **(vec_env_kwargs or {}))
    if seed is not None:
        vec_env.seed(seed)
    return vec_env


def sequential_parts(env: Any) -> tuple[SequentialEncoder, SequentialOptions] | None:
    """The encoder and options of a ``SequentialEnv``, a VecEnv of them (or a wrapper of one).

    :return: ``None`` for anything else (e.g. a plain PettingZoo env).
    """
    if isinstance(env, SequentialEnv):
        return env.encoder, env.options
    unwrapped = getattr(env, "unwrapped", None)
    if isinstance(unwrapped, SequentialEnv):
        return unwrapped.encoder, unwrapped.options
    if isinstance(env, VecEnv):
        try:
            encoder, options = env.get_attr("encoder", [0])[0], env.get_attr("options", [0])[0]
        except AttributeError:
            return None
        if isinstance(encoder, SequentialEncoder) and isinstance(options, SequentialOptions):
            return encoder, options
    return None
