"""A rollout buffer whose minibatches carry the image features of its frames, not the frames."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch as th
from stable_baselines3.common.buffers import DictRolloutBuffer
from stable_baselines3.common.type_aliases import DictRolloutBufferSamples

from models.input_models import FEATURES_KEY


class ImageFeatureRolloutBuffer(DictRolloutBuffer):
    """DictRolloutBuffer whose minibatches carry ``FEATURES_KEY`` instead of ``image``.

    The encoder is fixed during PPO's epochs, so its features of the rollout's frames are
    computed once (``EncoderPPO.train`` hands them over with ``use_features``, in the flattened
    order of ``frames_and_labels``) and every minibatch of every epoch reuses them. The uint8
    frames stay in ``observations["image"]`` for the encoder's own training.

    ``feature_source`` (set by EncoderPPO): the (frames, features) of the policy's last action
    step. ``add`` keeps the features of the frames it stores, so that ``collected_features``
    hands PPO those of collection instead of computing them again.
    """

    feature_source: Callable[[], tuple[th.Tensor, th.Tensor] | None] | None = None

    def reset(self) -> None:
        super().reset()
        self._features: th.Tensor | None = None
        self._collected: th.Tensor | None = None
        self._complete = True  # every step added so far came with its frames' features

    def add(self, obs: dict[str, np.ndarray], *args, **kwargs) -> None:
        source = self.feature_source() if self.feature_source is not None else None
        if source is not None and th.equal(source[0].cpu(), th.as_tensor(obs["image"])):
            features = source[1]
            if self._collected is None:
                shape = (self.buffer_size, self.n_envs, features.shape[-1])
                self._collected = th.zeros(shape, device=self.device)
            self._collected[self.pos] = features
        else:  # another forward pass came between: compute them all at the end
            self._complete = False
        super().add(obs, *args, **kwargs)

    def collected_features(self) -> th.Tensor | None:
        """The features of every stored frame, from collection, in the order of
        ``frames_and_labels``; None unless every step had them."""
        if not (self.full and self._complete and self._collected is not None):
            return None
        return self._collected.transpose(0, 1).reshape(-1, self._collected.shape[-1])

    def use_features(self, features: th.Tensor) -> None:
        """The image features of ``frames_and_labels()``' frames, for this rollout's epochs."""
        self._features = features

    def _get_samples(self, batch_inds, env=None) -> DictRolloutBufferSamples:
        if self._features is None:
            return super()._get_samples(batch_inds, env)
        frames = self.observations.pop("image")  # not copied into every minibatch
        try:
            samples = super()._get_samples(batch_inds, env)
        finally:
            self.observations["image"] = frames
        observations = {**samples.observations, FEATURES_KEY: self._features[batch_inds]}
        return samples._replace(observations=observations)

    def frames_and_labels(self, labels: str = "target") -> tuple[th.Tensor, th.Tensor]:
        """All stored frames with the observation ``labels`` of the same steps (the encoder
        objective's labels), flattened over steps and envs."""
        images, values = self.observations["image"], self.observations[labels]
        if not self.generator_ready:
            images, values = self.swap_and_flatten(images), self.swap_and_flatten(values)
        return th.as_tensor(images), th.as_tensor(values).flatten(1)
