"""Payoff tensors of the cooperative matrix games used by seqmarl.

Every constant is a read-only ``float64`` array indexed ``payoff[a_0, a_1, ...]``: axis ``i``
is the action of ``player_i`` (in a 2-player table, ``player_0`` picks the row).
Multi-task games are tuples of such arrays, which is the form :class:`~seqmarl.envs.MatrixGame`
reads as "one tensor per task"::

    from seqmarl.envs import MatrixGame, MULTITASK_MATRICES, TABLE1
    env = MatrixGame(MULTITASK_MATRICES)   # 10 tasks, 2 players, 5 actions each
    env = MatrixGame(TABLE1)               # 1 task, 2 players, 3 actions each
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

__all__ = [
    "CLIMBING",
    "HETERO",
    "MULTITASK_MATRICES",
    "RISKY3",
    "TABLE1",
    "TABLE3",
    "TABLE5",
    "penalty",
]

FloatArray = npt.NDArray[np.float64]


def _frozen(values: Sequence[object] | np.ndarray) -> FloatArray:
    # Presets are module-level singletons shared by every env and test: freezing them turns an
    # accidental in-place edit into an immediate error instead of a silently different game.
    array = np.array(values, dtype=np.float64)
    array.setflags(write=False)
    return array


TABLE1: FloatArray = _frozen([[10, -20, -20], [-20, 5, 0], [-20, 0, 1]])
"""Table 1 of the paper: 2 players, 3 actions, three pure Nash equilibria on the diagonal
(payoffs 10, 5, 1). Only ``(0, 0)`` is optimal; the other two are local minima of any
multi-agent actor-critic loss (Theorem 3.1)."""

TABLE3: FloatArray = _frozen([[-20, 10], [10, 9]])
"""Table 3 of the paper ("Matrix Game 2"): two optima ``(0, 1)`` and ``(1, 0)`` worth 10 and a
tempting suboptimal ``(1, 1)`` worth 9, on which QPLEX's learned joint Q gets stuck."""

TABLE5: FloatArray = _frozen([[8, -12, -12], [-12, 0, 0], [-12, 0, 0]])
"""Table 5 of the paper, the matrix game of QPLEX (Wang et al., 2021b) and Ma et al. (2021):
optimum ``(0, 0)`` worth 8, surrounded by -12 penalties that push MAPPO to the 0 block."""

# Table 4 of the paper (Appendix B.1.1), transcribed row by row with rows = a_1 (player_0),
# columns = a_2 (player_1). The paper prints the tables two per row; matrix 2k-1 is the left
# table of block k and matrix 2k the right one. Values are exactly as printed (one decimal).
_MULTITASK_ROWS: tuple[list[list[float]], ...] = (
    # Matrix 1: optimum (0, 0) fenced by -10, four safe 9s on the rest of the diagonal.
    [
        [10, -10, -10, -10, -10],
        [-10, 9, 0, 0, 0],
        [-10, 0, 9, 0, 0],
        [-10, 0, 0, 9, 0],
        [-10, 0, 0, 0, 9],
    ],
    # Matrix 2: checkerboard with 13 optimal entries and -10 on every other cell.
    [
        [10, -10, 10, -10, 10],
        [-10, 10, -10, 10, -10],
        [10, -10, 10, -10, 10],
        [-10, 10, -10, 10, -10],
        [10, -10, 10, -10, 10],
    ],
    # Matrix 3: the anti-diagonal pays 10, everything below it 9, above it -20.
    [
        [-20, -20, -20, -20, 10],
        [-20, -20, -20, 10, 9],
        [-20, -20, 10, 9, 9],
        [-20, 10, 9, 9, 9],
        [10, 9, 9, 9, 9],
    ],
    # Matrix 4: like matrix 3 with a slope below the anti-diagonal.
    [
        [-20, -20, -20, -20, 10],
        [-20, -20, -20, 10, 9],
        [-20, -20, 10, 9, 8],
        [-20, 10, 9, 8, 7],
        [10, 9, 8, 7, 6],
    ],
    # Matrix 5: a single optimum (4, 0) at the end of a descending anti-diagonal.
    [
        [-20, -15, -10, -5, 6],
        [-20, -15, -10, 7, 5],
        [-20, -15, 8, 6, 4],
        [-20, 9, 7, 5, 3],
        [10, 8, 6, 4, 2],
    ],
    # Matrices 6-10 were drawn uniformly at random by the authors (each printed with max 10).
    [
        [0.8, -16.0, -5.0, -10.9, -3.7],
        [-9.2, -4.2, 7.3, 9.6, -3.0],
        [-20.0, -18.1, 0.2, -4.3, 9.0],
        [-14.9, -2.0, -17.7, -17.6, -0.8],
        [3.8, 10, 7.5, 9.2, -10.7],
    ],
    [
        [-14.4, -15.8, 1.5, -5.4, 10],
        [-13.2, 5.8, -8.7, -2.2, -18.2],
        [-5.9, -19.0, -0.7, -2.0, -19.5],
        [0.8, 4.7, -14.8, 2.5, -4.1],
        [-11.3, -8.2, -20.0, -17.3, -17.6],
    ],
    [
        [-1.4, -19.2, 7.2, -5.5, 7.4],
        [-18.5, -20.0, -14.4, -17.6, -5.1],
        [3.6, 5.5, 10, -13.3, -4.9],
        [9.8, -12.3, 0.6, -16.5, -13.0],
        [-11.8, -20.0, -2.4, 7.1, -2.3],
    ],
    [
        [-4.5, -5.2, -8.4, -8.9, 5.5],
        [-12.4, -9.5, 8.8, 5.4, 4.4],
        [-4.6, 1.3, 5.5, 7.3, -6.8],
        [9.0, -18.7, -18.2, -13.7, -8.2],
        [2.2, -9.1, 10, 7.1, -20.0],
    ],
    # Matrix 10: its row 4 is printed identical to matrix 8's row 4; kept as printed.
    [
        [-8.4, -1.8, -20.0, 7.3, -3.0],
        [-8.7, 1.7, 4.8, 2.0, -7.8],
        [-13.3, -3.2, 0.7, -1.8, -10.7],
        [9.8, -12.3, 0.6, -16.5, -13.0],
        [1.8, 2.9, -1.1, 10, 8.2],
    ],
)

