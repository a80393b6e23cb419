"""The suite's statistics, the way the field reports them: rliable's interval estimates.

Per task and method, over seeds: the mean and the interquartile mean (IQM) with 95 %
stratified-bootstrap confidence intervals; between two methods, the probability of improvement
``P(X > Y)`` (the chance that a run of ``X`` scores above a run of ``Y``, ties counting half) with
its 95 % bootstrap CI, and the exact Mann-Whitney U test of the same statistic, whose p-value
decides the verdict (:data:`VERDICT_RULE`): a percentile bootstrap over 3 to 5 seeds is too
narrow to decide alone (3 runs that all beat 3 others give the interval [1, 1]). Over tasks, scores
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

#: bootstrap samples of every interval (seeded, :func:`_quiet`: a report is reproducible); rliable calls
#: the estimator once per sample, so 2,000 keep a report of ~50 (task, method) pairs to a minute
REPS = 2_000
CONFIDENCE = 0.95
#: the level of the verdict's test
ALPHA = 0.05
VERDICT_RULE = (
    "Verdict: better (worse) when T-PPO's probability of improvement over the baseline, P(T-PPO > "
    "baseline), is above (below) 0.5 and an exact two-sided Mann-Whitney U test of the per-seed scores "
    "rejects 'no difference' at alpha = 0.05; tie otherwise. P is the Mann-Whitney statistic U / (n m) "
    "(ties count one half), shown with its 95 % bootstrap CI (rliable, 2,000 samples). With 3 seeds a "
    "side no result can reach alpha = 0.05 (the smallest p is 0.1): a verdict needs 4 or more."
)


def _rliable() -> tuple[Any, Any]:
    # imported on use: the suite's training runs do not need it
    from rliable import library, metrics

    return library, metrics


@contextmanager
def _quiet(seed: int = 0) -> Iterator[None]:
    """One rliable call, reproducible and quiet.

    rliable's stratified bootstraps draw their resamples from NumPy's global generator, whatever
    ``random_state`` says (``np.random.choice`` in ``StratifiedBootstrap.update_indices``): it is
    seeded for the call and restored after, so that an interval depends on its scores alone, not on
    what ran before it. rliable hands arch a legacy RandomState, which arch warns about on every call.
    """
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=FutureWarning, module="arch")
            yield
    finally:
        np.random.set_state(state)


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
    return {
        "mean": mean,
        "mean_ci": [float(ci[0, 0]), float(ci[1, 0])],
        "iqm": iqm,
        "iqm_ci": [float(ci[0, 1]), float(ci[1, 1])],
    }


def probability_of_improvement(x: Sequence[float], y: Sequence[float]) -> dict[str, Any]:
    """``P(X > Y)`` of two methods' per-seed scores on one task, its 95 % bootstrap CI, the test and the verdict.

    :return: ``{"p": P, "ci": [lo, hi], "p_value": the exact two-sided Mann-Whitney p, "verdict":
        "better" | "tie" | "worse", "seeds": [len(x), len(y)]}``.
    """
    from scipy import stats

    library, metrics = _rliable()
    a = np.asarray(x, dtype=np.float64).reshape(-1, 1)
    b = np.asarray(y, dtype=np.float64).reshape(-1, 1)
    with _quiet():
        points, intervals = library.get_interval_estimates(
            {"x,y": [a, b]},
            metrics.probability_of_improvement,
            reps=REPS,
            confidence_interval_size=CONFIDENCE,
            random_state=_state(),
        )
    low, high = (float(v) for v in np.ravel(intervals["x,y"]))
    p = float(points["x,y"])
    if len(a) < 2 or len(b) < 2 or (np.ptp(np.concatenate([a, b])) == 0):
        p_value = 1.0  # one seed a side, or every score equal: nothing to test
    else:  # exact: every split of the pooled scores (252 for 5 + 5), ties included
        exact = stats.PermutationMethod(n_resamples=100_000, random_state=0)
        p_value = float(stats.mannwhitneyu(a.ravel(), b.ravel(), alternative="two-sided", method=exact).pvalue)
    return {"p": p, "ci": [low, high], "p_value": p_value, "verdict": verdict(p, p_value), "seeds": [len(a), len(b)]}


def verdict(p: float, p_value: float) -> str:
    """:data:`VERDICT_RULE`: the direction of ``p`` (the probability of improvement), where the test rejects."""
    if p_value >= ALPHA or p == 0.5:
        return "tie"
    return "better" if p > 0.5 else "worse"


def normalised(scores: Sequence[float], random: float, best: float) -> np.ndarray:
    """Scores on the scale random -> best (0 = uniform random actions, 1 = the best method's mean)."""
    span = best - random
    if span <= 0:
        raise ValueError(f"No method is above random (random {random}, best {best}): nothing to normalise to.")
    return (np.asarray(scores, dtype=np.float64) - random) / span


def _four_metrics(scores: np.ndarray) -> np.ndarray:
    """IQM, mean, median and optimality gap of a ``(seeds, tasks)`` score matrix (rliable's)."""
    _, metrics = _rliable()
    return np.array(
        [
            metrics.aggregate_iqm(scores),
            metrics.aggregate_mean(scores),
            metrics.aggregate_median(scores),
            metrics.aggregate_optimality_gap(scores),
        ]
    )


def normalised_matrices(
    table: Mapping[str, Any], tasks: Sequence[str], methods: Sequence[str]
) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Per method, its ``(seeds, tasks)`` matrix of scores normalised random 0 -> best method's mean 1.

    Each method keeps every seed it has on all of ``tasks`` (its first ``k``): rliable's stratified
    bootstrap resamples each method's runs on their own, so a method with fewer seeds must not cut
    the others' (a global minimum would drop most of the 5-seed methods' runs for one 2-seed one).

    :param table: per task, ``{"random": float, "methods": {method: {"mean", "per_seed"}}}``
    :param tasks: the tasks to aggregate over (each with a random baseline and every method)
    :param methods: the methods to aggregate; the best of their means sets each task's 1
    :return: the matrices and, per method, the seeds they hold
    """
    seeds = {m: min(len(table[t]["methods"][m]["per_seed"]) for t in tasks) for m in methods}
    matrices = {}
    for method in methods:
        columns = []
        for name in tasks:
            entry = table[name]
            best = max(entry["methods"][m]["mean"] for m in methods)
            columns.append(normalised(entry["methods"][method]["per_seed"][: seeds[method]], entry["random"], best))
        matrices[method] = np.stack(columns, axis=1)
    return matrices, seeds


def counted(number: int, noun: str) -> str:
    """``"1 task"``, ``"3 tasks"``: a count with its noun in the right number (reports, figure titles)."""
    return f"{number} {noun}{'' if number == 1 else 's'}"


def seeds_text(seeds: Mapping[str, int], labels: Mapping[str, str]) -> str:
    """``"3 seeds each"`` where every method has as many, else ``"seeds: T-PPO 5, shared 3"``."""
    counts = set(seeds.values())
    if len(counts) == 1:
        return f"{counted(counts.pop(), 'seed')} each"
    return "seeds: " + ", ".join(f"{labels.get(m, m)} {k}" for m, k in seeds.items())


def aggregate(matrices: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """IQM, mean, median and optimality gap over tasks, with stratified-bootstrap 95 % CIs.

    :param matrices: per method, normalised scores of shape ``(seeds, tasks)``: the same tasks for
        every method, each method's own seeds (rliable bootstraps each method's runs separately).
    """
    library, _ = _rliable()

    with _quiet():
        points, intervals = library.get_interval_estimates(
            dict(matrices), _four_metrics, reps=REPS, confidence_interval_size=CONFIDENCE, random_state=_state()
        )
    names = ("iqm", "mean", "median", "optimality_gap")
    return {
        method: {
            name: {
                "point": float(points[method][k]),
                "ci": [float(intervals[method][0, k]), float(intervals[method][1, k])],
            }
            for k, name in enumerate(names)
        }
        for method in matrices
    }


def plot_aggregate(matrices: Mapping[str, np.ndarray], labels: Mapping[str, str], out: Path, title: str) -> Path:
    """rliable's interval plot of :func:`aggregate` and its performance profiles, side by side in one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    library, _ = _rliable()
    named = {labels[m]: v for m, v in matrices.items()}

    with _quiet():
        points, intervals = library.get_interval_estimates(
            named, _four_metrics, reps=REPS, confidence_interval_size=CONFIDENCE, random_state=_state()
        )
    figure, _ = plot_utils.plot_interval_estimates(
        points,
        intervals,
        metric_names=["IQM", "Mean", "Median", "Optimality gap"],
        algorithms=list(named),
        xlabel="Normalised score (random 0, best method 1)",
    )
    figure.suptitle(title, y=1.08)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, bbox_inches="tight", dpi=120)
    plt.close(figure)
    taus = np.linspace(-0.25, 1.25, 61)
    with _quiet():  # rliable's profile bootstrap takes no generator: the global one, seeded
        profiles, profile_cis = library.create_performance_profile(named, taus, reps=min(REPS, 2_000))
    fig, ax = plt.subplots(figsize=(6, 4))
    plot_utils.plot_performance_profiles(
        profiles, taus, performance_profile_cis=profile_cis, ax=ax, xlabel=r"Normalised score ($\tau$)"
    )
    ax.legend(list(named), loc="lower left", fontsize=8)
    ax.set_title(title, fontsize=9)
    profile_out = out.with_name(out.stem + "_profiles.png")
    fig.savefig(profile_out, bbox_inches="tight", dpi=120)
    plt.close(fig)
    return out
