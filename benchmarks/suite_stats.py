"""The suite's statistics, the way the field reports them: rliable's interval estimates.

Per task and method, over seeds: the mean and the interquartile mean (IQM) with 95 %
stratified-bootstrap confidence intervals; between two methods, the probability of improvement
``P(X > Y)`` (the chance that a run of ``X`` scores above a run of ``Y``, ties counting half) with
its 95 % bootstrap CI. The verdict :data:`VERDICT_RULE` reads that CI. Over tasks, scores
normalised random -> best are aggregated (IQM, mean, median, optimality gap) with stratified
bootstrap CIs and drawn as rliable's interval plot and performance profiles.

Agarwal et al., "Deep RL at the Edge of the Statistical Precipice" (NeurIPS 2021), and its
``rliable`` library, which this module calls (it does not re-implement the estimators).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

#: bootstrap samples of every interval (fixed seed below: a report is reproducible); rliable calls
#: the estimator once per sample, so 2,000 keep a report of ~50 (task, method) pairs to a minute
REPS = 2_000
CONFIDENCE = 0.95
VERDICT_RULE = (
    "Verdict: better when the 95 % bootstrap CI of the probability of improvement P(T-PPO > baseline) "
    "lies above 0.5, worse when it lies below 0.5, tie when it contains 0.5 (rliable, 2,000 bootstrap "
    "samples over seeds; P counts ties as one half)."
)


def _rliable() -> tuple[Any, Any]:
    # imported on use: the suite's training runs do not need it
    from rliable import library, metrics

    return library, metrics


@contextmanager
def _quiet() -> Iterator[None]:
    """rliable hands arch a legacy RandomState (reproducible), which arch warns about on every call."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=FutureWarning, module="arch")
        yield


def _state(seed: int = 0) -> np.random.RandomState:
    return np.random.RandomState(seed)  # rliable takes a legacy RandomState


def seed_estimates(per_seed: Sequence[float]) -> dict[str, Any]:
    """Mean and IQM over seeds, each with its 95 % bootstrap CI (one task: stratified = over seeds).

    :param per_seed: one final score per seed.
    :return: ``{"mean": m, "mean_ci": [lo, hi], "iqm": q, "iqm_ci": [lo, hi]}`` (CIs ``None`` for one seed).
    """
    scores = np.asarray(per_seed, dtype=np.float64).reshape(-1, 1)
    library, metrics = _rliable()
    mean, iqm = float(metrics.aggregate_mean(scores)), float(metrics.aggregate_iqm(scores))
    if len(scores) < 2:
        return {"mean": mean, "mean_ci": None, "iqm": iqm, "iqm_ci": None}
    with _quiet():
        _, intervals = library.get_interval_estimates(
            {"m": scores},
            lambda s: np.array([metrics.aggregate_mean(s), metrics.aggregate_iqm(s)]),
            reps=REPS,
            confidence_interval_size=CONFIDENCE,
            random_state=_state(),
        )
    ci = intervals["m"]
    return {"mean": mean, "mean_ci": [float(ci[0, 0]), float(ci[1, 0])], "iqm": iqm,
            "iqm_ci": [float(ci[0, 1]), float(ci[1, 1])]}  # fmt: skip


def probability_of_improvement(x: Sequence[float], y: Sequence[float]) -> dict[str, Any]:
    """``P(X > Y)`` of two methods' per-seed scores on one task, with its 95 % bootstrap CI and verdict.

    :return: ``{"p": p, "ci": [lo, hi], "verdict": "better" | "tie" | "worse", "seeds": [len(x), len(y)]}``.
    """
    library, metrics = _rliable()
    a = np.asarray(x, dtype=np.float64).reshape(-1, 1)
    b = np.asarray(y, dtype=np.float64).reshape(-1, 1)
    with _quiet():
        points, intervals = library.get_interval_estimates(
            {"x,y": [a, b]}, metrics.probability_of_improvement, reps=REPS, confidence_interval_size=CONFIDENCE,
            random_state=_state(),
        )  # fmt: skip
    low, high = (float(v) for v in np.ravel(intervals["x,y"]))
    return {"p": float(points["x,y"]), "ci": [low, high], "verdict": verdict(low, high), "seeds": [len(a), len(b)]}


def verdict(low: float, high: float) -> str:
    """:data:`VERDICT_RULE` on the CI ``[low, high]`` of a probability of improvement."""
    if low > 0.5:
        return "better"
    if high < 0.5:
        return "worse"
    return "tie"


def normalised(scores: Sequence[float], random: float, best: float) -> np.ndarray:
    """Scores on the scale random -> best (0 = uniform random actions, 1 = the best method's mean)."""
    span = best - random
    if span <= 0:
        raise ValueError(f"No method is above random (random {random}, best {best}): nothing to normalise to.")
    return (np.asarray(scores, dtype=np.float64) - random) / span


def aggregate(matrices: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """IQM, mean, median and optimality gap over tasks, with stratified-bootstrap 95 % CIs.

    :param matrices: per method, normalised scores of shape ``(seeds, tasks)`` (the same tasks and
        seeds for every method).
    """
    library, metrics = _rliable()

    def four(s: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(s), metrics.aggregate_mean(s), metrics.aggregate_median(s),
                         metrics.aggregate_optimality_gap(s)])  # fmt: skip

    with _quiet():
        points, intervals = library.get_interval_estimates(
            dict(matrices), four, reps=REPS, confidence_interval_size=CONFIDENCE, random_state=_state()
        )
    names = ("iqm", "mean", "median", "optimality_gap")
    return {method: {name: {"point": float(points[method][k]),
                            "ci": [float(intervals[method][0, k]), float(intervals[method][1, k])]}
                     for k, name in enumerate(names)}
            for method in matrices}  # fmt: skip


def plot_aggregate(matrices: Mapping[str, np.ndarray], labels: Mapping[str, str], out: Path, title: str) -> Path:
    """rliable's interval plot of :func:`aggregate` and its performance profiles, side by side in one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    library, metrics = _rliable()
    named = {labels[m]: v for m, v in matrices.items()}

    def four(s: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(s), metrics.aggregate_mean(s), metrics.aggregate_median(s),
                         metrics.aggregate_optimality_gap(s)])  # fmt: skip

    with _quiet():
        points, intervals = library.get_interval_estimates(
            named, four, reps=REPS, confidence_interval_size=CONFIDENCE, random_state=_state()
        )
    figure, _ = plot_utils.plot_interval_estimates(
        points, intervals, metric_names=["IQM", "Mean", "Median", "Optimality gap"], algorithms=list(named),
        xlabel="Normalised score (random 0, best method 1)",
    )  # fmt: skip
    figure.suptitle(title, y=1.08)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, bbox_inches="tight", dpi=120)
    plt.close(figure)
    taus = np.linspace(-0.25, 1.25, 61)
    with _quiet():
        profiles, profile_cis = library.create_performance_profile(named, taus, reps=min(REPS, 2_000))
    fig, ax = plt.subplots(figsize=(6, 4))
    plot_utils.plot_performance_profiles(profiles, taus, performance_profile_cis=profile_cis, ax=ax,
                                         xlabel=r"Normalised score ($\tau$)")  # fmt: skip
    ax.legend(list(named), loc="lower left", fontsize=8)
    ax.set_title(title, fontsize=9)
    profile_out = out.with_name(out.stem + "_profiles.png")
    fig.savefig(profile_out, bbox_inches="tight", dpi=120)
    plt.close(fig)
    return out
