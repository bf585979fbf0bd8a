"""Can the image encoder learn a task's target from its frames? A check before a long run.

    python -m training.encoder_probe --env iiwa [--stats 0.62/0.082,0/1] [--seeds 4]

Frames come from episodes of random actions (every 4th step, so the arm is in many poses).
For each pixel normalisation (``mean/std``; default: the task camera's) and each seed, the
encoder is fitted as in training (Adam, lr 2.5e-4, batches of 64, ``fits`` times 2 epochs) on
80 % of the frames and scored on the rest. A held-out MSE at or above that of predicting zero
means the encoder has not learned where the target is.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

import numpy as np
import torch as th

from diagrams import ReachEnv
from diagrams.config import TaskConfig, task_config
from models.encoder import EncoderTrainer, ImageEncoder
from training.config import EncoderConfig


def collect_frames(
    config: TaskConfig, episodes: int = 96, steps: int = 40, seed: int = 0
) -> tuple[th.Tensor, th.Tensor]:
    """(frames, normalised targets) every 4th step of ``episodes`` random-action episodes."""
    env = ReachEnv(config=config, camera=True)
    rng = np.random.default_rng(seed)
    frames, targets = [], []
    try:
        for episode in range(episodes):
            env.reset(seed=seed + episode)
            for step in range(steps):
                action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
                observation, _, terminated, truncated, _ = env.step(action)
                if step % 4 == 0:
                    frames.append(observation["image"])
                    targets.append(observation["target"])
                if terminated or truncated:
                    break
    finally:
        env.close()
    return th.as_tensor(np.stack(frames)), th.as_tensor(np.stack(targets))


@dataclass(frozen=True)
class ProbeResult:
    pixel_mean: float
    pixel_std: float
    seed: int
    train_losses: tuple[float, ...]  # after each fit
    held_out: float  # MSE on the held-out frames
    zero: float  # MSE of predicting zero there

    @property
    def learned(self) -> bool:
        return self.held_out < self.zero


def probe(
    frames: th.Tensor,
    targets: th.Tensor,
    pixel_mean: float,
    pixel_std: float,
    seed: int = 0,
    fits: int = 6,
) -> ProbeResult:
    """Fit a new encoder (seeded) on 80 % of the frames, ``fits`` times; score the rest."""
    split = int(0.8 * len(frames))
    th.manual_seed(seed)
    encoder = ImageEncoder(pixel_mean=pixel_mean, pixel_std=pixel_std)
    settings = EncoderConfig()
    trainer = EncoderTrainer(encoder, settings.lr, settings.epochs, settings.batch_size)
    losses = tuple(trainer.fit(frames[:split], targets[:split]) for _ in range(fits))
    with th.no_grad():
        held_out = float(encoder.loss(frames[split:], targets[split:]))
    zero = float((targets[split:].float() ** 2).mean())
    return ProbeResult(pixel_mean, pixel_std, seed, losses, held_out, zero)


def _stats(text: str) -> list[tuple[float, float]]:
    try:
        pairs = [tuple(float(x) for x in item.split("/")) for item in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected MEAN/STD[,MEAN/STD...]") from None
    if any(len(pair) != 2 or pair[1] <= 0 for pair in pairs):
        raise argparse.ArgumentTypeError(f"{text!r}: expected MEAN/STD pairs with STD > 0")
    return pairs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m training.encoder_probe", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--env", default="iiwa", help="a task name or a task file")
    parser.add_argument("--preset", default="paper", help="the task's env preset")
    parser.add_argument("--stats", type=_stats, help="MEAN/STD,... (default: the task's)")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=96)
    parser.add_argument("--fits", type=int, default=6)
    args = parser.parse_args(argv)
    try:
        config = task_config(args.env, args.preset)
    except (ValueError, FileNotFoundError) as error:
        parser.error(str(error))
    stats = args.stats or [(config.camera.pixel_mean, config.camera.pixel_std)]
    th.set_num_threads(1)
    frames, targets = collect_frames(config, args.episodes)
    print(f"{config.name}: {len(frames)} frames, held out {len(frames) - int(0.8 * len(frames))}")
    print("pixel mean/std | seed | train MSE after each fit | held-out MSE | predicting 0")
    for mean, std in stats:
        for seed in range(args.seeds):
            r = probe(frames, targets, mean, std, seed, args.fits)
            losses = ", ".join(f"{x:.3f}" for x in r.train_losses)
            mark = "" if r.learned else "  (not learned)"
            print(f"{mean:g}/{std:g} | {seed} | {losses} | {r.held_out:.3f} | {r.zero:.3f}{mark}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
