"""Matrix-game heatmaps: the payoff matrix next to a learned joint policy (``seqmarl plot --matrix``).

One row per task, like Tables 5-7 of the paper.

.. code-block:: python

    from seqmarl.zoo.heatmaps import plot_matrix_game_policy
    plot_matrix_game_policy(JointPolicy.load("run/model.zip"), seqmarl.envs.make("matrix-climbing"), out="climbing.png")

matplotlib is an optional dependency (``pip install "seqmarl[plots]"``), imported by the
plotting functions only (see :mod:`seqmarl.zoo.plots`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from seqmarl.zoo.plots import FloatArray, new_figure, save_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from stable_baselines3.common.base_class import BaseAlgorithm

    from seqmarl.envs import MatrixGame
    from seqmarl.joint import JointPolicy
    from seqmarl.sequential.options import SequentialOptions

__all__ = ["matrix_game_joint_probabilities", "plot_matrix_game_policy", "plot_matrix_policy"]

_PROB_ATOL = 1e-5  # joint probabilities from float32 networks, multiplied across agents


def _heatmap(ax: Axes, table: FloatArray, fmt: str, cmap: str, vmin: float, vmax: float, bold: Any) -> Any:
    image = ax.imshow(table, cmap=cmap, vmin=vmin, vmax=vmax)
    colors = np.asarray(image.get_cmap()(image.norm(table)))
    for (i, j), value in np.ndenumerate(table):
        red, green, blue, _ = colors[i, j]
        # Dark text on light cells and vice versa (relative luminance of the cell colour).
        color = "black" if 0.299 * red + 0.587 * green + 0.114 * blue > 0.5 else "white"
        weight = "bold" if bold[i, j] else "normal"
        ax.text(j, i, format(value, fmt), ha="center", va="center", color=color, fontweight=weight, fontsize="small")
    ax.set_xticks(range(table.shape[1]))
    ax.set_yticks(range(table.shape[0]))
    return image


def plot_matrix_policy(
    payoff: npt.ArrayLike,
    joint_probs: npt.ArrayLike,
    out: str | Path,
    titles: Sequence[str] = ("payoff", "learned joint policy"),
    row_labels: Sequence[str] | None = None,
    agent_names: Sequence[str] = ("player_0", "player_1"),
    dpi: int = 120,
) -> Path:
    """The payoff matrix next to the joint-action probabilities, as in Tables 5-7 of the paper.

    Rows of the heatmaps are ``agent_names[0]``'s actions, columns ``agent_names[1]``'s. The
    optimal payoffs are in bold; the probability panel's title gives the policy's expected payoff
    ``sum(p * payoff)`` against the optimum. Several tasks are drawn one per figure row.

    .. code-block:: python

        probs = JointPolicy(model, env).joint_action_probabilities(observations)
        plot_matrix_policy(CLIMBING, probs, out="climbing.png")

    :param payoff: a 2-player payoff matrix ``(k_1, k_2)``, or one per task ``(M, k_1, k_2)``.
    :param joint_probs: joint-action probabilities of the same shape, summing to 1 per task.
    :param out: the image to write.
    :param titles: titles of the payoff and the probability panels.
    :param row_labels: one label per task, prefixed to the titles (default ``"task m"`` when M > 1).
    :param agent_names: the row and column players.
    :param dpi: resolution of raster images.
    :return: the path written.
    """
    payoffs = np.asarray(payoff, dtype=np.float64)
    probs = np.asarray(joint_probs, dtype=np.float64)
    if payoffs.shape != probs.shape:
        raise ValueError(f"payoff has shape {payoffs.shape} but joint_probs {probs.shape}; they must match.")
    if payoffs.ndim == 2:
        payoffs, probs = payoffs[None], probs[None]
    if payoffs.ndim != 3:
        raise ValueError(
            f"plot_matrix_policy() draws 2-player games, shape (k_1, k_2) or (M, k_1, k_2); got {payoffs.shape}. "
            "For more players, inspect matrix_game_joint_probabilities() directly."
        )
    n_tasks = payoffs.shape[0]
    if not np.all(np.isfinite(payoffs)):
        raise ValueError("payoff has non-finite entries.")
    sums = probs.reshape(n_tasks, -1).sum(axis=1)
    if not np.all(np.isfinite(probs)) or np.any(probs < 0) or not np.allclose(sums, 1.0, rtol=0.0, atol=_PROB_ATOL):
        raise ValueError(
            f"joint_probs must be non-negative and sum to 1 per task (sums: {np.round(sums, 6)}); normalise it."
        )
    if len(titles) != 2:
        raise ValueError(f"titles needs 2 strings (payoff panel, policy panel), got {len(titles)}.")
    labels = (
        list(row_labels) if row_labels is not None else [f"task {m}: " if n_tasks > 1 else "" for m in range(n_tasks)]
    )
    if len(labels) != n_tasks:
        raise ValueError(f"row_labels needs {n_tasks} labels (one per task), got {len(labels)}.")

    k_1, k_2 = payoffs.shape[1:]
    cell = 0.55
    figure = new_figure((2 * (k_2 * cell + 1.6), n_tasks * (k_1 * cell + 0.9)))
    axes = figure.subplots(n_tasks, 2, squeeze=False)
    for m in range(n_tasks):
        table, p = payoffs[m], probs[m]
        best = table.max()
        optimal = np.isclose(table, best, rtol=0.0)
        pay_ax, prob_ax = axes[m]
        image = _heatmap(pay_ax, table, ".4g", "viridis", float(table.min()), float(best), optimal)
        pay_ax.set_title(f"{labels[m]}{titles[0]}", fontsize="medium")
        figure.colorbar(image, ax=pay_ax, shrink=0.8)
        image = _heatmap(prob_ax, p, ".2f", "Blues", 0.0, 1.0, optimal)
        expected = float((p * table).sum())
        prob_ax.set_title(f"{labels[m]}{titles[1]}: E[r] = {expected:.4g} (opt {best:.4g})", fontsize="medium")
        figure.colorbar(image, ax=prob_ax, shrink=0.8)
        for ax in (pay_ax, prob_ax):
            ax.set_ylabel(f"{agent_names[0]} action")
            ax.set_xlabel(f"{agent_names[1]} action")
    return save_figure(figure, out, dpi)


def _as_tasks(task: int | Sequence[int] | None, n_tasks: int) -> list[int]:
    tasks = list(range(n_tasks)) if task is None else [task] if isinstance(task, int | np.integer) else list(task)
    for m in tasks:
        if isinstance(m, bool) or not isinstance(m, int | np.integer) or not 0 <= m < n_tasks:
            raise ValueError(f"task must be an integer in [0, {n_tasks}) or a list of them, got {m!r}.")
    return [int(m) for m in tasks]


def matrix_game_joint_probabilities(
    model: BaseAlgorithm | JointPolicy,
    game: MatrixGame,
    task: int | Sequence[int] | None = None,
    t: int = 0,
    options: SequentialOptions | Mapping[str, Any] | None = None,
) -> FloatArray:
    """Exact joint-action distribution of a sequentially trained model in each task of a matrix game.

    :param model: the model (trained on ``SequentialEnv(game)``) or a :class:`~seqmarl.JointPolicy` of it.
    :param game: the matrix game.
    :param task: one task, a list of tasks, or ``None`` for every task.
    :param t: the move (time step) at which the policy is queried, for repeated games.
    :param options: the :class:`~seqmarl.SequentialOptions` the model was trained with, when
        ``model`` is not already a ``JointPolicy``.
    :return: array of shape ``(len(tasks), k_1, ..., k_n)``, each task's slice summing to 1; axis
        ``i + 1`` is ``possible_agents[i]``, a team's others included (uniform for
        ``others="random"``, their scripted action otherwise).
    """
    from seqmarl.joint import JointPolicy

    if isinstance(model, JointPolicy):
        if options is not None:
            raise ValueError("A JointPolicy knows its options: do not pass them as well.")
        policy = model
    else:
        policy = JointPolicy(model, game, options)
    rows = []
    for m in _as_tasks(task, game.n_tasks):
        observations = game.observation_for(m, t)
        infos = {agent: {"task": m} for agent in game.possible_agents}
        # A matrix game's state is the observation every agent receives.
        state = next(iter(observations.values())) if policy.encoder.includes_state else None
        probs = policy.joint_action_probabilities(observations, infos=infos, state=state)
        rows.append(_with_the_others(probs, policy, game, observations, infos))
    return np.stack(rows)


def _with_the_others(
    probs: FloatArray, policy: JointPolicy, game: MatrixGame, observations: Any, infos: Any
) -> FloatArray:
    """The learners' joint distribution extended to every player of the game.

    The others act at the real step, independently of the learners' round: uniformly for
    ``others="random"``, by the callable's action otherwise. Axes follow ``possible_agents``.
    """
    options = policy.options
    if options.learners is None:
        return probs
    learners = [a for a in game.possible_agents if a in set(options.learners)]
    others = [a for a in game.possible_agents if a not in set(learners)]
    if isinstance(options.others, str):  # "random"
        marginals = {a: np.full(int(game.action_space(a).n), 1.0 / int(game.action_space(a).n)) for a in others}
    else:
        actions = options.others({a: observations[a] for a in others}, {a: infos[a] for a in others})
        marginals = {a: np.eye(int(game.action_space(a).n))[int(actions[a])] for a in others}
    joint = probs
    for a in others:
        joint = np.multiply.outer(joint, marginals[a])
    axes = learners + others  # the order of joint's axes; put them back in possible_agents order
    return np.transpose(joint, [axes.index(a) for a in game.possible_agents])


def plot_matrix_game_policy(
    model: BaseAlgorithm | JointPolicy,
    game: MatrixGame,
    out: str | Path,
    task: int | Sequence[int] | None = None,
    t: int = 0,
    titles: Sequence[str] = ("payoff", "learned joint policy"),
    dpi: int = 120,
    options: SequentialOptions | Mapping[str, Any] | None = None,
) -> Path:
    """Payoff and learned joint policy of a 2-player matrix game, one figure row per task.

    Games with more than two players are refused: their joint distribution is a tensor with no
    faithful heatmap; :func:`matrix_game_joint_probabilities` returns it for inspection.

    .. code-block:: python

        game = seqmarl.envs.make("matrix-multitask")
        plot_matrix_game_policy(model, game, out="multitask.png")  # 10 rows

    :param model: the model (trained on ``SequentialEnv(game)``) or a ``JointPolicy`` of it.
    :param game: the matrix game.
    :param out: the image to write.
    :param task: one task, a list of tasks, or ``None`` for every task.
    :param t: the move at which the policy is queried, for repeated games.
    :param titles: titles of the payoff and the probability panels.
    :param dpi: resolution of raster images.
    :param options: the options the model was trained with (when ``model`` is not a ``JointPolicy``).
    :return: the path written.
    """
    if game.n_agents != 2:
        raise ValueError(
            f"plot_matrix_game_policy() draws 2-player games; {game.metadata['name']!r} has {game.n_agents} players. "
            "Use matrix_game_joint_probabilities() to get its joint distribution."
        )
    tasks = _as_tasks(task, game.n_tasks)
    probs = matrix_game_joint_probabilities(model, game, tasks, t, options)
    labels = [f"task {m}: " for m in tasks] if game.n_tasks > 1 else None
    return plot_matrix_policy(
        game.payoffs[tasks], probs, out, titles=titles, row_labels=labels, agent_names=game.possible_agents, dpi=dpi
    )
