"""rl-zoo style experiment configuration for sequential training."""

from seqmarl.zoo.hyperparams import (
    ALGOS,
    ExperimentConfig,
    get_hyperparams,
    inject_layout,
    load_config,
)

__all__ = ["ALGOS", "ExperimentConfig", "get_hyperparams", "inject_layout", "load_config"]
