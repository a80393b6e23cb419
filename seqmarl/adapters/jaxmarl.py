"""JaxMARL (SMAX, JaxMARL's MPE, ...) under the sequential transformation.

JaxMARL envs are functional: ``reset(key) -> (obs, state)`` and ``step_env(key, state, actions)``
are pure JAX functions. :class:`JaxMarlEnvBatch` jits and vmaps them over ``num_envs`` copies and
hands the batch to :class:`~seqmarl.SequentialVecEnv` (like :class:`~seqmarl.adapters.vmas.VmasEnvBatch`:
no Python env object per copy). :class:`JaxMarlParallelEnv` is one copy as a plain PettingZoo
``ParallelEnv`` (for ``SequentialEnv``, ``JointPolicy``, evaluation and PettingZoo's tests: the
generic :class:`~seqmarl.sequential.backends.BatchParallelEnv` over a batch of one);
:class:`SmaxParallelEnv` builds SMAX, JaxMARL's StarCraft stand-in, from a SMAC map name.

.. code-block:: python

    from seqmarl.adapters.jaxmarl import JaxMarlEnvBatch, make_smax
    vec_env = SequentialVecEnv(JaxMarlEnvBatch(make_smax("3m"), num_envs=64, seed=0))
    model = MaskablePPO("MlpPolicy", vec_env, gamma=transformed_gamma(0.99, vec_env.n_agents))

What the adapter does:

- **available actions** (``get_avail_actions``) become each agent's ``info["action_mask"]``, so
  ``action_masks()`` (MaskablePPO) only offers valid moves and attacks;
- **dead units leave**: an agent whose ``done`` is set mid-episode is terminated and drops out of
  ``agents`` (later rounds skip it); its action in the JAX step is its first available one (for
  SMAX, the always-available "stop");
- the **episode end**: a decided SMAX battle (one side all dead) is *terminated*; the time limit
  (``max_steps``: 100 real steps in SMAX, 25 in JaxMARL's MPE) without a decision is *truncated*;
- **SMAX win rate**: at the last step each agent's info has ``battle_won`` (every enemy dead, an
  ally alive); the mean of it over episodes is the win rate SMAX papers report;
- the global state: ``obs["world_state"]`` (SMAX) is ``state()`` / ``state_space``.

JaxMARL pins ``gymnasium < 1.4`` (through gymnax): ``pip install "seqmarl[jaxmarl]"`` in an
environment of its own if the rest needs a newer gymnasium.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from functools import partial
from typing import Any

import numpy as np
from gymnasium import spaces

from seqmarl.sequential.backends import BatchParallelEnv, EnvBatch, EnvSpec, ResetResult, StepResult

__all__ = ["JaxMarlEnvBatch", "JaxMarlParallelEnv", "SmaxParallelEnv", "make_jaxmarl", "make_smax", "to_gymnasium"]

_INSTALL = (
    'The JaxMARL adapter needs the jaxmarl package: pip install "seqmarl[jaxmarl]" (its own environment if needed).'
)
_WORLD_STATE = "world_state"


def _import_jax() -> tuple[Any, Any]:
    try:
        import jax
        import jax.numpy as jnp
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError(_INSTALL) from error
    return jax, jnp


#: JaxMARL envs built by id and arguments. A JaxMARL env is an immutable description of pure
#: functions, so every copy of one id can share one env object and, through _COMPILED, its jitted
#: step and reset: compiling costs seconds per copy, and a vec env or a distiller makes dozens.
_ENVS: dict[Any, Any] = {}
#: (env, jitted step, jitted reset) by the rules they were compiled for
_COMPILED: dict[Any, tuple[Any, Any, Any]] = {}


def _cached(key: Any, build: Any) -> Any:
    try:
        hash(key)
    except TypeError:  # unhashable arguments (arrays...): build a fresh env
        return build()
    if key not in _ENVS:
        _ENVS[key] = build()
    return _ENVS[key]


def make_jaxmarl(env_id: str, **env_kwargs: Any) -> Any:
    """``jaxmarl.make(env_id, **env_kwargs)`` (e.g. ``"MPE_simple_spread_v3"``), one object per id and arguments.

    :raises ImportError: naming the extra, when jaxmarl is missing.
    """
    try:
        import jaxmarl
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError(_INSTALL) from error
    return _cached(("make", env_id, tuple(sorted(env_kwargs.items()))), lambda: jaxmarl.make(env_id, **env_kwargs))


def make_smax(map_name: str, **env_kwargs: Any) -> Any:
    """JaxMARL's SMAX on a SMAC map (``"3m"``, ``"2s3z"``, ``"5m_vs_6m"``, ``"3s5z"``, ...).

    The allies are the agents; the enemies play JaxMARL's heuristic (``HeuristicEnemySMAX``, the
    setting of JaxMARL's SMAX benchmarks).

    :param map_name: a SMAC map name that SMAX knows.
    :param env_kwargs: forwarded to ``HeuristicEnemySMAX`` (``max_steps``, ``see_enemy_actions``, ...).
    :raises ValueError: for a map SMAX does not have, listing the ones it has.
    """
    try:
        from jaxmarl.environments.smax import map_name_to_scenario
        from jaxmarl.environments.smax.smax_env import MAP_NAME_TO_SCENARIO
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError(_INSTALL) from error
    if map_name not in MAP_NAME_TO_SCENARIO:
        raise ValueError(f"SMAX has no map {map_name!r}; its maps are {sorted(MAP_NAME_TO_SCENARIO)}.")
    import jaxmarl

    return _cached(
        ("smax", map_name, tuple(sorted(env_kwargs.items()))),
        lambda: jaxmarl.make("HeuristicEnemySMAX", scenario=map_name_to_scenario(map_name), **env_kwargs),
    )


def to_gymnasium(space: Any) -> spaces.Space:
    """A JaxMARL space as the gymnasium space seqmarl and SB3 speak."""
    kind = type(space).__name__
    if kind == "Discrete":
        return spaces.Discrete(int(space.n))
    if kind == "MultiDiscrete":
        return spaces.MultiDiscrete(np.asarray(space.num_categories))
    if kind == "Box":
        shape = tuple(int(d) for d in space.shape)
        dtype = np.dtype(space.dtype)
        low = np.broadcast_to(np.asarray(space.low, dtype=dtype), shape)
        high = np.broadcast_to(np.asarray(space.high, dtype=dtype), shape)
        return spaces.Box(low, high, shape, dtype=dtype)
    raise TypeError(f"JaxMARL space {space} has no gymnasium equivalent here; Box, Discrete and MultiDiscrete do.")


def _as_env(env: Any, env_kwargs: dict[str, Any]) -> Any:
    if isinstance(env, str):
        return make_jaxmarl(env, **env_kwargs)
    if env_kwargs:
        raise ValueError(f"env_kwargs {sorted(env_kwargs)} only apply to an env id; this env is already built.")
    if not (hasattr(env, "reset") and hasattr(env, "step_env") and hasattr(env, "agents")):
        raise TypeError(
            f"Expected a JaxMARL MultiAgentEnv (reset, step_env, agents) or its id, got {type(env).__name__}."
        )
    return env


def _battle(env: Any) -> tuple[int, int] | None:
    """``(allies, enemies)`` for a SMAX-like env (a battle that one side wins), else ``None``."""
    allies, enemies = getattr(env, "num_allies", None), getattr(env, "num_enemies", None)
    return (int(allies), int(enemies)) if allies is not None and enemies is not None else None


class JaxMarlEnvBatch(EnvBatch):
    """``num_envs`` copies of a JaxMARL env, stepped by one jitted, vmapped call.

    Copies that do not step this call (their round is not finished: departures make rounds of
    different lengths) keep their state: the batch steps every copy and selects.

    :param env: a JaxMARL ``MultiAgentEnv`` (e.g. :func:`make_smax`) or an id for ``jaxmarl.make``.
    :param num_envs: number of copies.
    :param seed: seeds copy ``i`` with ``seed + i`` at its first reset without a seed.
    :param env_kwargs: forwarded to ``jaxmarl.make`` when ``env`` is an id.
    """

    def __init__(self, env: Any, num_envs: int = 1, seed: int | None = None, **env_kwargs: Any) -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}.")
        jax, _ = _import_jax()
        self.jax_env = _as_env(env, env_kwargs)
        self.num_envs = num_envs
        self.agents = list(self.jax_env.agents)
        self._battle = _battle(self.jax_env)
        self._max_steps = getattr(self.jax_env, "max_steps", None)
        base = int(np.random.SeedSequence(seed).generate_state(1)[0]) if seed is None else int(seed)
        self._keys = np.stack([np.asarray(jax.random.PRNGKey(base + i)) for i in range(num_envs)])
        self._has_masks = _has_avail_actions(self.jax_env)
        rules = (self.jax_env, self.agents, self._has_masks)
        key = (id(self.jax_env), tuple(self.agents), self._has_masks, self._battle, self._max_steps)
        compiled = _COMPILED.get(key)
        if compiled is None or compiled[0] is not self.jax_env:  # shared by batches of one env (see _ENVS)
            compiled = (
                self.jax_env,
                jax.jit(partial(_step_copies, *rules, self._battle, self._max_steps)),
                jax.jit(partial(_reset_copies, *rules)),
            )
            _COMPILED[key] = compiled
        _, self._step_fn, self._reset_fn = compiled
        # a first reset gives the state pytree (and the world state's size); the copies' first
        # reset() draws from the same keys again
        _, self._state, first = self._reset_fn(self._keys, np.ones(num_envs, bool), None)
        state_space = None
        if _WORLD_STATE in first["obs"]:
            size = int(np.prod(first["obs"][_WORLD_STATE].shape[1:]))
            state_space = spaces.Box(-np.inf, np.inf, (size,), np.float32)
        self._has_state = state_space is not None
        name = getattr(self.jax_env, "name", None) or type(self.jax_env).__name__
        self.spec = EnvSpec(
            list(self.agents),
            {a: to_gymnasium(self.jax_env.observation_space(a)) for a in self.agents},
            {a: to_gymnasium(self.jax_env.action_space(a)) for a in self.agents},
            state_space,
            {"name": f"jaxmarl_{name}", "render_modes": []},
            None,
        )
        self._live = [list(self.agents) for _ in range(num_envs)]
        # what a departed agent (or an idle copy) plays: its first valid action, else zeros
        self._fill = {
            a: np.zeros((num_envs, *space.shape), space.dtype) for a, space in self.spec.action_spaces.items()
        }

    def __deepcopy__(self, memo: dict[int, Any]) -> JaxMarlEnvBatch:
        """A copy sharing the JAX env and its compiled functions (pure, so copying compiles nothing).

        SuperSuit's vec envs deep-copy their env once per copy; copied field by field, JaxMARL's
        wrappers recurse through their ``__getattr__``.
        """
        new = copy.copy(self)
        new._keys = self._keys.copy()  # the state pytree holds immutable JAX arrays: shared
        new._live = [list(live) for live in self._live]
        new._fill = {agent: fill.copy() for agent, fill in self._fill.items()}
        new.spec = copy.deepcopy(self.spec, memo)
        return new

    # ------------------------------------------------------------------ EnvBatch
    def reset(
        self, indices: Sequence[int], seeds: Sequence[int | None], options: Sequence[dict | None], with_state: bool
    ) -> list[ResetResult]:
        jax, _ = _import_jax()
        mask = np.zeros(self.num_envs, bool)
        for i, seed in zip(indices, seeds, strict=True):
            mask[i] = True
            if seed is not None:
                self._keys[i] = np.asarray(jax.random.PRNGKey(int(seed)))
        keys, self._state, out = self._call(self._reset_fn, self._keys, mask, self._state)
        self._keys = keys
        results = []
        for i in indices:
            self._live[i] = list(self.agents)
            observations = {a: out["obs"][a][i] for a in self.agents}
            infos = self._infos(i, out["avail"], self.agents)
            state = out["obs"][_WORLD_STATE][i].reshape(-1) if with_state and self._has_state else None
            results.append(ResetResult(observations, infos, list(self.agents), state))
        return results

    def step(
        self, indices: Sequence[int], joint_actions: Sequence[dict[str, Any]], with_state: bool
    ) -> list[StepResult]:
        mask = np.zeros(self.num_envs, bool)
        actions = {a: fill.copy() for a, fill in self._fill.items()}
        for i, joint in zip(indices, joint_actions, strict=True):
            mask[i] = True
            for agent, action in joint.items():
                actions[agent][i] = action
        keys, self._state, out = self._call(self._step_fn, self._keys, mask, self._state, actions)
        self._keys = keys
        results = []
        for i in indices:
            live = self._live[i]
            done_all, truncated_all = bool(out["done_all"][i]), bool(out["truncated"][i])
            observations = {a: out["obs"][a][i] for a in live}
            rewards = {a: float(out["rewards"][a][i]) for a in live}
            terminations = {a: (done_all and not truncated_all) or bool(out["dones"][a][i]) for a in live}
            truncations = {a: done_all and truncated_all and not bool(out["dones"][a][i]) for a in live}
            if done_all:  # a time limit ends the episode of every agent still alive as truncated
                terminations = {a: not truncations[a] for a in live}
            infos = self._infos(i, out["avail"], live)
            if done_all and self._battle is not None:
                won = bool(out["won"][i])
                for info in infos.values():
                    info["battle_won"] = won
            self._live[i] = [] if done_all else [a for a in live if not bool(out["dones"][a][i])]
            state = out["obs"][_WORLD_STATE][i].reshape(-1) if with_state and self._has_state else None
            results.append(
                StepResult(observations, rewards, terminations, truncations, infos, list(self._live[i]), state)
            )
        return results

    def get_attr(self, name: str, indices: Sequence[int]) -> list[Any]:
        value = getattr(self.jax_env, name)
        return [value for _ in indices]

    def set_attr(self, name: str, value: Any, indices: Sequence[int]) -> None:
        raise AttributeError(f"A JaxMARL env is immutable (its step is compiled): cannot set {name!r}.")

    def env_method(self, name: str, args: tuple, kwargs: dict, indices: Sequence[int]) -> list[Any]:
        method = getattr(self.jax_env, name)
        return [method(*args, **kwargs) for _ in indices]

    def close(self) -> None:
        pass

    # ------------------------------------------------------------------ helpers
    def _call(self, fn: Any, *args: Any) -> tuple[np.ndarray, Any, dict[str, Any]]:
        jax, _ = _import_jax()
        keys, state, outputs = fn(*args)
        # one transfer for everything the Python side reads; the state stays on the device
        keys, outputs = jax.device_get((keys, outputs))
        return np.array(keys), state, outputs

    def _infos(self, i: int, avail: dict[str, np.ndarray], agents: list[str]) -> dict[str, Any]:
        """Copy ``i``'s infos (its action masks), remembering each agent's first valid action."""
        if not self._has_masks:
            return {a: {} for a in agents}
        for agent in self.agents:
            self._fill[agent][i] = np.argmax(avail[agent][i])
        return {a: {"action_mask": avail[a][i]} for a in agents}


def _has_avail_actions(env: Any) -> bool:
    """Whether the env implements ``get_avail_actions`` (SMAX does; JaxMARL's MPE does not)."""
    jax, _ = _import_jax()
    try:
        jax.eval_shape(lambda key: env.get_avail_actions(env.reset(key)[1]), jax.random.PRNGKey(0))
    except NotImplementedError:
        return False
    return True


def _avail(env: Any, agents: list[str], has_masks: bool, state: Any) -> dict[str, Any]:
    jax, jnp = _import_jax()
    if not has_masks:
        return {}
    avail = jax.vmap(env.get_avail_actions)(state)
    return {a: avail[a].astype(jnp.int8) for a in agents}  # gymnasium's mask dtype


def _select(mask: Any, new: Any, old: Any) -> Any:
    """``new`` where ``mask`` (one flag per copy), else ``old``, leaf by leaf."""
    jax, jnp = _import_jax()

    def pick(x: Any, y: Any) -> Any:
        return jnp.where(mask.reshape((-1,) + (1,) * (x.ndim - 1)), x, y)

    return jax.tree.map(pick, new, old)


def _reset_copies(
    env: Any, agents: list[str], has_masks: bool, keys: Any, mask: Any, old_state: Any
) -> tuple[Any, Any, Any]:
    jax, jnp = _import_jax()
    split = jax.vmap(jax.random.split)(keys)
    obs, state = jax.vmap(env.reset)(split[:, 1])
    if old_state is not None:  # only the masked copies reset; the observations are read for those only
        state = _select(mask, state, old_state)
    keys = jnp.where(mask[:, None], split[:, 0], keys)
    return keys, state, {"obs": obs, "avail": _avail(env, agents, has_masks, state)}


def _step_copies(
    env: Any,
    agents: list[str],
    has_masks: bool,
    battle: tuple[int, int] | None,
    max_steps: int | None,
    keys: Any,
    mask: Any,
    state: Any,
    actions: Any,
) -> tuple[Any, Any, Any]:
    jax, jnp = _import_jax()
    split = jax.vmap(jax.random.split)(keys)
    new_keys, step_keys = split[:, 0], split[:, 1]

    def one(key: Any, copy_state: Any, joint: Any) -> Any:
        obs, next_state, rewards, dones, _ = env.step_env(key, copy_state, joint)
        return obs, next_state, rewards, dones

    obs, next_state, rewards, dones = jax.vmap(one)(step_keys, state, actions)
    next_state = _select(mask, next_state, state)
    keys = jnp.where(mask[:, None], new_keys, keys)
    inner = getattr(next_state, "state", next_state)  # HeuristicEnemySMAX wraps SMAX's state
    done_all = dones["__all__"]
    won = jnp.zeros_like(done_all)
    if battle is not None:
        allies, _ = battle
        alive = inner.unit_alive
        allies_dead = ~jnp.any(alive[:, :allies], axis=1)
        enemies_dead = ~jnp.any(alive[:, allies:], axis=1)
        decided = allies_dead | enemies_dead
        won = enemies_dead & ~allies_dead
        truncated = done_all & ~decided
    elif max_steps is not None:
        truncated = done_all & (inner.step >= max_steps)
    else:
        truncated = jnp.zeros_like(done_all)
    out = {
        "obs": obs,
        "avail": _avail(env, agents, has_masks, next_state),
        "rewards": {a: rewards[a] for a in agents},
        "dones": {a: dones[a] for a in agents},
        "done_all": done_all,
        "truncated": truncated,
        "won": won,
    }
    return keys, next_state, out


class JaxMarlParallelEnv(BatchParallelEnv):
    """One JaxMARL env as a PettingZoo ``ParallelEnv``.

    The generic :class:`~seqmarl.sequential.backends.BatchParallelEnv` over a
    :class:`JaxMarlEnvBatch` of one copy; a deep copy compiles nothing (see
    :meth:`JaxMarlEnvBatch.__deepcopy__`).

    :param env: a JaxMARL ``MultiAgentEnv`` or an id for ``jaxmarl.make``.
    :param seed: the seed of the first reset without one.
    :param env_kwargs: forwarded to ``jaxmarl.make`` when ``env`` is an id.
    """

    batch: JaxMarlEnvBatch

    def __init__(self, env: Any, seed: int | None = None, **env_kwargs: Any) -> None:
        super().__init__(JaxMarlEnvBatch(env, 1, seed=seed, **env_kwargs))

    @property
    def jax_env(self) -> Any:
        """The JaxMARL env underneath."""
        return self.batch.jax_env


class SmaxParallelEnv(JaxMarlParallelEnv):
    """SMAX on a SMAC map as a PettingZoo ``ParallelEnv``: ``SmaxParallelEnv("3m")``.

    :param map_name: ``"3m"``, ``"2s3z"``, ``"5m_vs_6m"``, ``"3s5z"``, ... (see :func:`make_smax`).
    :param seed: the seed of the first reset without one.
    :param env_kwargs: forwarded to ``HeuristicEnemySMAX``.
    """

    def __init__(self, map_name: str, seed: int | None = None, **env_kwargs: Any) -> None:
        super().__init__(make_smax(map_name, **env_kwargs), seed=seed)
        self.metadata = {**self.metadata, "name": f"smax_{map_name}"}
