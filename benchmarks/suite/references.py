"""What the long runs are measured against: the issue's targets for T-PPO and the numbers the
literature publishes for the same tasks (theirs, at their budgets, with their protocol).

Published numbers are quoted only from a table or the text of the cited source; where a source
shows a task only as a curve, its entry has no value and says so (no number read off a plot).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .curves import Curve, curve_band

EPYMARL = (
    "Papoudakis et al., Benchmarking Multi-Agent Deep Reinforcement Learning Algorithms in Cooperative Tasks "
    "(EPyMARL), NeurIPS 2021 Datasets and Benchmarks, arXiv:2006.07869v4"
)
#: EPyMARL's protocol (its sections 4.1 and 4.4): the "maximum return" is the evaluation point of
#: the highest seed-mean return over the 41 evaluations of training (100 episodes each; actor-critic
#: methods sample their actions), its mean and 95 % CI over 5 seeds; parameter sharing
EPYMARL_MAXIMUM = "maximum return over training's 41 evaluations (100 sampled episodes each), 5 seeds, ± 95 % CI"
#: its Table 6 (section 4.4, "average returns"): the mean over all 41 evaluations, so it counts how
#: early a method learns as well as where it ends
EPYMARL_AVERAGE = "average return over training's 41 evaluations (100 sampled episodes each), 5 seeds, ± 95 % CI"
JAXMARL = "Rutherford et al., JaxMARL: Multi-Agent RL Environments and Algorithms in JAX, arXiv:2311.10090v5"
PAPER = "the sequential-transformation paper (its Fig. 6)"


@dataclass(frozen=True)
class Published:
    """One published result for a task.

    :param method: the algorithm, as its source names it (empty: the source has no result for the
        task, ``metric`` says why).
    :param value: the number as printed (``None``: the source shows a curve only).
    :param spread: its spread as printed (``"± 0.00"``), empty where none.
    :param budget: the training budget of the number, in the source's units.
    :param metric: what the number is (how it is computed from the evaluations).
    :param source: the paper, and where in it.
    :param cite: the short citation of the tables (``"EPyMARL, Table 3"``).
    :param label: what a table cell calls the number where it is not the headline one
        (``"average over training"``); empty for the headline.
    """

    method: str
    value: float | None
    spread: str
    budget: str
    metric: str
    source: str
    cite: str
    label: str = ""

    def cell(self) -> str:
        """``"MAPPO 1.00 ± 0.00"`` (``"MAPPO: curve only"`` without a number)."""
        if not self.method:
            return self.metric
        if self.value is None:
            return f"{self.method}: curve only"
        return f"{self.method} {self.value:.2f}" + (f" {self.spread}" if self.spread else "")


#: how far below (above, for a strict target) its threshold a score may lie and count as on it
FLOAT_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Target:
    """A target of the zoo T-PPO on a task: its seed-mean final ``metric`` at least ``threshold``
    (above it where ``strict``), within the task's budget.

    :param threshold: the score to reach.
    :param metric: ``"return"`` (the evaluation's team return) or ``"win_rate"``.
    :param text: the target as the issue states it.
    :param strict: the score must exceed the threshold (RWARE: "more than one shelf").
    """

    threshold: float
    metric: str
    text: str
    strict: bool = False

    def __post_init__(self) -> None:
        if self.metric not in ("return", "win_rate"):
            raise ValueError(f"metric must be 'return' or 'win_rate', not {self.metric!r}.")

    def reached(self, score: float) -> bool:
        # within float rounding of the threshold counts as on it (LBF's returns sum fractions: 0.9999999999999999)
        if self.strict:
            return bool(score > self.threshold + FLOAT_TOLERANCE)
        return bool(score >= self.threshold - FLOAT_TOLERANCE)


#: issue 22's targets for T-PPO at the literature-scale budgets
TARGETS: dict[str, Target] = {
    "lbf-2p-coop-1m": Target(0.9, "return", "T-PPO >= 0.9 normalised return within 1M real steps"),
    "rware-2m": Target(1.0, "return", "T-PPO delivers: mean > 1 shelf per episode within 2M real steps", strict=True),
    "smax-2s3z-1m": Target(0.8, "win_rate", "T-PPO win rate >= 80 % within 1M real steps"),
}


def epymarl_table3(method: str, value: float, spread: str, budget: str, row: str) -> Published:
    """A maximum return of EPyMARL's Table 3 (parameter sharing), its task's ``row`` as the table names it."""
    return Published(method, value, spread, budget, EPYMARL_MAXIMUM, f"{EPYMARL}, Table 3, {row}", "EPyMARL, Table 3")


def epymarl_table6(method: str, value: float, spread: str, budget: str, row: str) -> Published:
    """An average return over training of EPyMARL's Table 6 (parameter sharing): how early it learns."""
    return Published(
        method, value, spread, budget, EPYMARL_AVERAGE, f"{EPYMARL}, Table 6, {row}", "EPyMARL, Table 6",
        "average over training",
    )  # fmt: skip


#: the best published numbers for the long runs' tasks (EPyMARL's Table 3: parameter sharing), and
#: EPyMARL's averages over training (Table 6) beside them: a best point of 20M-40M steps says
#: nothing of when it was reached, the average says whether most of training was spent near it
PUBLISHED: dict[str, tuple[Published, ...]] = {
    "lbf-2p-coop-1m": (
        epymarl_table3("MAPPO", 1.00, "± 0.00", "20M env steps", "8x8-2p-2f-c"),
        epymarl_table3("IPPO", 1.00, "± 0.00", "20M env steps", "8x8-2p-2f-c"),
        epymarl_table6("MAPPO", 0.95, "± 0.01", "20M env steps", "8x8-2p-2f-c"),
        epymarl_table6("IPPO", 0.94, "± 0.02", "20M env steps", "8x8-2p-2f-c"),
    ),
    "lbf-2p-1m": (
        Published(
            "", None, "", "", "8x8-2p-3f is not among the LBF tasks of EPyMARL's Table 3",
            EPYMARL, "EPyMARL",
        ),
    ),
    "rware-2m": (
        epymarl_table3("MAPPO", 21.16, "± 1.50", "40M env steps", "Tiny 2p"),
        epymarl_table3("IPPO", 20.22, "± 1.76", "40M env steps", "Tiny 2p"),
        epymarl_table6("MAPPO", 15.42, "± 1.20", "40M env steps", "Tiny 2p"),
        epymarl_table6("IPPO", 12.63, "± 1.38", "40M env steps", "Tiny 2p"),
    ),
    "smax-2s3z-1m": (
        Published(
            "MAPPO, IPPO, QMIX", None, "", "10M env steps",
            "win rate; 2s3z is shown as learning curves only (no table or number in the text)",
            JAXMARL + ", Fig. 19", "JaxMARL, Fig. 19",
        ),
    ),
    "grf-3v1": (
        Published(
            "T-PPO", None, "", "", "winning rate, curves only (3 seeds; the budget is not stated in the text)",
            PAPER, "the paper, Fig. 6",
        ),
    ),
}  # fmt: skip


def first_reached(real_steps: np.ndarray, curve: np.ndarray, target: Target) -> int | None:
    """The first real step at which a (seed-mean) curve reaches the target (``None``: never)."""
    for step, score in zip(real_steps, curve, strict=True):
        if np.isfinite(score) and target.reached(float(score)):
            return int(step)
    return None


def target_entry(target: Target, finals: list[float], curves: list[Curve]) -> dict[str, Any]:
    """The target against the runs: the seed-mean final score, whether it meets the target, and the
    real steps at which the seed-mean curve (and each seed's) first reaches it."""
    final = float(np.mean(finals))
    entry: dict[str, Any] = {
        "text": target.text,
        "metric": target.metric,
        "threshold": target.threshold,
        "strict": target.strict,
        "final": final,
        "seeds": len(finals),
        "met": target.reached(final),
        "rule": "the seed mean of the final evaluations reaches the threshold",
    }
    if curves:
        band = curve_band(curves)
        entry["first_reached_real_steps"] = first_reached(np.array(band["frames"]), np.array(band["mean"]), target)
        entry["first_reached_per_seed"] = [first_reached(s, v, target) for s, v in curves]
    return entry
