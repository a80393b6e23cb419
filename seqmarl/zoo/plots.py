"""Learning curves of the runs in a log folder (``seqmarl plot``).

Read from the log folder that ``seqmarl train`` writes
(``<log_folder>/<algo>/<env>_<N>/evaluations.npz``): the team return (or the exact greedy
``matrix_score``) against real env steps, mean ± std over the runs of each algorithm. The
matrix-game heatmaps are :mod:`seqmarl.zoo.heatmaps`.

.. code-block:: python

    from seqmarl.zoo.plots import plot_learning_curves
    plot_learning_curves("logs", out="curves.png", env="matrix-climbing")

matplotlib is an optional dependency (``pip install "seqmarl[plots]"``); it is imported by the
plotting functions only, and figures are drawn on a private Agg canvas, so neither importing
this module nor plotting touches pyplot's global state or the session's backend.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np
import numpy.typing as npt

from seqmarl.zoo.callbacks import EVALUATIONS_FILE
from seqmarl.zoo.run_folder import safe_env_name

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["Curve", "RunLog", "find_runs", "learning_curves", "plot_learning_curves"]

XKey = Literal["real_steps", "timesteps"]
YKey = Literal["results", "matrix_scores"]
FloatArray = npt.NDArray[np.float64]

_X_LABELS = {"real_steps": "real env steps", "timesteps": "SB3 timesteps (sub-steps)"}
_Y_LABELS = {"results": "team return", "matrix_scores": "exact greedy score (matrix_score)"}


@dataclass
class RunLog:
    """The evaluations of one training run, ``<log_folder>/<algo>/<env>_<N>/``.

    :param algo: the algorithm folder name (``"ppo"``, ``"dqn"``...).
    :param env: the env id: ``summary.json``'s ``"env"`` when present, else the folder stem.
    :param env_folder: the env folder stem (``"mpe2-simple_spread_v3"`` for ``..._3``).
    :param run_id: ``N`` of the folder name (``0`` if the folder has no numeric suffix).
    :param path: the run folder.
    :param timesteps: SB3 timesteps (sub-steps) of each evaluation, shape ``(E,)``.
    :param results: team returns, shape ``(E, n_eval_episodes)``.
    :param real_steps: real env steps of each evaluation, shape ``(E,)``; ``None`` if not logged.
    :param ep_lengths: episode lengths, shape ``(E, n_eval_episodes)``; ``None`` if not logged.
    :param matrix_scores: exact greedy scores of matrix games, shape ``(E,)``; ``None`` if not logged.
    :param summary: the content of ``summary.json`` (empty if absent).
    """

    algo: str
    env: str
    env_folder: str
    run_id: int
    path: Path
    timesteps: FloatArray
    results: FloatArray
    real_steps: FloatArray | None = None
    ep_lengths: FloatArray | None = None
    matrix_scores: FloatArray | None = None
    summary: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def load(cls, run_dir: str | Path, algo: str | None = None) -> RunLog:
        """Read a run folder.

        :param run_dir: the folder holding ``evaluations.npz`` (and optionally ``summary.json``).
        :param algo: the algorithm name (default: the parent folder's name).
        :return: the run.
        """
        path = Path(run_dir)
        stem, _, suffix = path.name.rpartition("_")
        if not (stem and suffix.isdigit()):
            stem, suffix = path.name, "0"
        summary: dict[str, Any] = {}
        summary_file = path / "summary.json"
        if summary_file.is_file():
            loaded = json.loads(summary_file.read_text())
            summary = loaded if isinstance(loaded, dict) else {}
        with np.load(path / EVALUATIONS_FILE) as data:
            missing = [k for k in ("timesteps", "results") if k not in data.files]
            if missing:
                raise ValueError(
                    f"{path / EVALUATIONS_FILE} has no {missing} array(s) (it has {data.files}); "
                    "it must be written by an EvalCallback (timesteps, results, ...)."
                )

            def optional(key: str) -> FloatArray | None:
                return np.asarray(data[key], dtype=np.float64) if key in data.files else None

            return cls(
                algo=algo if algo is not None else path.parent.name,
                env=str(summary.get("env", stem)),
                env_folder=stem,
                run_id=int(suffix),
                path=path,
                timesteps=np.asarray(data["timesteps"], dtype=np.float64),
                results=np.asarray(data["results"], dtype=np.float64),
                real_steps=optional("real_steps"),
                ep_lengths=optional("ep_lengths"),
                matrix_scores=optional("matrix_scores"),
                summary=summary,
            )

    @property
    def name(self) -> str:
        """``<algo>/<env>_<N>``, the run's place in the log folder."""
        return f"{self.algo}/{self.path.name}"

    def curve(self, x: XKey = "real_steps", y: YKey = "results") -> tuple[FloatArray, FloatArray]:
        """The run's learning curve.

        :param x: ``"real_steps"`` (real env steps) or ``"timesteps"`` (SB3 sub-steps).
        :param y: ``"results"`` (mean team return of each evaluation, over its episodes) or
            ``"matrix_scores"`` (the exact greedy score).
        :return: ``(x, y)``, both of shape ``(E,)``.
        """
        if x not in _X_LABELS:
            raise ValueError(f"x must be one of {sorted(_X_LABELS)}, got {x!r}.")
        if y not in _Y_LABELS:
            raise ValueError(f"y must be one of {sorted(_Y_LABELS)}, got {y!r}.")
        xs = self.real_steps if x == "real_steps" else self.timesteps
        if xs is None:
            raise ValueError(f"{self.path / EVALUATIONS_FILE} has no 'real_steps' array; plot with x='timesteps'.")
        if y == "matrix_scores":
            if self.matrix_scores is None:
                raise ValueError(
                    f"{self.path / EVALUATIONS_FILE} has no 'matrix_scores' array (only matrix games log it); "
                    "plot y='results'."
                )
            ys = self.matrix_scores
        else:
            ys = self.results.mean(axis=tuple(range(1, self.results.ndim))) if self.results.ndim > 1 else self.results
        if xs.shape != ys.shape:
            raise ValueError(
                f"{self.path / EVALUATIONS_FILE}: {x} has shape {xs.shape} but {y} gives {ys.shape} evaluations."
            )
        if np.any(np.diff(xs) < 0):
            raise ValueError(f"{self.path / EVALUATIONS_FILE}: {x} is not non-decreasing; the log is corrupt.")
        return xs, ys


class Curve(NamedTuple):
    """Aggregated learning curve of one ``(algo, env)``; unpacks as ``x, mean, std, n_runs``."""

    x: FloatArray
    mean: FloatArray
    std: FloatArray
    n_runs: int


def _as_names(names: str | Sequence[str] | None) -> list[str] | None:
    if names is None:
        return None
    return [names] if isinstance(names, str) else list(names)


def find_runs(
    log_folder: str | Path, algos: str | Sequence[str] | None = None, env: str | Sequence[str] | None = None
) -> list[RunLog]:
    """Every run with an ``evaluations.npz`` under ``<log_folder>/<algo>/<env>_<N>/``.

    Run folders without ``evaluations.npz`` (training still starting, evaluation disabled) are
    skipped.

    :param log_folder: the folder given to ``seqmarl train -f``.
    :param algos: keep only these algorithm folders (``"ppo"`` or ``["ppo", "dqn"]``); ``None``: all.
    :param env: keep only these envs, by id (``"mpe2/simple_spread_v3"``) or folder stem
        (``"mpe2-simple_spread_v3"``); ``None``: all.
    :return: the runs, sorted by env, algo and run number.
    """
    root = Path(log_folder)
    if not root.is_dir():
        raise ValueError(f"Log folder {str(root)!r} does not exist; pass the folder given to 'seqmarl train -f'.")
    algo_names, env_names = _as_names(algos), _as_names(env)
    env_stems = None if env_names is None else {safe_env_name(e) for e in env_names}
    runs = []
    for algo_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        if algo_names is not None and algo_dir.name not in algo_names:
            continue
        for run_dir in sorted(p for p in algo_dir.iterdir() if p.is_dir()):
            if not (run_dir / EVALUATIONS_FILE).is_file():
                continue
            run = RunLog.load(run_dir, algo=algo_dir.name)
            if env_stems is not None and not {run.env_folder, safe_env_name(run.env)} & env_stems:
                continue
            runs.append(run)
    if not runs:
        filters = ", ".join(f"{k}={v}" for k, v in (("algos", algo_names), ("env", env_names)) if v is not None)
        raise ValueError(
            f"No runs with {EVALUATIONS_FILE} found in {str(root)!r}"
            + (f" matching {filters}" if filters else "")
            + f"; expected <log_folder>/<algo>/<env>_<N>/{EVALUATIONS_FILE}, as 'seqmarl train -f {root}' writes "
            "(with evaluation enabled)."
        )
    return sorted(runs, key=lambda r: (r.env, r.algo, r.run_id))


def learning_curves(
    runs: Sequence[RunLog], x: XKey = "real_steps", y: YKey = "results"
) -> dict[tuple[str, str], Curve]:
    """Mean ± std over runs of each ``(algo, env)``.

    Each run contributes one value per evaluation: the mean of its evaluation episodes
    (``y="results"``) or its exact score (``y="matrix_scores"``). The mean and the (population,
    ``ddof=0``) std are taken over runs at each point of a common grid: the union of the runs'
    evaluation points inside the range that **every** run covers, from the latest first
    evaluation to the earliest last one. Runs are linearly interpolated onto it, never
    extrapolated; runs with identical grids are averaged point by point, without interpolation.

    :param runs: from :func:`find_runs`.
    :param x: ``"real_steps"`` (real env steps) or ``"timesteps"`` (SB3 sub-steps).
    :param y: ``"results"`` or ``"matrix_scores"``; with ``"matrix_scores"`` runs that did not log
        it (non-matrix envs) are left out.
    :return: ``{(algo, env): Curve(x, mean, std, n_runs)}``, sorted by env then algo.
    """
    groups: dict[tuple[str, str], list[tuple[FloatArray, FloatArray]]] = {}
    for run in runs:
        if run.timesteps.size == 0 or (y == "matrix_scores" and run.matrix_scores is None):
            continue
        groups.setdefault((run.algo, run.env), []).append(run.curve(x, y))
    if not groups:
        raise ValueError(
            f"None of the {len(runs)} run(s) has evaluations with {y!r}"
            + ("; only matrix games log matrix_scores, plot y='results'." if y == "matrix_scores" else ".")
        )
    curves = {}
    for key in sorted(groups, key=lambda k: (k[1], k[0])):
        members = groups[key]
        lo = max(float(xs[0]) for xs, _ in members)
        hi = min(float(xs[-1]) for xs, _ in members)
        if hi < lo:
            raise ValueError(
                f"The runs of algo {key[0]!r} on {key[1]!r} share no {x} range "
                f"(latest first evaluation {lo:g} > earliest last one {hi:g}); filter the runs."
            )
        grid = np.unique(np.concatenate([xs[(xs >= lo) & (xs <= hi)] for xs, _ in members]))
        values = np.stack([np.interp(grid, xs, ys) for xs, ys in members])
        curves[key] = Curve(grid, values.mean(axis=0), values.std(axis=0), len(members))
    return curves


def import_matplotlib() -> Any:
    try:
        import matplotlib  # noqa: F401
    except ImportError as exc:
        raise ImportError('Plots need matplotlib: pip install matplotlib (or pip install "seqmarl[plots]").') from exc


def new_figure(figsize: tuple[float, float]) -> Figure:
    """A figure on its own Agg canvas: no pyplot, no global backend switch, nothing to close."""
    import_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def save_figure(figure: Figure, out: str | Path, dpi: int) -> Path:
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=dpi)
    return path


