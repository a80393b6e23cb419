"""Test-run settings shared by the test suite and the notebooks (pytest --nbmake).

The notebooks read ``SEQMARL_FAST`` and train on tiny budgets when it is ``"1"``; nbmake's kernel
inherits this process's environment, so setting it here keeps ``pytest notebooks/`` fast. Their
committed outputs come from the full budget (executed without the variable).
"""

import os

os.environ.setdefault("SEQMARL_FAST", "1")
