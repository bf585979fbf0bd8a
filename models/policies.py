"""The CNN-GN policy, its baselines and ablations, as one Stable-Baselines3 policy class.

The encoder is part of the policy (so PPO saves and loads it) but stays outside PPO: its
features are computed under ``no_grad`` and its parameters are not in PPO's optimizer; the
training loop fits it separately with ``models.encoder.EncoderTrainer``.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import DiagGaussianDistribution, Distribution
from stable_baselines3.common.policies import ActorCriticPolicy

from models.actor_critic import ActorCritic, DedicatedNodeHeads, SharedNodeHead
from models.encoder import ImageEncoder
from models.graph import normalized_adjacency, padded_adjacencies
from models.input_models import FEATURES_KEY, InputModels
from models.variants import PolicyOptions

# The observation of a run on several arms that names each sample's arm (an index into the
# policy's ``graphs``).
ARM_KEY = "arm"


class MaskedDiagGaussian(DiagGaussianDistribution):
    """SB3's diagonal Gaussian over a padded joint axis: a padded joint's action is 0, and it
    adds nothing to the log-probability or the entropy, so it never receives a gradient."""

    mask: th.Tensor  # (batch, joints): 1 for a joint of the sample's arm, 0 for padding

    def proba_distribution(self, mean_actions, log_std, mask: th.Tensor):  # type: ignore[override]
        super().proba_distribution(mean_actions, log_std)
        self.mask = mask
        return self

    def log_prob(self, actions: th.Tensor) -> th.Tensor:
        return (self.distribution.log_prob(actions) * self.mask).sum(dim=1)

    def entropy(self) -> th.Tensor:
        return (self.distribution.entropy() * self.mask).sum(dim=1)

    def sample(self) -> th.Tensor:
        return self.distribution.rsample() * self.mask

    def mode(self) -> th.Tensor:
        return self.distribution.mean * self.mask


class ReachPolicy(ActorCriticPolicy):
    """Actor-critic for the reaching task, built from a ``PolicyOptions``' keyword arguments
    (its ``variant`` picks the model, see ``VARIANTS``).

    ``input_models=False`` feeds raw node features to the GCN and the raw flat vector to the
    value net; ``node_actions`` ``"shared"`` or ``"dedicated"`` replaces the mean-pooled global
    action head by per-node heads (graph models only). An ``any_arm`` variant has no part sized
    by the joint count: the shared per-node head, one log std for all joints, a mean-pooled
    graph critic. Log std is learned and state-independent (initial 0); weights are orthogonal
    with gain sqrt(2), 0.01 for the action layer and 1 for the value layer, biases 0.

    On several arms (``more_graphs``; any_arm variants only) the joint axis is the largest
    arm's, each observation names its arm (``ARM_KEY``), and a padded joint neither sends nor
    receives a message, enters no pooling, and gets no action and no gradient
    (``MaskedDiagGaussian``). On one arm every computation is the one-arm policy's.
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        lr_schedule,
        **kwargs,
    ) -> None:
        # PolicyOptions' fields (its kwargs()), then ActorCriticPolicy's own keyword arguments.
        self.options = options = PolicyOptions.pop_from(kwargs)
        spec = options.spec
        if spec.uses_images and "image" not in observation_space.spaces:
            raise ValueError(
                f"model {options.variant!r} needs image observations (an env with camera)"
            )
        self.last_image_features: tuple[th.Tensor, th.Tensor] | None = None
        if options.num_nodes != action_space.shape[0]:
            raise ValueError(
                f"graph has {options.num_nodes} nodes, the action space "
                f"{action_space.shape[0]} joints"
            )
        if options.more_graphs and ARM_KEY not in observation_space.spaces:
            raise ValueError(f"a policy on several arms needs the {ARM_KEY!r} observation")
        kwargs.update(
            features_extractor_class=InputModels,
            features_extractor_kwargs={
                "global_input": spec.global_input,
                "use_joints": spec.use_joints,
                "input_models": options.uses_input_models,
                "node_identity": spec.node_identity,
            },
            share_features_extractor=True,
            normalize_images=False,  # ImageEncoder normalises its own input
        )
        kwargs.setdefault("ortho_init", True)
        kwargs.setdefault("log_std_init", 0.0)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    @property
    def uses_images(self) -> bool:
        return self.options.spec.uses_images

    @property
    def graph(self) -> dict:
        return self.options.graph

    def _build_mlp_extractor(self) -> None:
        extractor = self.features_extractor
        a_hat = arm_graphs = None
        if self.options.more_graphs:
            arm_graphs = padded_adjacencies(list(self.options.graphs), self.options.num_nodes)
            a_hat = arm_graphs[0][0]
        elif self.options.spec.actor == "gcn":
            a_hat = normalized_adjacency(**self.graph)
        self.mlp_extractor = ActorCritic(
            features_dim=self.features_dim,
            global_dim=extractor.global_dim,
            node_dim=extractor.node_dim,
            num_nodes=extractor.num_nodes,
            actor=self.options.spec.actor,
            a_hat=a_hat,
            node_actions=self.options.action_head != "pooled",
            critic="gcn" if self.options.spec.any_arm else "mlp",
            node_skip=self.options.spec.any_arm,
            arm_graphs=arm_graphs,
        )

    def _build(self, lr_schedule) -> None:
        if self.options.more_graphs:
            self.action_dist = MaskedDiagGaussian(self.action_space.shape[0])
        self.encoder = (
            ImageEncoder(
                pixel_mean=self.options.pixel_mean,
                pixel_std=self.options.pixel_std,
                objective_name=self.options.encoder_objective,
            )
            if self.uses_images
            else None
        )
        super()._build(lr_schedule)
        n = self.action_space.shape[0]
        if self.options.action_head == "shared":
            self.action_net = SharedNodeHead(n, self.mlp_extractor.node_latent)
            self.action_net.apply(partial(self.init_weights, gain=0.01))
        elif self.options.action_head == "dedicated":
            self.action_net = DedicatedNodeHeads(n)
            self.action_net.reset_parameters(gain=0.01)
        if self.options.spec.any_arm:  # one log std for all joints (broadcast by SB3's Normal)
            self.log_std = th.nn.Parameter(th.full((1,), float(self.log_std_init)))
        # PPO's optimiser, without the encoder's parameters.
        self.optimizer = self.optimizer_class(
            self.ppo_parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def ppo_parameters(self) -> list[th.nn.Parameter]:
        """Every parameter PPO trains: all but the encoder's."""
        return [p for name, p in self.named_parameters() if not name.startswith("encoder.")]

    def image_features(self, images: th.Tensor, chunk: int = 128) -> th.Tensor:
        """The encoder's features of a batch of frames, outside autograd, ``chunk`` frames a
        call (larger chunks fall out of cache: BENCHMARKS.md)."""
        with th.no_grad():
            return th.cat(
                [self.encoder.features(images[i : i + chunk]) for i in range(0, len(images), chunk)]
            )

    def obs_to_tensor(self, observation):
        """SB3's, passing through image features computed beforehand under ``FEATURES_KEY``
        (a batch's, as ``image_features`` gives them), which its observation space lacks."""
        if not isinstance(observation, dict) or FEATURES_KEY not in observation:
            return super().obs_to_tensor(observation)
        rest = {key: value for key, value in observation.items() if key != FEATURES_KEY}
        tensors, vectorized = super().obs_to_tensor(rest)
        features = th.as_tensor(observation[FEATURES_KEY], device=self.device)
        return {**tensors, FEATURES_KEY: features}, vectorized

    def forward(self, obs, deterministic: bool = False):
        """SB3's action step; it keeps (frames, features) for the rollout buffer."""
        if self.uses_images and FEATURES_KEY not in obs:
            obs = {**obs, FEATURES_KEY: self.image_features(obs["image"])}
            self.last_image_features = (obs["image"], obs[FEATURES_KEY])
        arms = self._arms(obs)
        if arms is None:
            return super().forward(obs, deterministic)
        latent_pi, latent_vf = self.mlp_extractor(self.extract_features(obs), arms)
        distribution = self._arm_distribution(latent_pi, arms)
        actions = distribution.get_actions(deterministic=deterministic)
        return actions, self.value_net(latent_vf), distribution.log_prob(actions)

    def evaluate_actions(self, obs, actions: th.Tensor):
        arms = self._arms(obs)
        if arms is None:
            return super().evaluate_actions(obs, actions)
        latent_pi, latent_vf = self.mlp_extractor(self.extract_features(obs), arms)
        distribution = self._arm_distribution(latent_pi, arms)
        return self.value_net(latent_vf), distribution.log_prob(actions), distribution.entropy()

    def _arms(self, obs) -> th.Tensor | None:
        """Each sample's arm (B,) on several arms; None on one."""
        return obs[ARM_KEY].long().view(-1) if self.options.more_graphs else None

    def _arm_distribution(self, latent_pi: th.Tensor, arms: th.Tensor) -> MaskedDiagGaussian:
        mask = self.mlp_extractor.arm_masks[arms]
        return self.action_dist.proba_distribution(self.action_net(latent_pi), self.log_std, mask)

    def extract_features(self, obs, features_extractor=None) -> th.Tensor:
        obs = dict(obs)
        images = obs.pop("image", None)
        if self.uses_images and FEATURES_KEY not in obs:
            obs[FEATURES_KEY] = self.image_features(images)
        return (features_extractor or self.features_extractor)(obs)

    # ActorCriticPolicy's get_distribution and predict_values call BaseModel.extract_features
    # directly, past the override above; these two route them through it.
    def get_distribution(self, obs) -> Distribution:
        arms = self._arms(obs)
        latent_pi = self.mlp_extractor.forward_actor(self.extract_features(obs), arms)
        if arms is None:
            return self._get_action_dist_from_latent(latent_pi)
        return self._arm_distribution(latent_pi, arms)

    def predict_values(self, obs) -> th.Tensor:
        features = self.extract_features(obs)
        return self.value_net(self.mlp_extractor.forward_critic(features, self._arms(obs)))

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(self.options.kwargs())
        return data
