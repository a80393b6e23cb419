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


def test_a_win_rate_over_fewer_seeds_than_the_return_says_over_how_many() -> None:
    # GRF's first seeds ran before its env reported game_won: the win rate is the later seeds' only
    grf = {**_row(1.2, seeds=2, win_rate=0.0), "win_rate_per_seed": [0.0]}
    smax = {**_row(1.5, seeds=3, win_rate=0.5), "win_rate_per_seed": [0.4, 0.5, 0.6]}
    table = {
        "grf-3v1": {"methods": {"tppo": grf}, "random": 1.1, "labels": {"tppo": "T-PPO"}},
        "smax-3m": {"methods": {"tppo": smax}, "random": 0.2, "labels": {"tppo": "T-PPO"}},
    }
    header, (grf_line, smax_line) = headline_rows(table)
    column = header.index("T-PPO as shipped")
    assert grf_line[column] == "1.2 [1.1, 1.3], 0 % won over 1 seed (2 seeds)"
    assert smax_line[column] == "1.5 [1.4, 1.6], 50 % won (3 seeds)"
