"""The suite report's headline table: one column per headline method and T-DQN where it ran."""

from __future__ import annotations

from benchmarks.suite.tables import headline_rows


def _row(mean: float, seeds: int = 5, win_rate: float | None = None) -> dict:
    return {
        "mean": mean,
        "mean_ci": [mean - 0.1, mean + 0.1],
        "std": 0.1,
        "seeds": seeds,
        "win_rate": win_rate,
        "real_steps": 100_000,
    }


def test_tdqn_column_shows_runs_and_dash_elsewhere() -> None:
    table = {
        "smax-3m": {
            "methods": {
                "tppo": _row(1.5, win_rate=0.57),
                "tdqn": _row(1.3, seeds=3, win_rate=0.4),
                "shared": _row(1.0),
            },
            "random": 0.2,
            "labels": {"tppo": "T-PPO"},
        },
        "spread": {
            "methods": {"tppo": _row(-20.0), "shared": _row(-25.0)},
            "random": -25.8,
            "labels": {"tppo": "T-PPO"},
        },
    }
    header, lines = headline_rows(table)
    column = header.index("T-DQN")
    assert header[column + 1] == "shared PPO (SuperSuit)"
    smax, spread = lines
    # SMAX has action masks: its T-DQN is the masked DQN, and the cell says so, with the seed count below 5
    assert smax[column] == "1.3 [1.2, 1.4], 40 % won (3 seeds) (masked)"
    assert spread[column] == "-"
    assert all(len(line) == len(header) for line in lines)
