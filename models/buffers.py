"""A rollout buffer that computes the image features of its frames once per rollout."""

from __future__ import annotations

from collections.abc import Callable

import torch as th
from stable_baselines3.common.buffers import DictRolloutBuffer
from stable_baselines3.common.type_aliases import DictRolloutBufferSamples


class ImageFeatureRolloutBuffer(DictRolloutBuffer):
    """DictRolloutBuffer whose minibatches carry ``image_features`` instead of ``image``.

    The encoder is fixed during PPO's epochs, so its features of the rollout's frames are
    computed once, by ``feature_fn`` (set it to the policy's ``image_features``), and every
    minibatch of every epoch reuses them. The uint8 frames stay in ``observations["image"]``
    for the encoder's own training.
    """

    feature_fn: Callable[[th.Tensor], th.Tensor] | None = None
    chunk = 128  # frames per encoder call: 0.15 ms a frame at 128, 0.36 ms at 1024 (cache)

    def reset(self) -> None:
        super().reset()
        self._features: th.Tensor | None = None

    def _get_samples(self, batch_inds, env=None) -> DictRolloutBufferSamples:
        if self.feature_fn is None or "image" not in self.observations:
            return super()._get_samples(batch_inds, env)
        if self._features is None:  # the buffer is flattened by now (see DictRolloutBuffer.get)
            frames = self.observations["image"]
            self._features = th.cat(
                [
                    self.feature_fn(self.to_torch(frames[i : i + self.chunk]))
                    for i in range(0, len(frames), self.chunk)
                ]
            )
        frames = self.observations.pop("image")  # not copied into every minibatch
        try:
            samples = super()._get_samples(batch_inds, env)
        finally:
            self.observations["image"] = frames
        observations = {**samples.observations, "image_features": self._features[batch_inds]}
        return samples._replace(observations=observations)

    def frames_and_targets(self) -> tuple[th.Tensor, th.Tensor]:
        """All stored (image, normalised target) pairs, flattened over steps and envs."""
        images, targets = self.observations["image"], self.observations["target"]
        if not self.generator_ready:
            images, targets = self.swap_and_flatten(images), self.swap_and_flatten(targets)
        return th.as_tensor(images), th.as_tensor(targets)