def plot_learning_curves(
    log_folder: str | Path,
    out: str | Path | None = None,
    algos: str | Sequence[str] | None = None,
    env: str | Sequence[str] | None = None,
    x: XKey = "real_steps",
    y: YKey = "results",
    title: str | None = None,
    dpi: int = 120,
) -> Path:
    """Learning curves of the runs in a log folder: one subplot per env, one line per algo.

    Lines are the mean over runs (see :func:`learning_curves`), shaded ± one std.

    .. code-block:: python

        plot_learning_curves("logs", out="curves.png", algos=["ppo", "dqn"], env="matrix-climbing")

    :param log_folder: the folder given to ``seqmarl train -f``.
    :param out: the image to write (its suffix picks the format); default
        ``<log_folder>/learning_curves.png``.
    :param algos: algorithms to show (default: all).
    :param env: envs to show, by id or folder stem (default: all).
    :param x: ``"real_steps"`` or ``"timesteps"``.
    :param y: ``"results"`` (team return) or ``"matrix_scores"`` (exact greedy score).
    :param title: figure title.
    :param dpi: resolution of raster images.
    :return: the path written.
    """
    curves = learning_curves(find_runs(log_folder, algos=algos, env=env), x=x, y=y)
    envs = list(dict.fromkeys(env_id for _, env_id in curves))
    n_cols = min(len(envs), 3)
    n_rows = -(-len(envs) // n_cols)
    figure = new_figure((5.0 * n_cols, 3.6 * n_rows))
    axes = figure.subplots(n_rows, n_cols, squeeze=False).reshape(-1)
    for ax, env_id in zip(axes, envs, strict=False):
        for (algo, curve_env), curve in curves.items():
            if curve_env != env_id:
                continue
            (line,) = ax.plot(curve.x, curve.mean, label=f"{algo} ({curve.n_runs} run{'s' * (curve.n_runs != 1)})")
            ax.fill_between(curve.x, curve.mean - curve.std, curve.mean + curve.std, color=line.get_color(), alpha=0.2)
        ax.set_title(env_id)
        ax.set_xlabel(_X_LABELS[x])
        ax.set_ylabel(_Y_LABELS[y])
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    for ax in axes[len(envs) :]:
        ax.set_visible(False)
    if title:
        figure.suptitle(title)
    return save_figure(figure, Path(log_folder) / "learning_curves.png" if out is None else out, dpi)
