"""Algorithm 1: PPO's epochs on each rollout and the encoder's supervised epochs on its frames."""

from __future__ import annotations

import dataclasses
import os
import time
import warnings
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv

from models import EncoderTrainer, ImageFeatureRolloutBuffer, ReachPolicy
from training.learning.console import say
from training.settings.config import EncoderConfig, PPOConfig, TrainConfig


@dataclass(frozen=True)
class DecayingLearningRate:
    """alpha_0 min(1, offset + progress_remaining): flat, then linear down to offset alpha_0.

    With offset 0.25 this is the paper's alpha_0 min(1, 5/4 - t/T).
    """

    initial: float
    offset: float

    def __call__(self, progress_remaining: float) -> float:
        # Clamped at the floor: the last rollout overshoots the budget (progress below 0).
        return self.initial * min(1.0, self.offset + max(progress_remaining, 0.0))


@contextmanager
def torch_threads(n: int):
    """PyTorch's intra-op threads set to ``n`` inside the block, restored after it."""
    previous = th.get_num_threads()
    th.set_num_threads(n)
    try:
        yield
    finally:
        th.set_num_threads(previous)


def idle_cores(window: float = 0.1) -> int:
    """The cores the machine's other processes leave idle (at least 1), from /proc/stat over
    ``window`` s of this process waiting: called before an update, while this training's env
    workers wait too. Every core where /proc/stat cannot be read (not Linux)."""
    cores = os.cpu_count() or 1

    def busy_and_total() -> tuple[int, int]:
        with open("/proc/stat") as f:  # "cpu user nice system idle iowait irq softirq steal"
            ticks = [int(t) for t in f.readline().split()[1:9]]
        return sum(ticks) - ticks[3] - ticks[4], sum(ticks)

    try:
        busy, total = busy_and_total()
        time.sleep(window)
        busy_after, total_after = busy_and_total()
    except (OSError, ValueError):
        return cores
    busy_cores = cores * (busy_after - busy) / max(total_after - total, 1)
    return max(1, min(cores, round(cores - busy_cores)))


