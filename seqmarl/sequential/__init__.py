"""The sequential transformation: options, encoder, action rules, the round engine, the env and vec env."""

from seqmarl.sequential.actions import ActionRules
from seqmarl.sequential.backends import BatchParallelEnv, EnvBatch, LocalEnvBatch
from seqmarl.sequential.encoding import SequentialEncoder
from seqmarl.sequential.engine import RoundEngine
from seqmarl.sequential.env import EpisodeOverError, SequentialEnv, transformed_gamma
from seqmarl.sequential.layout import ObservationLayout
from seqmarl.sequential.options import SequentialOptions
from seqmarl.sequential.parallel import as_parallel_env
from seqmarl.sequential.round import RoundBatch
from seqmarl.sequential.vec_env import SequentialVecEnv, make_sequential_vec_env
from seqmarl.sequential.workers import SubprocEnvBatch, WorkerDiedError

__all__ = [
    "ActionRules",
    "BatchParallelEnv",
    "EnvBatch",
    "EpisodeOverError",
    "LocalEnvBatch",
    "ObservationLayout",
    "RoundBatch",
    "RoundEngine",
    "SequentialEncoder",
    "SequentialEnv",
    "SequentialOptions",
    "SequentialVecEnv",
    "SubprocEnvBatch",
    "WorkerDiedError",
    "as_parallel_env",
    "make_sequential_vec_env",
    "transformed_gamma",
]
