"""Policy and value networks on the input models' features (paper III-C, IV)."""

from __future__ import annotations

import torch as th
from torch import nn

from models.graph import GCN

HIDDEN = 256


def mlp(in_features: int, hidden: int = HIDDEN) -> nn.Sequential:
    """Two hidden layers with ReLU."""
    return nn.Sequential(
        nn.Linear(in_features, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU()
    )


class ActorCritic(nn.Module):
    """SB3's ``mlp_extractor``: features -> (latent_pi, latent_vf).

    Actor ``"gcn"``: node embeddings [u' || q'_i] through two GCN layers; mean-pooled to 256
    for a global action head, or all node embeddings (n x 256, flattened; with ``node_skip``
    each beside its node's input) for node-level heads.
    Actor ``"mlp"``: two layers of 256 on the flat features. Critic ``"mlp"``: two layers of
    256 on the flat features; ``"gcn"``: a GCN of its own, its node embeddings mean-pooled to
    256 (no weight then depends on the number of nodes).

    ``node_skip`` gives node-level heads each node's own input beside its embedding,
    [GCN(V)_i || v_i]: nodes with the same neighbourhood (both of 2 nodes; the first two of 3,
    with the last joint's edges to all) get the same embedding from D^-1/2 (A+I) D^-1/2 V,
    whatever their states, and a shared head would give them the same action.

    ``arm_graphs``: (adjacencies (arms, n, n), node masks (arms, n)) of a run on several arms,
    padded to n nodes (``models.graph.padded_adjacencies``); each sample then goes through its
    arm's graph (``arms``, its index) and the critic pools its arm's nodes only.
    """

    def __init__(
        self,
        features_dim: int,
        global_dim: int,
        node_dim: int,
        num_nodes: int,
        actor: str,
        a_hat: th.Tensor | None = None,
        node_actions: bool = False,
        critic: str = "mlp",
        node_skip: bool = False,
        arm_graphs: tuple[th.Tensor, th.Tensor] | None = None,
    ) -> None:
        super().__init__()
        # Derived from the policy's options, so never saved: a model acts on any set of arms.
        a_hats, masks = arm_graphs if arm_graphs is not None else (None, None)
        self.register_buffer("arm_a_hats", a_hats, persistent=False)
        self.register_buffer("arm_masks", masks, persistent=False)
        self.global_dim, self.node_dim, self.num_nodes = global_dim, node_dim, num_nodes
        self.node_actions, self.node_skip = node_actions, node_skip
        if actor == "gcn":
            self.gcn = GCN(global_dim + node_dim, HIDDEN, a_hat)
            self.actor_mlp = None
        else:
            self.gcn = None
            self.actor_mlp = mlp(features_dim)
        if critic == "gcn":
            self.critic_gcn, self.critic = GCN(global_dim + node_dim, HIDDEN, a_hat), None
        else:
            self.critic_gcn, self.critic = None, mlp(features_dim)
        self.node_latent = HIDDEN + (global_dim + node_dim if node_skip else 0)
        self.latent_dim_pi = self.node_latent * num_nodes if node_actions else HIDDEN
        self.latent_dim_vf = HIDDEN

    def nodes(self, features: th.Tensor) -> th.Tensor:
        """(B, n, g + j): each node's input, [u' || q'_i]."""
        batch = features.shape[0]
        u = features[:, : self.global_dim]
        q = features[:, self.global_dim :].reshape(batch, self.num_nodes, self.node_dim)
        return th.cat([u[:, None, :].expand(batch, self.num_nodes, self.global_dim), q], dim=2)

    def arm_graph(self, arms: th.Tensor | None) -> tuple[th.Tensor | None, th.Tensor | None]:
        """The adjacency (B, n, n) and node mask (B, n) of each sample's arm; (None, None) on
        one arm (the fixed graph)."""
        if arms is None:
            return None, None
        return self.arm_a_hats[arms], self.arm_masks[arms]

    def forward_actor(self, features: th.Tensor, arms: th.Tensor | None = None) -> th.Tensor:
        if self.gcn is None:
            return self.actor_mlp(features)
        nodes = self.nodes(features)
        embeddings = self.gcn(nodes, self.arm_graph(arms)[0])
        if not self.node_actions:
            return embeddings.mean(dim=1)
        if self.node_skip:
            embeddings = th.cat([embeddings, nodes], dim=2)
        return embeddings.flatten(1)

    def forward_critic(self, features: th.Tensor, arms: th.Tensor | None = None) -> th.Tensor:
        if self.critic_gcn is None:
            return self.critic(features)
        a_hat, mask = self.arm_graph(arms)
        embeddings = self.critic_gcn(self.nodes(features), a_hat)
        if mask is None:
            return embeddings.mean(dim=1)
        return (embeddings * mask[:, :, None]).sum(dim=1) / mask.sum(dim=1, keepdim=True)

    def forward(
        self, features: th.Tensor, arms: th.Tensor | None = None
    ) -> tuple[th.Tensor, th.Tensor]:
        return self.forward_actor(features, arms), self.forward_critic(features, arms)


class SharedNodeHead(nn.Module):
    """One Linear(hidden -> 1) applied to every node's latent (its 256-d embedding, with the
    node's own input beside it for an any-arm model): one action per node."""

    def __init__(self, num_nodes: int, hidden: int = HIDDEN) -> None:
        super().__init__()
        self.num_nodes = num_nodes
        self.linear = nn.Linear(hidden, 1)

    def forward(self, latent: th.Tensor) -> th.Tensor:
        return self.linear(latent.reshape(latent.shape[0], self.num_nodes, -1)).squeeze(-1)


class DedicatedNodeHeads(nn.Module):
    """A Linear(256 -> 1) of its own for each node, batched as one einsum."""

    def __init__(self, num_nodes: int, hidden: int = HIDDEN) -> None:
        super().__init__()
        self.weight = nn.Parameter(th.empty(num_nodes, hidden))
        self.bias = nn.Parameter(th.zeros(num_nodes))
        self.reset_parameters(gain=1.0)

    def reset_parameters(self, gain: float) -> None:
        nn.init.orthogonal_(self.weight, gain=gain)
        nn.init.zeros_(self.bias)

    def forward(self, latent: th.Tensor) -> th.Tensor:
        nodes = latent.reshape(latent.shape[0], self.weight.shape[0], -1)
        return th.einsum("bnh,nh->bn", nodes, self.weight) + self.bias
