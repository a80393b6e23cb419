"""The sequential transformation: encoder, round rules, the Gymnasium wrapper and its VecEnv."""

from seqmarl.sequential.backends import EnvBatch, LocalEnvBatch, SubprocEnvBatch
from seqmarl.sequential.batched import SequentialVecEnv
from seqmarl.sequential.encoding import SequentialEncoder
from seqmarl.sequential.env import EpisodeOverError, SequentialEnv, as_parallel_env, transformed_gamma
from seqmarl.sequential.round import Round
from seqmarl.sequential.vec_env import make_sequential_vec_env

__all__ = [
    "EnvBatch",
    "EpisodeOverError",
    "LocalEnvBatch",
    "Round",
    "SequentialEncoder",
    "SequentialEnv",
    "SequentialVecEnv",
    "SubprocEnvBatch",
    "as_parallel_env",
    "make_sequential_vec_env",
    "transformed_gamma",
]
