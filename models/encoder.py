"""The image encoder F_encoder (paper III-C) and its separate supervised training."""

from __future__ import annotations

import torch as th
from torch import nn
from torch.nn import functional as F

from models.objectives import DEFAULT_OBJECTIVE, Objective, objective
from models.variants import IMAGE_SIZE, PIXEL_MEAN, PIXEL_STD

IMAGE_FEATURES = 128  # m, the image feature vector's size
LOSS_FUNCTIONS = {"mse": F.mse_loss}
OUTPUT_FUNCTIONS = {"tanh": th.tanh, "linear": lambda x: x}


class ImageEncoder(nn.Module):
    """100x100 grey uint8 image -> 128 image features (the trunk); a head predicts what its
    objective names (``models.objectives``; by default the normalised target).

    Two conv blocks (5x5, stride 1; 6 then 16 filters; 2x2 max-pool, ReLU), flatten to 7744,
    FC1 (7744 -> m) + ReLU gives the features. The head FC(m -> 84) + ReLU, FC(84 -> size) +
    the objective's output (tanh for the target) serves only the encoder's own loss. Pixels are
    normalised inside: ``(x / 255 - pixel_mean) / pixel_std`` (defaults: the authors' 2D
    statistics). Max-pooling runs before the ReLU (they commute), on a quarter of the
    activations. Weights are orthogonal with gain sqrt(2), biases 0.
    """

    def __init__(
        self,
        image_size: int = IMAGE_SIZE[0],
        features: int = IMAGE_FEATURES,
        pixel_mean: float = PIXEL_MEAN,
        pixel_std: float = PIXEL_STD,
        objective_name: str = DEFAULT_OBJECTIVE,
    ) -> None:
        super().__init__()
        self.objective: Objective = objective(objective_name)
        self.conv1 = nn.Conv2d(1, 6, kernel_size=5)
        self.conv2 = nn.Conv2d(6, 16, kernel_size=5)
        side = ((image_size - 4) // 2 - 4) // 2
        self.fc1 = nn.Linear(16 * side * side, features)
        self.head_hidden = nn.Linear(features, 84)
        self.head_out = nn.Linear(84, self.objective.size)
        self.pixel_mean = pixel_mean
        self.pixel_std = pixel_std
        for layer in (self.conv1, self.conv2, self.fc1, self.head_hidden, self.head_out):
            nn.init.orthogonal_(layer.weight, gain=2**0.5)  # before the channels-last copy
            nn.init.zeros_(layer.bias)
        self.to(memory_format=th.channels_last)

    def features(self, images: th.Tensor) -> th.Tensor:
        """(B, 1, H, W) images with values in [0, 255] -> (B, m) image features."""
        x = (images.float() / 255.0 - self.pixel_mean) / self.pixel_std
        x = x.contiguous(memory_format=th.channels_last)
        pool = F.max_pool2d if th.is_grad_enabled() else _max_pool_2x2
        x = F.relu(pool(self.conv1(x), 2))
        x = F.relu(pool(self.conv2(x), 2))
        return F.relu(self.fc1(x.flatten(1)))

    def predict(self, images: th.Tensor) -> th.Tensor:
        """The head's prediction from the images (the normalised target (x, y) in [-1, 1]^2
        for the target objective)."""
        return self.head(self.features(images))

    def head(self, features: th.Tensor) -> th.Tensor:
        """The head's prediction from image features."""
        output = OUTPUT_FUNCTIONS[self.objective.output]
        return output(self.head_out(F.relu(self.head_hidden(features))))

    def loss(self, images: th.Tensor, labels: th.Tensor) -> th.Tensor:
        """The objective's loss of the prediction from the images against ``labels``."""
        return self.feature_loss(self.features(images), labels)

    def feature_loss(self, features: th.Tensor, labels: th.Tensor) -> th.Tensor:
        """The same from the images' features."""
        return LOSS_FUNCTIONS[self.objective.loss](self.head(features), labels.float())

    forward = features


def _max_pool_2x2(x: th.Tensor, kernel_size: int = 2) -> th.Tensor:
    """2x2 max-pooling, stride 2, as the maximum of four strided views (even sizes only).

    On the CPU this is faster than F.max_pool2d's forward on channels-last tensors; its
    autograd backward is slower, so training keeps F.max_pool2d (BENCHMARKS.md).
    """
    assert kernel_size == 2 and x.shape[-1] % 2 == 0 and x.shape[-2] % 2 == 0
    top = th.maximum(x[..., 0::2, 0::2], x[..., 0::2, 1::2])
    return th.maximum(top, th.maximum(x[..., 1::2, 0::2], x[..., 1::2, 1::2]))


class EncoderTrainer:
    """The encoder's own optimiser and its epochs over the frames of one rollout (paper III-D)."""

    def __init__(self, encoder: ImageEncoder, lr: float, epochs: int, batch_size: int) -> None:
        self.encoder = encoder
        self.optimizer = th.optim.Adam(encoder.parameters(), lr=lr)
        self.epochs = epochs
        self.batch_size = batch_size

    def fit(self, images: th.Tensor, labels: th.Tensor) -> float:
        """Train on (images, the objective's labels); return the mean minibatch loss of the
        last epoch (in-sample: over frames it was just fitted to)."""
        n = len(images)
        for _ in range(self.epochs):
            order = th.randperm(n)
            total = 0.0
            for start in range(0, n, self.batch_size):
                batch = order[start : start + self.batch_size]
                loss = self.encoder.loss(images[batch], labels[batch])
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
                total += loss.item() * len(batch)
        return total / n
