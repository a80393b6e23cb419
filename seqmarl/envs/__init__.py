"""The paper's cooperative matrix games as plain PettingZoo ``ParallelEnv`` s, and an id registry.

This subpackage knows nothing of the rest of seqmarl: any PettingZoo consumer can use it.

.. code-block:: python

    from seqmarl.envs import make
    env = make("matrix-multitask")
    print(env.optimal_value())  # 10.0: the best expected team reward per episode
"""

# Each module lists its public names once (its __all__); the package re-exports them all.
from . import matrix_game, presets, registry
from .matrix_game import *  # noqa: F403
from .presets import *  # noqa: F403
from .registry import *  # noqa: F403

__all__: list[str] = []  # the `+=` form, which type checkers read
__all__ += matrix_game.__all__
__all__ += presets.__all__
__all__ += registry.__all__
