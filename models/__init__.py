"""PyTorch and Stable-Baselines3 models: encoder, input models, GCN, value net, baselines.

Imports no pydrake: the kinematic graph arrives as plain data. The registry
(``models.variants``) imports no torch either; the torch modules load on first use.
"""

import importlib

from models.variants import NODE_ACTIONS, VARIANTS, PolicyOptions, Variant, graph_dict, variant

_LAZY = {
    "GCN": "models.graph",
    "adjacency": "models.graph",
    "normalized_adjacency": "models.graph",
    "EncoderTrainer": "models.encoder",
    "ImageEncoder": "models.encoder",
    "ImageFeatureRolloutBuffer": "models.buffers",
    "ReachPolicy": "models.policies",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'models' has no attribute {name!r}")


__all__ = ["NODE_ACTIONS", "VARIANTS", "PolicyOptions", "Variant", "graph_dict", "variant", *_LAZY]