class EncoderPPO(PPO):
    """PPO whose policy's image encoder is trained apart, on each rollout's frames.

    The encoder's update is ``encoder.epochs`` of Adam on its objective's loss (by default
    MSE(predicted, true normalised target); ``models.objectives``) over the rollout's frames:
    after PPO's epochs (Algorithm 1), which then use the features computed while collecting
    (the encoder is fixed until the rollout's end); or, with ``encoder.fit_before_ppo`` (the
    authors' code), before them, which then use the fitted encoder's features of the same
    frames. Without images (the full-state models) this is plain
    PPO.

    Threads: while the env workers step, inference runs on one PyTorch thread (spinning
    intra-op threads would take the workers' cores, BENCHMARKS.md); the updates, while the
    workers idle, run on ``update_threads`` (None: the cores other processes leave idle,
    measured before each update, ``idle_cores``).
    """

    def __init__(
        self,
        *args,
        encoder: EncoderConfig | None = None,
        update_threads: int | None = None,
        **kwargs,
    ) -> None:
        self.encoder = encoder or EncoderConfig()
        self.update_threads = update_threads  # None: measured at each update
        self.last_update_threads: int | None = None  # the last update's threads
        # The last update's encoder loss (its fit's last epoch; None before one) and its step.
        self.encoder_loss: float | None = None
        self.encoder_loss_step: int | None = None
        # The same on the rollout's frames before the encoder was fitted to them: most of its
        # targets are new to it, so this is the error the policy acted with.
        self.encoder_loss_before_fit: float | None = None
        # Whether the last fit left the encoder's weights not finite (its features are NaN).
        self.encoder_diverged = False
        # The step of the PPO update that left the policy's weights not finite (None: none did).
        self.policy_diverged_at: int | None = None
        kwargs.setdefault("rollout_buffer_class", ImageFeatureRolloutBuffer)
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        self.encoder_trainer = None
        if self.policy.encoder is not None:
            self.rollout_buffer.feature_source = lambda: self.policy.last_image_features
            self.encoder_trainer = EncoderTrainer(
                self.policy.encoder,
                lr=self.encoder.lr,
                epochs=self.encoder.epochs,
                batch_size=self.encoder.batch_size,
            )

    def learn(self, *args, **kwargs):
        with torch_threads(1):  # collection and evaluation: the env workers hold the cores
            return super().learn(*args, **kwargs)

    def collect_rollouts(self, *args, **kwargs) -> bool:
        # A diverged encoder or policy ends training (SB3's learn then ends it as usual)
        # before any callback or the policy runs on NaN weights or features.
        if self.encoder_diverged or self.policy_diverged_at is not None:
            return False
        return super().collect_rollouts(*args, **kwargs)

    def train(self) -> None:
        self.last_update_threads = threads = self.update_threads or idle_cores()
        self.logger.record("train/update_threads", threads)
        with torch_threads(threads):
            try:
                self._train()
            except ValueError:  # torch's Normal refuses the NaN means of a diverging update
                if self._policy_finite():
                    raise
        if not self._policy_finite():
            self.policy_diverged_at = self.num_timesteps

    def _policy_finite(self) -> bool:
        return all(bool(th.isfinite(w).all()) for w in self.policy.ppo_parameters())

    def _train(self) -> None:
        """PPO's epochs, and the encoder's fit before or after them."""
        if self.encoder_trainer is None:
            super().train()
            return
        labels = self.policy.encoder.objective.labels
        frames, targets = self.rollout_buffer.frames_and_labels(labels)
        frames, targets = frames.to(self.device), targets.to(self.device)
        features = self.rollout_buffer.collected_features()
        if features is None:
            features = self.policy.image_features(frames)
        with th.no_grad():
            before = self.policy.encoder.feature_loss(features, targets)
        self.encoder_loss_before_fit = float(before)
        self.logger.record("encoder/loss_before_fit", self.encoder_loss_before_fit)
        if self.encoder.fit_before_ppo:
            self._fit_encoder(frames, targets)
            if self.encoder_diverged:
                return  # no PPO on NaN features, and no more rollouts
            features = self.policy.image_features(frames)
        self.rollout_buffer.use_features(features)
        super().train()
        if not self.encoder.fit_before_ppo:
            self._fit_encoder(frames, targets)

    def _fit_encoder(self, frames: th.Tensor, targets: th.Tensor) -> None:
        self.encoder_loss = self.encoder_trainer.fit(frames, targets)
        self.encoder_loss_step = self.num_timesteps
        weights = self.policy.encoder.parameters()
        self.encoder_diverged = not all(bool(th.isfinite(w).all()) for w in weights)
        self.logger.record("encoder/loss", self.encoder_loss)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "encoder_trainer", "encoder"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        if self.encoder_trainer is not None:
            state_dicts.append("encoder_trainer.optimizer")
        return state_dicts, variables


def ppo_kwargs(ppo: PPOConfig) -> dict[str, Any]:
    """PPO's keyword arguments: ``ppo``'s fields, the schedule in place of the two lr fields."""
    kwargs = dataclasses.asdict(ppo)
    kwargs["learning_rate"] = DecayingLearningRate(
        kwargs.pop("learning_rate"), kwargs.pop("lr_offset")
    )
    return kwargs


def build_model(config: TrainConfig, env: VecEnv) -> EncoderPPO:
    """A new EncoderPPO for ``config`` on ``env``: PPO's settings passed by their own names."""
    graph, *more_graphs = env.get_attr("kinematic_graph", list(range(len(config.tasks))))
    batch, rollout = config.ppo.batch_size, config.rollout
    with warnings.catch_warnings():
        # SB3 says so in four lines of its own; one is enough.
        warnings.filterwarnings("ignore", message="You have specified a mini-batch size")
        model = EncoderPPO(
            ReachPolicy,
            env,
            **ppo_kwargs(config.ppo),
            policy_kwargs=config.policy_kwargs(graph, tuple(more_graphs)),
            encoder=config.encoder,
            update_threads=config.update_threads,
            seed=config.seed,
            device=config.device,
        )
    if rollout % batch:
        say(
            f"note: minibatches of {batch} do not divide the rollout of {rollout}: each epoch "
            f"ends with one of {rollout % batch} (a batch_size dividing {rollout} avoids it)"
        )
    return model
