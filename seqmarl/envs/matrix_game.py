"""Cooperative n-player matrix games as PettingZoo ``ParallelEnv`` s, with exact analysis.

A game is one payoff tensor per task. Every player receives the same (team) reward
``payoffs[task][a_0, ..., a_{n-1}]``. An episode lasts ``episode_length`` simultaneous moves;
between moves the task either stays fixed or follows a Markov chain that does not depend on
the actions (the paper's "Markov game", Appendix B.6). Because the games are tiny, optimal
values and the returns of given policies are computed exactly rather than estimated.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Mapping
from typing import Any, Final, cast

import gymnasium
import numpy as np
import numpy.typing as npt
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from seqmarl.envs.arguments import as_distribution, as_gamma, as_index, as_payoffs

__all__ = ["ActFn", "MatrixGame", "ProbFn"]

FloatArray = npt.NDArray[np.float64]
ObsDict = dict[str, npt.NDArray[np.float32]]
ActFn = Callable[[ObsDict], Mapping[str, Any]]
"""A deterministic joint policy: observations of every agent -> ``{agent: action}``."""
ProbFn = Callable[[ObsDict], npt.ArrayLike]
"""A stochastic joint policy: observations -> joint action probabilities, shape ``(k_1..k_n)``."""

_CONFIG_ATOL = 1e-6  # task_probs / task_transitions typed by hand or computed in float64
_POLICY_ATOL = 1e-5  # joint probabilities from float32 networks, multiplied across agents


def _array_view(attribute: str, doc: str) -> Any:
    """A property that returns the frozen array ``env.<attribute>`` and cannot be set (typed where it is used)."""

    def get(env: MatrixGame) -> FloatArray:
        return cast(FloatArray, getattr(env, attribute))

    return property(get, doc=doc)


class MatrixGame(ParallelEnv):
    """Cooperative n-player matrix game, possibly multi-task, repeated, or Markov.

    Observations (and :meth:`state`) are the one-hot task id, followed by the normalised
    time step ``t / episode_length`` when episodes last more than one move, so the
    finite-horizon problem is Markov in the observation.

    .. code-block:: python

        env = MatrixGame([[10, -20], [-20, 5]])
        obs, infos = env.reset(seed=0)
        obs, rewards, terms, truncs, infos = env.step({"player_0": 0, "player_1": 0})  # reward 10

    :param payoffs: one payoff tensor of shape ``(k_1, ..., k_n)`` (one axis per agent), or a
        list/tuple of ``M`` numpy arrays of that shape, one per task.
    :param episode_length: number of simultaneous moves per episode (>= 1).
    :param task_transitions: ``None`` (the task stays fixed during the episode), ``"uniform"``
        (after each move the next task is drawn uniformly), or a row-stochastic ``(M, M)``
        matrix of task-to-task probabilities.
    :param task_probs: initial task distribution of shape ``(M,)``; uniform by default.
    :param render_mode: ``None``, ``"ansi"`` (``render()`` returns text) or ``"human"`` (prints it).
    :param name: environment name, stored in ``metadata["name"]``.
    """

    metadata: dict[str, Any] = {
        "render_modes": ["human", "ansi"],
        "name": "matrix_game",
        "is_parallelizable": True,
    }

    payoffs: Final[FloatArray] = _array_view("_payoffs", "Read-only payoff tensors, shape ``(M, k_1, ..., k_n)``.")
    transition_matrix: Final[FloatArray] = _array_view(
        "_transitions", "Read-only ``(M, M)`` task transition matrix; the identity when tasks are fixed."
    )
    task_probs: Final[FloatArray] = _array_view("_task_probs", "Read-only initial task distribution, shape ``(M,)``.")

    def __init__(
        self,
        payoffs: npt.ArrayLike,
        episode_length: int = 1,
        task_transitions: str | npt.ArrayLike | None = None,
        task_probs: npt.ArrayLike | None = None,
        render_mode: str | None = None,
        name: str = "matrix_game",
    ) -> None:
        self._payoffs: FloatArray = as_payoffs(payoffs)
        self._payoffs.setflags(write=False)
        self.n_tasks: int = self._payoffs.shape[0]
        self.action_counts: tuple[int, ...] = tuple(int(k) for k in self._payoffs.shape[1:])
        self.n_agents: int = len(self.action_counts)

        if isinstance(episode_length, bool) or not isinstance(episode_length, numbers.Integral):
            raise TypeError(f"episode_length must be an integer >= 1, got {episode_length!r}.")
        if episode_length < 1:
            raise ValueError(f"episode_length must be >= 1 (moves per episode), got {episode_length}.")
        self.episode_length: int = int(episode_length)

        m = self.n_tasks
        self._random_transitions: bool = task_transitions is not None
        if task_transitions is None:
            transitions = np.eye(m)
        elif isinstance(task_transitions, str):
            if task_transitions != "uniform":
                raise ValueError(f"Unknown task_transitions={task_transitions!r}; use None, 'uniform' or (M, M).")
            transitions = np.full((m, m), 1.0 / m)
        else:
            transitions = as_distribution(task_transitions, (m, m), "task_transitions", _CONFIG_ATOL)
        self._transitions: FloatArray = transitions
        self._transitions.setflags(write=False)
        probs = np.full(m, 1.0 / m) if task_probs is None else task_probs
        self._task_probs: FloatArray = as_distribution(probs, (m,), "task_probs", _CONFIG_ATOL)
        self._task_probs.setflags(write=False)

        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is not supported; use None, 'ansi' or 'human'.")
        self.render_mode: str | None = render_mode
        if not isinstance(name, str) or not name:
            raise TypeError(f"name must be a non-empty string, got {name!r}.")
        self.metadata: dict[str, Any] = {**type(self).metadata, "name": name}

        self.possible_agents: list[str] = [f"player_{i}" for i in range(self.n_agents)]
        self.agents: list[str] = []
        obs_dim = m + (1 if self.episode_length > 1 else 0)
        # One space object per agent, returned as-is on every call: PettingZoo's API test
        # requires it, and seeding a space is only meaningful if callers share the object.
        self.observation_spaces: dict[str, spaces.Box] = {
            a: spaces.Box(0.0, 1.0, (obs_dim,), np.float32) for a in self.possible_agents
        }
        self.action_spaces: dict[str, spaces.Discrete] = {
            a: spaces.Discrete(k) for a, k in zip(self.possible_agents, self.action_counts, strict=True)
        }
        self.state_space: spaces.Box = spaces.Box(0.0, 1.0, (obs_dim,), np.float32)

        self._np_random: np.random.Generator = seeding.np_random(None)[0]
        self._task: int = 0
        self._t: int = 0
        self._has_reset: bool = False
        self._last: tuple[int, tuple[int, ...], float] | None = None  # (task, joint action, reward)

    @property
    def task(self) -> int:
        """The task to be played next (after the last move, the task transitioned to)."""
        return self._task

    def observation_space(self, agent: str) -> spaces.Box:
        """:return: the (shared, cached) observation space of ``agent``."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        """:return: the (shared, cached) ``Discrete(k_i)`` action space of ``agent``."""
        return self.action_spaces[agent]

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsDict, dict[str, dict[str, Any]]]:
        """Start an episode.

        :param seed: reseeds the environment's random generator when given.
        :param options: ``{"task": m}`` pins the first task instead of drawing it from
            ``task_probs``; other keys are ignored.
        :return: ``(observations, infos)`` with ``infos[agent] == {"task": m}``.
        """
        if seed is not None:
            self._np_random = seeding.np_random(seed)[0]
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(f"options must be a dict such as {{'task': 0}} or None, got {options!r}.")
        if options is not None and "task" in options:
            self._task = as_index(options["task"], self.n_tasks, "options['task']")
        else:
            self._task = int(self._np_random.choice(self.n_tasks, p=self._task_probs))
        self._t = 0
        self._last = None
        self._has_reset = True
        self.agents = self.possible_agents[:]
        infos = {a: {"task": self._task} for a in self.agents}
        return self.observation_for(self._task, 0), infos

    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[ObsDict, dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict[str, Any]]]:
        """Play one simultaneous move.

        :param actions: ``{agent: action}`` for every live agent.
        :return: ``(observations, rewards, terminations, truncations, infos)``; every agent gets
            the team reward, and ``infos[agent] == {"task": m}`` names the task just played.
        """
        if not self.agents:
            raise RuntimeError("The episode is over (or never started); call reset() before step().")
        joint = self._joint_action(actions, self.agents)
        played = self._task
        reward = float(self._payoffs[played][joint])
        self._t += 1
        self._last = (played, joint, reward)
        if self._random_transitions:
            self._task = int(self._np_random.choice(self.n_tasks, p=self._transitions[played]))
        # A finite-horizon game ends by termination, not truncation: nothing follows the last
        # move, so learners must not bootstrap from the final observation.
        done = self._t >= self.episode_length
        agents = self.agents
        observations = self.observation_for(self._task, self._t)
        rewards = dict.fromkeys(agents, reward)
        terminations = dict.fromkeys(agents, done)
        truncations = dict.fromkeys(agents, False)
        infos: dict[str, dict[str, Any]] = {a: {"task": played} for a in agents}
        if done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self) -> npt.NDArray[np.float32]:
        """:return: the global state, the same vector every agent observes."""
        if not self._has_reset:
            raise RuntimeError("state() needs a started episode; call reset() first.")
        return self._observation(self._task, self._t)

    def render(self) -> str | None:
        """Show the current task's payoffs and the last joint action.

        :return: the text in ``"ansi"`` mode, ``None`` otherwise (``"human"`` prints it).
        """
        if self.render_mode is None:
            gymnasium.logger.warn("render() needs a render_mode; create the env with render_mode='ansi' or 'human'.")
            return None
        text = self._render_text()
        if self.render_mode == "human":
            print(text)
            return None
        return text

    def close(self) -> None:
        """Nothing to release."""

    def observation_for(self, task: int, t: int = 0) -> ObsDict:
        """The observations every agent receives in ``task`` after ``t`` moves.

        :param task: task id in ``[0, M)``.
        :param t: moves played, in ``[0, episode_length]`` (``episode_length`` is terminal).
        :return: ``{agent: observation}`` with a fresh array per agent.
        """
        task = as_index(task, self.n_tasks, "task")
        t = as_index(t, self.episode_length + 1, "t")
        return {a: self._observation(task, t) for a in self.possible_agents}

    def optimal_task_values(self, gamma: float = 1.0) -> FloatArray:
        """Optimal expected (discounted) return from each start task, by backward induction.

        :param gamma: discount factor in ``[0, 1]`` applied per move.
        :return: array of shape ``(M,)``.
        """
        # Task transitions ignore the actions, so the Bellman max splits into the best
        # immediate payoff plus a continuation that no action can change.
        gamma = as_gamma(gamma)
        best = self._payoffs.reshape(self.n_tasks, -1).max(axis=1)
        return self._backward(np.broadcast_to(best, (self.episode_length, self.n_tasks)), gamma)

    def optimal_value(self, gamma: float = 1.0) -> float:
        """:param gamma: discount factor in ``[0, 1]``.
        :return: optimal expected return under the initial task distribution ``task_probs``.
        """
        return float(self._task_probs @ self.optimal_task_values(gamma))

    def score_deterministic(self, act_fn: ActFn, gamma: float = 1.0) -> FloatArray:
        """Exact expected return of a deterministic joint policy from each start task.

        The policy is queried once per (task, time step) through :meth:`observation_for`, so it
        must depend on the current observations only (no memory).

        :param act_fn: maps ``{agent: observation}`` to ``{agent: action}``.
        :param gamma: discount factor in ``[0, 1]``.
        :return: array of shape ``(M,)``.
        """

        def payoff(task: int, observations: ObsDict) -> float:
            return float(self._payoffs[task][self._joint_action(act_fn(observations), self.possible_agents)])

        return self._policy_values(payoff, gamma)

    def exact_score(self, act_fn: ActFn) -> float:
        """The score the paper plots: the summed exact return of ``act_fn`` from every start task."""
        return float(self.score_deterministic(act_fn).sum())

    def exact_optimum(self) -> float:
        """The best :meth:`exact_score`: the summed optimal value of every start task."""
        return float(self.optimal_task_values().sum())

    def score_stochastic(self, prob_fn: ProbFn, gamma: float = 1.0) -> FloatArray:
        """Exact expected return of a stochastic joint policy from each start task.

        :param prob_fn: maps ``{agent: observation}`` to joint action probabilities of shape
            ``(k_1, ..., k_n)`` (for independent agents, the outer product of their marginals).
        :param gamma: discount factor in ``[0, 1]``.
        :return: array of shape ``(M,)``.
        """

        def expected_payoff(task: int, observations: ObsDict) -> float:
            probs = np.asarray(prob_fn(observations), dtype=np.float64)
            if probs.shape != self.action_counts:
                raise ValueError(
                    f"prob_fn must return joint action probabilities of shape {self.action_counts}, "
                    f"got shape {probs.shape}."
                )
            # Check the flattened joint distribution: the tensor sums to 1 as a whole.
            flat = as_distribution(probs.reshape(-1), (probs.size,), "prob_fn output", _POLICY_ATOL)
            return float(flat @ self._payoffs[task].reshape(-1))

        return self._policy_values(expected_payoff, gamma)

    def optimal_joint_actions(self, task: int) -> list[tuple[int, ...]]:
        """:param task: task id in ``[0, M)``.
        :return: every joint action reaching the task's maximum payoff (optimal at any step).
        """
        table = self._payoffs[as_index(task, self.n_tasks, "task")]
        return [tuple(int(i) for i in idx) for idx in np.argwhere(np.isclose(table, table.max(), rtol=0.0))]

    def is_optimal_joint_action(
        self, task: int, joint_action: Mapping[str, Any] | tuple[int, ...] | list[int], t: int = 0
    ) -> bool:
        """Whether ``joint_action`` is optimal in ``task`` after ``t`` moves.

        :param task: task id in ``[0, M)``.
        :param joint_action: ``{agent: action}`` or a sequence of one action per agent.
        :param t: moves played, in ``[0, episode_length)``; optimality does not depend on it
            because the task transitions ignore the actions.
        :return: ``True`` if no other joint action has a higher expected return.
        """
        task = as_index(task, self.n_tasks, "task")
        as_index(t, self.episode_length, "t")
        if not isinstance(joint_action, Mapping):
            if len(joint_action) != self.n_agents:
                raise ValueError(f"joint_action needs {self.n_agents} actions, got {len(joint_action)}.")
            joint_action = dict(zip(self.possible_agents, joint_action, strict=True))
        joint = self._joint_action(joint_action, self.possible_agents)
        table = self._payoffs[task]
        return bool(np.isclose(table[joint], table.max(), rtol=0.0))

    def _observation(self, task: int, t: int) -> npt.NDArray[np.float32]:
        obs = np.zeros(self.state_space.shape, dtype=np.float32)
        obs[task] = 1.0
        if self.episode_length > 1:
            obs[-1] = t / self.episode_length
        return obs

    def _joint_action(self, actions: Mapping[str, Any], agents: list[str]) -> tuple[int, ...]:
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}.")
        missing = [a for a in agents if a not in actions]
        if missing:
            raise ValueError(f"No action for {missing}; every live agent must act, agents are {agents}.")
        extra = [a for a in actions if a not in agents]
        if extra:
            raise ValueError(f"Got actions for {extra}, which are not live agents; agents are {agents}.")
        return tuple(
            as_index(actions[a], k, f"action of {a}")
            for a, k in zip(self.possible_agents, self.action_counts, strict=True)
        )

    def _render_text(self) -> str:
        name = self.metadata["name"]
        if not self._has_reset:
            return f"{name}: not started; call reset()."
        lines = [f"{name}: task {self._task} of {self.n_tasks}, move {self._t} of {self.episode_length}"]
        table = self._payoffs[self._task]
        if self.n_agents == 2:
            lines.append("payoffs (rows: player_0, columns: player_1)")
            lines.append("      " + "".join(f"{j:>8d}" for j in range(table.shape[1])))
            lines += [f"{i:>6d}" + "".join(f"{v:>8.4g}" for v in row) for i, row in enumerate(table)]
        else:
            lines.append(f"payoff tensor of shape {table.shape}, maximum {table.max():g}")
        if self._last is not None:
            task, joint, reward = self._last
            lines.append(f"last joint action {joint} in task {task} -> reward {reward:g}")
        return "\n".join(lines)

    def _policy_values(self, payoff: Callable[[int, ObsDict], float], gamma: float) -> FloatArray:
        """A memoryless policy's exact values from each start task: ``payoff(task, observations)`` is its
        expected payoff in ``task`` (queried once per task and time step), then backward induction."""
        gamma = as_gamma(gamma)
        stage = np.empty((self.episode_length, self.n_tasks))
        for t in range(self.episode_length):
            for m in range(self.n_tasks):
                stage[t, m] = payoff(m, self.observation_for(m, t))
        return self._backward(stage, gamma)

    def _backward(self, stage_reward: npt.ArrayLike, gamma: float) -> FloatArray:
        """Values ``V_0`` from ``stage_reward[t, m]``, the expected reward of move ``t`` in task ``m``."""
        rewards = np.asarray(stage_reward, dtype=np.float64)
        values = np.zeros(self.n_tasks)
        for t in reversed(range(self.episode_length)):
            values = rewards[t] + gamma * (self._transitions @ values)
        return values
