"""PyTorch and Stable-Baselines3 models: encoder, input models, GCN, value net, baselines.

Imports no pydrake: the kinematic graph arrives as plain data.
"""

from models.buffers import ImageFeatureRolloutBuffer
from models.encoder import EncoderTrainer, ImageEncoder
from models.graph import GCN, adjacency, normalized_adjacency
from models.policies import NODE_ACTIONS, VARIANTS, ReachPolicy, graph_dict, policy_kwargs

__all__ = [
    "GCN",
    "NODE_ACTIONS",
    "VARIANTS",
    "EncoderTrainer",
    "ImageEncoder",
    "ImageFeatureRolloutBuffer",
    "ReachPolicy",
    "adjacency",
    "graph_dict",
    "normalized_adjacency",
    "policy_kwargs",
]
