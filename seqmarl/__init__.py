"""seqmarl: cooperative multi-agent RL as a reduction to single-agent RL.

The sequential transformation turns any PettingZoo env into a Gymnasium env in which one
learner picks the agents' actions one after another, so that unmodified Stable-Baselines3
algorithms (PPO, A2C, DQN, QR-DQN, MaskablePPO...) keep their single-agent guarantees.
"""

from seqmarl import envs
from seqmarl.distill import DecentralizedPolicy, DistillInfo, distill, evaluate_decentralized
from seqmarl.evaluation import evaluate_joint
from seqmarl.joint import JointPolicy
from seqmarl.sequential import (
    EpisodeOverError,
    SequentialEncoder,
    SequentialEnv,
    SequentialOptions,
    SequentialVecEnv,
    make_sequential_vec_env,
    transformed_gamma,
)
from seqmarl.torch_layers import AgentAttentionExtractor

__version__ = "0.1.0"

__all__ = [
    "AgentAttentionExtractor",
    "DecentralizedPolicy",
    "DistillInfo",
    "EpisodeOverError",
    "JointPolicy",
    "SequentialEncoder",
    "SequentialEnv",
    "SequentialOptions",
    "SequentialVecEnv",
    "__version__",
    "distill",
    "envs",
    "evaluate_decentralized",
    "evaluate_joint",
    "make_sequential_vec_env",
    "transformed_gamma",
]
