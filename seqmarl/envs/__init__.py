"""The paper's cooperative matrix games as plain PettingZoo ``ParallelEnv`` s, and an id registry.

This subpackage knows nothing of the rest of seqmarl: any PettingZoo consumer can use it.

.. code-block:: python

    from seqmarl.envs import make
    env = make("matrix-multitask")
    print(env.optimal_value())  # 10.0: the best expected team reward per episode
"""

from .matrix_game import ActFn, MatrixGame, ProbFn
from .presets import CLIMBING, HETERO, MULTITASK_MATRICES, RISKY3, TABLE1, TABLE3, TABLE5, penalty
from .registry import EnvFactory, make, register, registered_ids

__all__ = [
    "CLIMBING",
    "HETERO",
    "MULTITASK_MATRICES",
    "RISKY3",
    "TABLE1",
    "TABLE3",
    "TABLE5",
    "ActFn",
    "EnvFactory",
    "MatrixGame",
    "ProbFn",
    "make",
    "penalty",
    "register",
    "registered_ids",
]
