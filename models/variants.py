"""The model registry: each variant by name, and the options a policy is built from. Imports
no torch.

A new model variant is one entry in ``VARIANTS`` (its parts are what ``Variant`` checks); a
policy's whole construction is a ``PolicyOptions``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from models.objectives import DEFAULT_OBJECTIVE, objective

GLOBAL_INPUTS = ("image", "target")
ACTORS = ("gcn", "mlp")
NODE_ACTIONS = ("pooled", "shared", "dedicated")
# The image the encoder takes, (width, height) in pixels: its layers' sizes follow from it.
IMAGE_SIZE = (100, 100)
# The encoder's input normalisation, (grey / 255 - mean) / std, when none is given: the
# authors' 2D statistics (a task's camera gives its own).
PIXEL_MEAN, PIXEL_STD = 0.885, 0.14


@dataclass(frozen=True)
class Variant:
    global_input: str  # "image" (the encoder's features) or "target" (its coordinates)
    use_joints: bool
    input_models: bool
    actor: str  # "gcn" or "mlp"
    # Each joint's one-hot index (its depth in a chain) into the joint input model beside its
    # state, so that the GCN can tell the joints apart: on 2 nodes D^-1/2 (A+I) D^-1/2 is 0.5
    # everywhere and, with mean pooling, the GN actor cannot tell which joint is at which angle.
    # (It must enter before a nonlinearity: appended after F_j, the sums stay symmetric.)
    node_identity: bool = False
    # No part sized by the joint count, so that the same weights act on any arm whose joints
    # carry the same features: one action head shared by the nodes, one log std for all
    # joints, and the value from the mean of a graph critic's node embeddings.
    any_arm: bool = False

    def __post_init__(self) -> None:
        for name, valid in (("global_input", GLOBAL_INPUTS), ("actor", ACTORS)):
            if getattr(self, name) not in valid:
                raise ValueError(
                    f"unknown {name} {getattr(self, name)!r}; valid: {', '.join(valid)}"
                )
        for option in ("node_identity", "any_arm"):
            if getattr(self, option) and self.actor != "gcn":
                raise ValueError(f"{option} is a variant of the graph actor (actor 'gcn')")
        if self.node_identity and self.any_arm:
            raise ValueError("node_identity sizes the joint input by the joint count: not any_arm")

    @property
    def uses_images(self) -> bool:
        """Whether the variant needs the camera: the one answer to that question."""
        return self.global_input == "image"


VARIANTS: dict[str, Variant] = {
    "cnn-gn": Variant("image", True, True, "gcn"),  # the paper's model
    "cnn-mlp": Variant("image", True, True, "mlp"),
    "cnn-mlp-img": Variant("image", False, True, "mlp"),
    "gn": Variant("target", True, True, "gcn"),
    "mlp": Variant("target", True, False, "mlp"),
    # Ablation: the graph models with node identities.
    "cnn-gn-id": Variant("image", True, True, "gcn", node_identity=True),
    "gn-id": Variant("target", True, True, "gcn", node_identity=True),
    # For transfer across arms: the graph models with no part sized by the joint count.
    "gn-any-arm": Variant("target", True, True, "gcn", any_arm=True),
    "cnn-gn-any-arm": Variant("image", True, True, "gcn", any_arm=True),
}


def variant(name: str) -> Variant:
    """The registered variant ``name``; a ValueError lists the valid ones."""
    if name not in VARIANTS:
        raise ValueError(f"unknown model {name!r}; valid: {', '.join(VARIANTS)}")
    return VARIANTS[name]


# Why a model other than the *-any-arm ones acts on one arm only.
SIZED_BY_JOINTS = (
    "cannot act on another arm: parts of it are sized by the joint count of the arm it was "
    "trained on (only the *-any-arm models are not)"
)


def check_ablations(model: str, input_models: bool | None, node_actions: str) -> None:
    """Raise a ValueError naming what a model cannot take: the ablations apply to the graph
    models only."""
    spec = variant(model)
    if node_actions not in NODE_ACTIONS:
        raise ValueError(f"unknown node_actions {node_actions!r}; valid: {', '.join(NODE_ACTIONS)}")
    if spec.actor != "gcn" and (input_models is False or node_actions != "pooled"):
        raise ValueError(f"the ablations apply to the graph models only, not to {model!r}")
    if spec.any_arm and node_actions != "pooled":
        raise ValueError(f"{model!r} has its own action head (one shared by the nodes)")


def graph_dict(graph: Any) -> dict:
    """The kinematic graph as JSON-like data: ``num_nodes``, ``edges``, ``end_effector_node``.

    ``graph`` is a dict with those keys or an object with those attributes (the env's
    ``KinematicGraph``); edges become lists, as they come back from a saved model.
    """
    get = graph.get if isinstance(graph, dict) else lambda key: getattr(graph, key)
    return {
        "num_nodes": int(get("num_nodes")),
        "edges": [[int(parent), int(child)] for parent, child in get("edges")],
        "end_effector_node": int(get("end_effector_node")),
    }


@dataclass(frozen=True)
class PolicyOptions:
    """What ``models.ReachPolicy`` is built from, as PPO's ``policy_kwargs`` (``kwargs()``),
    saved with the model: the variant by name, the env's kinematic graph (and, training on
    several arms, the others' in ``more_graphs``), the ablations, the image normalisation (the
    task camera's) and the encoder's objective."""

    variant: str
    graph: Any  # a KinematicGraph or graph_dict's form; kept in that form
    input_models: bool | None = None  # None: the variant's own
    node_actions: str = "pooled"  # or per-node action heads: "shared", "dedicated"
    pixel_mean: float = PIXEL_MEAN
    pixel_std: float = PIXEL_STD
    encoder_objective: str = DEFAULT_OBJECTIVE  # what the encoder's head predicts
    # The other arms' graphs of a run on several arms: each sample names its arm (the "arm"
    # observation, an index into ``graphs``), the joint axis padded to the largest.
    more_graphs: tuple = ()

    def __post_init__(self) -> None:
        check_ablations(self.variant, self.input_models, self.node_actions)
        objective(self.encoder_objective)
        object.__setattr__(self, "graph", graph_dict(self.graph))
        object.__setattr__(self, "more_graphs", tuple(graph_dict(g) for g in self.more_graphs))
        if self.more_graphs and not self.spec.any_arm:
            raise ValueError(f"model {self.variant!r} {SIZED_BY_JOINTS}")

    @property
    def graphs(self) -> tuple[dict, ...]:
        """Every arm's graph: ``graph`` first."""
        return (self.graph, *self.more_graphs)

    @property
    def num_nodes(self) -> int:
        """The joint axis: the largest arm's joint count."""
        return max(g["num_nodes"] for g in self.graphs)

    @property
    def spec(self) -> Variant:
        return variant(self.variant)

    @property
    def uses_input_models(self) -> bool:
        return self.spec.input_models if self.input_models is None else self.input_models

    @property
    def action_head(self) -> str:
        """The action head: "pooled" (the paper's), or per node, "shared" or "dedicated"."""
        return "shared" if self.spec.any_arm else self.node_actions

    def kwargs(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def pop_from(cls, kwargs: dict[str, Any]) -> PolicyOptions:
        """The options in ``kwargs`` (removed from it); a ValueError if the graph is missing."""
        names = [f.name for f in dataclasses.fields(cls)]
        options = {name: kwargs.pop(name) for name in names if name in kwargs}
        for required in ("variant", "graph"):
            if options.get(required) is None:
                raise ValueError(f"ReachPolicy needs {required}=... (PolicyOptions)")
        return cls(**options)