MULTITASK_MATRICES: tuple[FloatArray, ...] = tuple(_frozen(rows) for rows in _MULTITASK_ROWS)
"""The 10 payoff matrices (5x5) of the paper's multi-task matrix game (Table 4, Appendix B.1.1).

Each matrix has maximum exactly 10, so the optimal sum over tasks is 100 (the paper's Figure 1).
Matrices 1-5 are hand-crafted to contain hard suboptimal Nash equilibria, 6-10 are random."""

CLIMBING: FloatArray = _frozen([[11, -30, 0], [-30, 7, 6], [0, 0, 5]])
"""The climbing game of Claus & Boutilier (1998), as shipped in EPyMARL's matrix games:
optimum ``(0, 0)`` worth 11 next to -30 penalties; independent learners settle on ``(1, 1)``
or ``(2, 2)``."""


def penalty(k: float = -100.0) -> FloatArray:
    """The penalty game of Claus & Boutilier (1998): two optima worth 10 on the anti-diagonal
    corners, a safe 2 in the centre, and penalty ``k`` for choosing different corners.

    :param k: miscoordination penalty; must be ``<= 0`` (EPyMARL uses 0, -25, -50, -75, -100).
    :return: read-only ``(3, 3)`` payoff matrix ``[[k, 0, 10], [0, 2, 0], [10, 0, k]]``.
    """
    k = float(k)
    if not np.isfinite(k) or k > 0:
        raise ValueError(f"The penalty game needs a finite penalty k <= 0, got k={k}; pass e.g. k=-100.")
    return _frozen([[k, 0, 10], [0, 2, 0], [10, 0, k]])


def _risky3() -> FloatArray:
    counts = np.indices((3, 3, 3))
    zeros = (counts == 0).sum(axis=0)
    all_same = (counts[0] == counts[1]) & (counts[1] == counts[2])
    table = np.zeros((3, 3, 3))
    table[all_same] = 8.0  # all three agree on 1 or 2 (the 0 case is overwritten next)
    table[zeros == 3] = 10.0
    table[(zeros > 0) & (zeros < 3)] = -20.0
    return _frozen(table)


RISKY3: FloatArray = _risky3()
"""seqmarl's own 3-player, 3-action game with a risky optimum (not from the paper).

Pays 10 if all three play 0, -20 if some but not all play 0, 8 if all play the same
non-zero action, and 0 otherwise. Both ``(1, 1, 1)`` and ``(2, 2, 2)`` are safe suboptimal
Nash equilibria; leaving them for the optimum needs all three players to move at once."""

HETERO: FloatArray = _frozen(
    [
        [10, -20, -20, -20, -20],
        [-20, 6, 7, 0, 0],
        [-20, 0, 0, 8, 5],
    ]
)
"""seqmarl's own 2-player game with heterogeneous action counts (not from the paper).

``player_0`` has 3 actions and ``player_1`` has 5 (shape ``(3, 5)``). The optimum ``(0, 0)``
pays 10, but either player choosing action 0 alone costs -20; ``(2, 3)`` (8) and ``(1, 2)``
(7) are safer suboptimal pure Nash equilibria. Against a uniformly random partner action 0
is each player's worst choice, so independent learners drift away from the optimum."""
