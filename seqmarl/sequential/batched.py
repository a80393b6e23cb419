"""``SequentialVecEnv``: Algorithm 1 over a batch of multi-agent envs, as one SB3 ``VecEnv``.

The same transformation as ``DummyVecEnv([Monitor(SequentialEnv(env)) ...])``, sub-step for
sub-step (tested), without its per-copy Python work at every sub-step: the rounds of all copies
live in arrays (acting position, own observations, previous-action slots, masks), and one call
of :meth:`SequentialEncoder.encode` builds every copy's observation. Per-copy Python work is
left where the PettingZoo API forces it: once per *real* step, to read the envs' dicts.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from stable_baselines3.common.monitor import Monitor, ResultsWriter
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from seqmarl.sequential.backends import (
    EnvBatch,
    JointActions,
    LocalEnvBatch,
    ResetResult,
    StackedObservations,
    StepResult,
    SubprocEnvBatch,
)
from seqmarl.sequential.batched_actions import BatchedActionMap
from seqmarl.sequential.encoding import ObservationMode, SequentialEncoder
from seqmarl.sequential.round import (
    Order,
    TeamReward,
    checked_team_reward,
    draw_order,
    ended_by_termination,
    final_observation,
    live_agents,
    resolve_order,
    resolve_team_reward,
)

#: ``get_attr`` names answered by the vec env itself (as ``SequentialEnv`` would), not the PettingZoo env.
_WRAPPER_ATTRIBUTES = frozenset(
    {"encoder", "n_agents", "order", "team_reward", "observation_space", "action_space", "real_steps",
     "acting_agent", "render_mode", "metadata", "action_masks"}
)  # fmt: skip


class SequentialVecEnv(VecEnv):
    """``n`` copies of a PettingZoo env under the sequential transformation, batched.

    Equivalent to ``DummyVecEnv`` of ``Monitor(SequentialEnv(env))`` (same observations, rewards,
    dones, infos incl. ``info["episode"]``, masks and random orders for the same seeds), but
    builds every copy's sub-step observation in one numpy call. With ``n_workers >= 1`` the
    PettingZoo envs step in worker processes; only the last sub-step of a round reaches them.

    .. code-block:: python

        vec_env = SequentialVecEnv([lambda: simple_spread_v3.parallel_env()] * 16)
        model = PPO("MlpPolicy", vec_env, gamma=transformed_gamma(0.99, 3))
        model.learn(100_000)

    :param env_fns: factories, each returning a new PettingZoo env; or an :class:`EnvBatch`
        (e.g. :class:`seqmarl.adapters.vmas.VmasEnvBatch`, a natively batched simulator).
    :param order: acting order, as in :class:`~seqmarl.SequentialEnv`.
    :param team_reward: team reward, as in :class:`~seqmarl.SequentialEnv`.
    :param include_state: append the env's global ``state()``.
    :param observation_mode: ``"flat"`` or ``"dict"``.
    :param share_actions: show the previous agents' actions (``False``: the shared-policy baseline).
    :param n_workers: ``0`` steps the envs in this process; ``k >= 1`` in ``k`` worker processes.
    :param start_method: ``multiprocessing`` start method of the workers (see :class:`SubprocEnvBatch`).
    :param main_envs: with workers, how many envs this process steps itself while the workers
        step theirs (see :class:`SubprocEnvBatch`; on 2 cores: ``n_workers=1`` and ``main_envs`` a
        bit under half).
    :param spin_s: with workers, seconds each process busy-polls its pipe before blocking
        (see :class:`SubprocEnvBatch`; ``0``: block at once).
    :param monitor_dir: where to write SB3 ``Monitor`` CSV files ``<rank>.monitor.csv`` (``None``: none).
    """

    def __init__(
        self,
        env_fns: Sequence[Callable[[], Any]] | EnvBatch,
        order: Order = "fixed",
        team_reward: TeamReward = "mean",
        include_state: bool = False,
        observation_mode: ObservationMode = "flat",
        share_actions: bool = True,
        n_workers: int = 0,
        start_method: str | None = None,
        monitor_dir: str | None = None,
        main_envs: int = 0,
        spin_s: float = 0.0,
    ) -> None:
        if isinstance(env_fns, EnvBatch):
            self.batch: EnvBatch = env_fns
        elif n_workers > 0:
            self.batch = SubprocEnvBatch(list(env_fns), n_workers, start_method, main_envs, spin_s)
        elif main_envs or spin_s:
            raise ValueError("main_envs and spin_s need worker processes (n_workers >= 1).")
        else:
            self.batch = LocalEnvBatch(list(env_fns))
        spec = self.batch.spec
        if include_state and spec.state_space is None:
            self.batch.close()
            raise ValueError(
                "include_state=True but the env has no `state_space`: use include_state=False or an env "
                "that implements state()."
            )
        self.encoder = SequentialEncoder(
            spec.possible_agents,
            spec.observation_spaces,
            spec.action_spaces,
            state_space=spec.state_space if include_state else None,
            share_actions=share_actions,
            observation_mode=observation_mode,
        )
        self.order = order
        self._order_fn = resolve_order(order)
        self.team_reward = team_reward
        self._team_reward_fn = resolve_team_reward(team_reward)
        self._spec = spec
        n_envs, enc = self.batch.num_envs, self.encoder
        self._actions = BatchedActionMap(enc)
        self._rows = np.arange(n_envs)
        self._names = np.array(enc.agents, dtype=object)
        # The rounds of all copies. Rows of departed agents hold stale values that nobody reads.
        self._order_idx = np.zeros((n_envs, enc.n_agents), dtype=np.int64)
        self._order_names: list[list[str]] = [[] for _ in range(n_envs)]
        self._round_len = np.zeros(n_envs, dtype=np.int64)
        self._pos = np.zeros(n_envs, dtype=np.int64)
        self._own = np.zeros((n_envs, enc.n_agents, enc.own_obs_dim), dtype=np.float32)
        self._slots = np.zeros((n_envs, enc.n_agents, enc.slot_dim), dtype=np.float32)
        self._masks = np.zeros((n_envs, *self._actions.default_masks.shape), dtype=bool)
        self._executed: np.ndarray = np.zeros(
            (n_envs, enc.n_agents, self._actions.n_components), dtype=self._executed_dtype()
        )
        state_dim = enc.layout["state"].stop - enc.layout["state"].start if enc.includes_state else 0
        self._state = np.zeros((n_envs, state_dim), dtype=np.float32)
        # Agents whose ``encoder.own_observation`` is a float32 copy: done here straight into the
        # batch array (the profile's largest per-copy cost).
        self._plain_box = enc.plain_copy_dims
        # With every agent such a Box of one size, a whole round's observations are one copy.
        dims = set(self._plain_box.values())
        self._uniform_dim = dims.pop() if len(self._plain_box) == enc.n_agents and len(dims) == 1 else None
        self._fixed_order = isinstance(order, str) and order == "fixed"
        #: copies whose masks are their agents' defaults (no env mask seen since the last write)
        self._default_masks = np.zeros(n_envs, dtype=bool)
        self._rngs: list[np.random.Generator | None] = [None] * n_envs
        #: real env steps of each copy over its lifetime (``SequentialEnv.real_steps``)
        self.real_steps = np.zeros(n_envs, dtype=np.int64)
        # Monitor's bookkeeping
        self._ep_return = np.zeros(n_envs, dtype=np.float64)
        self._ep_len = np.zeros(n_envs, dtype=np.int64)
        self._t_start = time.time()
        self._writers: list[ResultsWriter] | None = None
        if monitor_dir is not None:
            os.makedirs(monitor_dir, exist_ok=True)
            self._writers = [
                ResultsWriter(os.path.join(monitor_dir, str(i)), header={"t_start": self._t_start, "env_id": "None"})
                for i in range(n_envs)
            ]
        self._started = False
        self._pending: np.ndarray | None = None
        super().__init__(n_envs, enc.observation_space, enc.action_space)
        self.metadata = spec.metadata or self.metadata

    @property
    def n_agents(self) -> int:
        """Number of possible agents (sub-steps in a full round)."""
        return self.encoder.n_agents

    def _executed_dtype(self) -> type:
        return np.float64 if self.encoder.action_kind == "box" else np.int64

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> VecEnvObs:
        indices = list(range(self.num_envs))
        seeds = list(self._seeds)
        options = [opts if opts else None for opts in self._options]
        for i, seed in enumerate(seeds):
            if seed is not None:
                self._rngs[i] = seeding.np_random(seed)[0]
        results = self.batch.reset(indices, seeds, options, self.encoder.includes_state)
        self._begin_episodes(indices, results)
        self._reset_seeds()
        self._reset_options()
        self._started = True
        return self._observe()

    def step_async(self, actions: np.ndarray) -> None:
        self._pending = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if not self._started or self._pending is None:
            raise RuntimeError("Call reset() before step() (SB3 algorithms do this).")
        rows = self._rows
        acting = self._order_idx[rows, self._pos]
        executed, encodings = self._actions.map(acting, self._pending, self._masks[rows, acting])
        self._pending = None
        self._slots[rows, acting, 0] = 1.0
        self._slots[rows, acting, 1:] = encodings
        self._executed[rows, acting] = executed
        self._pos += 1
        self._ep_len += 1
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        ending = np.flatnonzero(self._pos >= self._round_len)
        if not ending.size:  # an intermediate sub-step of every copy
            acting = self._order_idx[rows, self._pos]
            infos = [{"acting_agent": name, "TimeLimit.truncated": False} for name in self._names[acting].tolist()]
            return self._observe(acting), rewards, dones, infos
        infos = [{} for _ in range(self.num_envs)]
        self._end_rounds(ending.tolist(), rewards, dones, infos)
        acting = self._order_idx[rows, self._pos]
        for info, name in zip(infos, self._names[acting].tolist(), strict=True):
            if not info:
                info["acting_agent"] = name
                info["TimeLimit.truncated"] = False
        return self._observe(acting), rewards, dones, infos

    def action_masks(self) -> np.ndarray:
        """Valid actions of every copy's acting agent, shape ``(num_envs, n_actions)`` (MaskablePPO's format)."""
        rows = self._rows
        return self._masks[rows, self._order_idx[rows, self._pos]].copy()

    def close(self) -> None:
        self.batch.close()
        for writer in self._writers or []:
            writer.close()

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
        # Episode statistics are Monitor's, so SB3's evaluate_policy reads info["episode"].
        return [wrapper_class is Monitor for _ in self._get_indices(indices)]

    # ------------------------------------------------------------------ rounds
    def _wrapper_attr(self, name: str, i: int) -> Any:
        if name == "real_steps":
            return int(self.real_steps[i])
        if name == "acting_agent":
            return self._names[self._order_idx[i, self._pos[i]]] if self._started else None
        if name == "render_mode":
            return self._spec.render_mode
        if name == "metadata":
            return self._spec.metadata
        if name == "action_masks":  # a per-copy callable, as SequentialEnv's method (sb3-contrib checks for it)
            return lambda: self.action_masks()[i]
        return getattr(self, name)

    def _rng(self, i: int) -> np.random.Generator:
        rng = self._rngs[i]
        if rng is None:  # like gymnasium's lazily seeded np_random
            rng = self._rngs[i] = seeding.np_random()[0]
        return rng

    def _observe(self, acting: np.ndarray | None = None) -> VecEnvObs:
        rows = self._rows
        if acting is None:
            acting = self._order_idx[rows, self._pos]
        state = self._state if self.encoder.includes_state else None
        return self.encoder.encode(self._own[rows, acting], acting, self._slots, state)

    def _begin_episodes(self, copies: list[int], results: list[ResetResult]) -> None:
        lives = [live_agents(self.encoder.agents, result.agents) for result in results]
        if not all(lives):
            raise ValueError("The PettingZoo env has no live agents right after reset().")
        self._begin_rounds(copies, lives, results)
        for i, result in zip(copies, results, strict=True):
            self._ep_return[i] = 0.0
            self._ep_len[i] = 0
            self.reset_infos[i] = {"acting_agent": self._order_names[i][0], "pettingzoo_infos": result.infos}

    def _begin_rounds(self, copies: list[int], lives: list[list[str]], results: Sequence[Any]) -> None:
        """Set up the rounds of ``copies``: the rules of :class:`~seqmarl.sequential.round.Round`.

        :param lives: each copy's live agents.
        :param results: each copy's :class:`StepResult` or :class:`ResetResult`.
        """
        enc = self.encoder
        dim = self._uniform_dim
        # The common case, done for all copies at once: every agent has a float32 Box observation
        # of one size and there is no env mask, so the encoder's rules reduce to a float32 copy of
        # the observations and the default masks.
        batch: list[int] = []
        arrays: list[np.ndarray] = []
        one_by_one: list[tuple[int, list[str], Any]] = []
        for i, live, result in zip(copies, lives, results, strict=True):
            observations = result.observations
            order = list(live) if self._fixed_order else draw_order(self._order_fn, live, self._rng(i))
            stacked = type(observations) is StackedObservations and observations.agents == tuple(order)
            if not stacked and not all(agent in observations for agent in order):
                missing = [agent for agent in order if agent not in observations]
                raise ValueError(f"The env returned no observation for the live agents {missing}.")
            if order != self._order_names[i]:
                self._order_names[i] = order
                self._round_len[i] = len(order)
                self._order_idx[i, : len(order)] = [enc.agent_index[agent] for agent in order]
            infos = result.infos or {}
            if dim is not None and all(type(info) is dict and not info for info in infos.values()):
                batch.append(i)
                if stacked:  # sent as one array by a worker
                    arrays.extend(observations.block)
                else:
                    arrays.extend([observations[agent] for agent in order])
            else:
                one_by_one.append((i, order, result))
        rows = np.asarray(copies, dtype=np.int64)
        self._pos[rows] = 0
        self._slots[rows] = 0.0
        if batch and not self._fill_batch(batch, arrays):
            one_by_one += [(i, self._order_names[i], results[copies.index(i)]) for i in batch]
        for i, order, result in one_by_one:
            self._fill_round(i, order, result.observations, result.infos or {})
        if enc.includes_state:
            for i, result in zip(copies, results, strict=True):
                self._state[i] = enc.flatten_state(result.state)

    def _fill_batch(self, batch: list[int], arrays: list[np.ndarray]) -> bool:
        """Own observations and default masks of the copies ``batch``, from their agents' ``arrays``.

        :return: ``False`` (nothing written) unless every array is float32 of the agents' size.
        """
        dim = int(self._uniform_dim)  # type: ignore[arg-type]
        try:
            block = np.stack(arrays)
        except (ValueError, TypeError):
            return False  # the agent-by-agent path words the error
        # float32 throughout: the agent-by-agent float32 copy, value for value
        if block.dtype != np.float32 or block.size != len(arrays) * dim:
            return False
        rows = np.asarray(batch, dtype=np.int64)
        lengths = self._round_len[rows]
        if bool(np.all(lengths == self.encoder.n_agents)):
            self._own[rows[:, None], self._order_idx[rows], :dim] = block.reshape(len(batch), -1, dim)
        else:
            columns = np.concatenate([self._order_idx[i, :n] for i, n in zip(batch, lengths.tolist(), strict=True)])
            self._own[np.repeat(rows, lengths), columns, :dim] = block.reshape(-1, dim)
        stale = rows[~self._default_masks[rows]]
        if stale.size:
            self._masks[stale] = self._actions.default_masks
            self._default_masks[stale] = True
        return True

    def _fill_round(self, i: int, order: list[str], observations: Mapping, infos: Mapping) -> None:
        """Own observations and masks of copy ``i``'s round, agent by agent."""
        enc = self.encoder
        index, plain, default_masks = enc.agent_index, self._plain_box, self._actions.default_masks
        self._default_masks[i] = False
        for agent in order:
            a = index[agent]
            dim = plain.get(agent)
            info = infos.get(agent)
            if dim is None or (isinstance(info, Mapping) and info.get("action_mask") is not None):
                self._own[i, a], self._masks[i, a] = enc.agent_input(agent, observations[agent], info)
            else:
                # A float32 Box observation and no env mask: the encoder's rules reduce to a copy and
                # the agent's default mask.
                self._own[i, a, :dim] = np.asarray(observations[agent], dtype=np.float32).reshape(dim)
                self._masks[i, a] = default_masks[a]

    def _joint_actions(self, ending: list[int]) -> JointActions:
        """The joint actions of the copies in ``ending``, in their acting order."""
        names = [self._order_names[i] for i in ending]
        rows = np.asarray(ending, dtype=np.int64)
        values = self._actions.values(self._executed[rows])
        if values is not None:  # one array: (copy, agent index, ...) -> (copy, acting position, ...)
            order = self._order_idx[rows].reshape(len(ending), -1, *([1] * (values.ndim - 2)))
            return JointActions.from_packed(names, np.take_along_axis(values, order, axis=1))
        value, index = self._actions.value, self.encoder.agent_index
        return JointActions(
            {agent: value(index[agent], self._executed[i, index[agent]]) for agent in order}
            for i, order in zip(ending, names, strict=True)
        )

    def _end_rounds(self, ending: list[int], rewards: np.ndarray, dones: np.ndarray, infos: list[dict]) -> None:
        """Step the real envs of the copies whose round is complete, then start their next round.

        With worker processes, the copies whose results are in are processed while the others
        still step.
        """
        joints = self._joint_actions(ending)
        with_state = self.encoder.includes_state
        finished: list[int] = []
        parts = self.batch.step_parts(ending, joints, with_state)
        try:
            for positions, results in parts:
                copies = [ending[p] for p in positions]
                finished += self._after_real_steps(
                    copies, [joints[p] for p in positions], results, rewards, dones, infos
                )
        finally:
            close = getattr(parts, "close", None)
            if close is not None:
                close()
        if finished:
            finished.sort()
            resets = self.batch.reset(finished, [None] * len(finished), [None] * len(finished), with_state)
            self._begin_episodes(finished, resets)

    def _after_real_steps(
        self,
        copies: list[int],
        joints: list[dict],
        results: list[StepResult],
        rewards: np.ndarray,
        dones: np.ndarray,
        infos: list[dict],
    ) -> list[int]:
        """``SequentialEnv.step``'s round end for ``copies``, plus Monitor; returns those whose episode ended."""
        enc = self.encoder
        rows = np.asarray(copies, dtype=np.int64)
        self.real_steps[rows] += 1
        real_steps = self.real_steps[rows].tolist()
        continuing: list[int] = []
        lives: list[list[str]] = []
        continuing_results: list[StepResult] = []
        finished: list[int] = []
        for i, joint, result, real_step in zip(copies, joints, results, real_steps, strict=True):
            reward = checked_team_reward(self._team_reward_fn, result.rewards, real_step)
            rewards[i] = reward
            self._ep_return[i] += reward
            infos[i] = {
                "round_end": True,
                "joint_action": joint,
                "agent_rewards": dict(result.rewards),
                "pettingzoo_infos": result.infos,
            }
            live = live_agents(enc.agents, result.agents, result.terminations, result.truncations)
            if live:
                continuing.append(i)
                lives.append(live)
                continuing_results.append(result)
            else:
                finished.append(i)
                self._end_episode(i, result, infos[i], dones)
        if continuing:
            self._begin_rounds(continuing, lives, continuing_results)
            for i in continuing:
                info = infos[i]
                info["acting_agent"] = self._order_names[i][0]
                info["TimeLimit.truncated"] = False
        return finished

    def _end_episode(self, i: int, result: StepResult, info: dict[str, Any], dones: np.ndarray) -> None:
        ended = self._order_names[i]
        terminated = ended_by_termination(ended, result.terminations)
        info["acting_agent"] = None
        dones[i] = True
        info["TimeLimit.truncated"] = not terminated
        episode = {
            "r": round(float(self._ep_return[i]), 6),
            "l": int(self._ep_len[i]),
            "t": round(time.time() - self._t_start, 6),
        }
        if self._writers is not None:
            self._writers[i].write_row(episode)
        info["episode"] = episode
        info["terminal_observation"] = final_observation(self.encoder, ended[0], result.observations, result.state)
