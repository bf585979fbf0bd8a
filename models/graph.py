"""The robot graph (paper III-B) and the graph convolutional network (Kipf & Welling)."""

from __future__ import annotations

import torch as th
from torch import nn


def adjacency(num_nodes: int, edges, end_effector_node: int) -> th.Tensor:
    """A + I: edges both ways, self loops, and an edge from the last joint into every node.

    ``A[i, j] = 1`` means node i receives node j's message.
    """
    a = th.eye(num_nodes)
    for parent, child in edges:
        a[parent, child] = a[child, parent] = 1.0
    a[:, end_effector_node] = 1.0
    return a


def normalized_adjacency(num_nodes: int, edges, end_effector_node: int) -> th.Tensor:
    """D^-1/2 (A + I) D^-1/2, D the (in-)degrees of A + I, as torch_geometric's GCNConv."""
    a = adjacency(num_nodes, edges, end_effector_node)
    d = a.sum(dim=1).rsqrt()
    return d[:, None] * a * d[None, :]


class GCNLayer(nn.Module):
    """relu(A_hat V W + b) over a batch of node matrices (batch, nodes, features)."""

    def __init__(self, in_features: int, out_features: int) -> None:
        super().__init__()
        self.linear = nn.Linear(in_features, out_features)

    def forward(self, nodes: th.Tensor, a_hat: th.Tensor) -> th.Tensor:
        # A_hat (V W) + b: the bias is added after aggregation, as in GCNConv.
        return th.relu(th.matmul(a_hat, nodes @ self.linear.weight.T) + self.linear.bias)


def padded_adjacencies(graphs: list[dict], num_nodes: int) -> tuple[th.Tensor, th.Tensor]:
    """Each graph's ``normalized_adjacency``, zero-padded to ``num_nodes`` (a padded node
    sends and receives nothing), stacked (arms, n, n); and each arm's node mask (arms, n)."""
    a_hats = th.zeros(len(graphs), num_nodes, num_nodes)
    masks = th.zeros(len(graphs), num_nodes)
    for arm, graph in enumerate(graphs):
        n = graph["num_nodes"]
        a_hats[arm, :n, :n] = normalized_adjacency(**graph)
        masks[arm, :n] = 1.0
    return a_hats, masks


class GCN(nn.Module):
    """Two GCN layers with ReLU on a fixed graph (or a batch's own, ``a_hat`` (B, n, n));
    returns the node embeddings."""

    def __init__(self, in_features: int, hidden: int, a_hat: th.Tensor) -> None:
        super().__init__()
        self.register_buffer("a_hat", a_hat)
        self.layer1 = GCNLayer(in_features, hidden)
        self.layer2 = GCNLayer(hidden, hidden)

    def forward(self, nodes: th.Tensor, a_hat: th.Tensor | None = None) -> th.Tensor:
        a_hat = self.a_hat if a_hat is None else a_hat
        return self.layer2(self.layer1(nodes, a_hat), a_hat)
