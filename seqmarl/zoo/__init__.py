"""rl-zoo style experiment configuration for sequential training."""

from seqmarl.zoo.hyperparams import (
    ALGOS,
    ExperimentConfig,
    get_hyperparams,
    import_object,
    inject_encoder,
    load_config,
)

__all__ = ["ALGOS", "ExperimentConfig", "get_hyperparams", "import_object", "inject_encoder", "load_config"]
