"""String ids for the environments seqmarl ships, and the families of :mod:`seqmarl.envs.families`.

.. code-block:: python

    from seqmarl.envs import make, registered_ids
    env = make("matrix-multitask")                  # the paper's 10-task matrix game
    env = make("mpe2/simple_spread_v3", N=3)        # any mpe2 module, via its parallel_env()
    env = make("lbf/Foraging-8x8-2p-3f-v3")         # a family's own task name
"""

from __future__ import annotations

import difflib
from collections.abc import Callable
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv

from .families import FAMILIES, make_family_env
from .matrix_game import MatrixGame
from .presets import CLIMBING, HETERO, MULTITASK_MATRICES, RISKY3, TABLE1, TABLE3, TABLE5, penalty

__all__ = ["EnvFactory", "make", "register", "registered_ids"]

EnvFactory = Callable[..., ParallelEnv]
"""Anything called with the keyword arguments of :func:`make` that returns a ``ParallelEnv``."""

MPE2_PREFIX = "mpe2/"
_REGISTRY: dict[str, EnvFactory] = {}


def register(env_id: str, factory: EnvFactory, overwrite: bool = False) -> None:
    """Make ``factory`` available as ``make(env_id, **kwargs)``.

    :param env_id: the id; ids under ``"mpe2/"`` registered here take precedence over mpe2 modules.
    :param factory: callable taking the keyword arguments of :func:`make` and returning the env.
    :param overwrite: replace an existing registration instead of raising.
    """
    if not isinstance(env_id, str) or not env_id.strip():
        raise TypeError(f"env_id must be a non-empty string, got {env_id!r}.")
    if not callable(factory):
        raise TypeError(f"factory for {env_id!r} must be callable (a class or function), got {factory!r}.")
    if env_id in _REGISTRY and not overwrite:
        raise ValueError(f"{env_id!r} is already registered; pass overwrite=True to replace it.")
    _REGISTRY[env_id] = factory


def registered_ids() -> list[str]:
    """:return: every id :func:`make` accepts, sorted; mpe2 ids are listed when mpe2 is installed."""
    return sorted(set(_REGISTRY) | {MPE2_PREFIX + name for name in _mpe2_modules()})


def make(env_id: str, **kwargs: Any) -> ParallelEnv:
    """Build a registered environment, or one of a family (:mod:`seqmarl.envs.families`).

    :param env_id: a registered id (see :func:`registered_ids`), ``"<family>/<task>"``, e.g.
        ``"mpe2/simple_spread_v3"``, ``"lbf/Foraging-8x8-2p-3f-v3"``, ``"vmas/balance"``, or an
        import path ``package.module:factory`` of a function returning a PettingZoo env (an AEC
        env is converted with PettingZoo's ``aec_to_parallel``), as ``seqmarl train --env`` takes.
    :param kwargs: passed to the factory, e.g. ``episode_length=5`` or ``render_mode="ansi"``.
    :return: a fresh PettingZoo ``ParallelEnv``.
    :raises ValueError: for an unknown id, suggesting the closest, or an import path that cannot be imported.
    :raises ImportError: naming the extra to install, for a family whose package is missing.
    """
    if not isinstance(env_id, str):
        raise TypeError(f"env_id must be a string such as 'matrix-multitask', got {env_id!r}.")
    if env_id in _REGISTRY:
        return _REGISTRY[env_id](**kwargs)
    if ":" in env_id:
        # imported here: the registry needs nothing of seqmarl's core until an import path is given
        from seqmarl.sequential.parallel import as_parallel_env
        from seqmarl.sequential.serialization import import_object

        factory = import_object(env_id)
        if not callable(factory):
            raise ValueError(f"{env_id!r} is {factory!r}, not a factory (a callable returning a PettingZoo env).")
        return as_parallel_env(factory(**kwargs))
    if env_id.partition("/")[0] in FAMILIES and "/" in env_id:
        return make_family_env(env_id, **kwargs)
    raise ValueError(_unknown_id_message(env_id, registered_ids()))


def _unknown_id_message(env_id: str, known: list[str]) -> str:
    close = difflib.get_close_matches(env_id, known, n=3, cutoff=0.6)
    hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    families = ", ".join(f"{name}/<task>" for name in FAMILIES)
    return f"Unknown environment id {env_id!r}.{hint} Registered ids: {', '.join(known)}; families: {families}."


def _mpe2_modules() -> list[str]:
    return FAMILIES["mpe2"].tasks()


def _matrix_factory(env_id: str, payoffs: Any, **defaults: Any) -> EnvFactory:
    def factory(**kwargs: Any) -> MatrixGame:
        return MatrixGame(payoffs, **{"name": env_id, **defaults, **kwargs})

    factory.__doc__ = f"Build {env_id!r}, a :class:`MatrixGame`; keyword arguments override {defaults}."
    return factory


def _penalty_factory(k: float = -100.0, **kwargs: Any) -> MatrixGame:
    """Build ``"matrix-penalty"``: the penalty game with miscoordination penalty ``k``."""
    return MatrixGame(penalty(k), **{"name": "matrix-penalty", **kwargs})


def _register_builtins() -> None:
    presets: dict[str, np.ndarray | tuple[np.ndarray, ...]] = {
        "matrix-multitask": MULTITASK_MATRICES,
        "matrix-table1": TABLE1,
        "matrix-table3": TABLE3,
        "matrix-table5": TABLE5,
        "matrix-climbing": CLIMBING,
        "matrix-risky3": RISKY3,
        "matrix-hetero": HETERO,
    }
    for env_id, payoffs in presets.items():
        register(env_id, _matrix_factory(env_id, payoffs))
    register("matrix-penalty", _penalty_factory)
    # The paper's "Markov game" (Appendix B.6): the multi-task matrices with the next task
    # drawn uniformly after each of 10 moves.
    register(
        "matrix-markov",
        _matrix_factory("matrix-markov", MULTITASK_MATRICES, task_transitions="uniform", episode_length=10),
    )


_register_builtins()
