"""A small exact reference for finite PettingZoo envs with Discrete actions, and tabular learners.

* :func:`optimal_value`: the exact optimal team return of a seeded episode (exhaustive search).
* :func:`q_learning` (joint MDP), :func:`transformed_q_learning` (the sequentially transformed
  MDP) and :func:`qldt` (the paper's Algorithm 2): tabular learners on one interface, whose
  :class:`LearningResult` says after how many real env steps the greedy policy was optimal.

.. code-block:: python

    from seqmarl.envs import make
    from seqmarl.tabular import optimal_value, qldt
    optimal_value(lambda: make("matrix-table1"))                         # 10.0
    qldt(lambda: make("matrix-table1"), budget=2000).samples_to_optimal  # real steps to the optimum
"""

from seqmarl.tabular.env_view import TabularEnv
from seqmarl.tabular.learners import (
    LEARNERS,
    Evaluation,
    GreedyPolicy,
    LearningResult,
    q_learning,
    qldt,
    transformed_q_learning,
)
from seqmarl.tabular.optimum import DEFAULT_MAX_NODES, NonDeterministicEnvError, SearchLimitError, optimal_value
from seqmarl.tabular.q_tables import Exploration, JointQTable, SequentialQTable

__all__ = [
    "DEFAULT_MAX_NODES",
    "LEARNERS",
    "Evaluation",
    "Exploration",
    "GreedyPolicy",
    "JointQTable",
    "LearningResult",
    "NonDeterministicEnvError",
    "SearchLimitError",
    "SequentialQTable",
    "TabularEnv",
    "optimal_value",
    "q_learning",
    "qldt",
    "transformed_q_learning",
]
