"""Decentralized execution: distill the sequential joint policy into per-agent policies.

.. code-block:: python

    policy = seqmarl.distill(model, lambda: simple_spread_v3.parallel_env(), n_samples=50_000)
    actions = policy.predict(observations)       # each agent from its own observation only
    policy.save("decentralized.pt"); DecentralizedPolicy.load("decentralized.pt")
"""

from seqmarl.distill.bc import distill
from seqmarl.distill.collect import Collector, Dataset
from seqmarl.distill.policy import AgentNetworks, DecentralizedPolicy, DistillInfo, evaluate_decentralized

__all__ = [
    "AgentNetworks",
    "Collector",
    "Dataset",
    "DecentralizedPolicy",
    "DistillInfo",
    "distill",
    "evaluate_decentralized",
]
