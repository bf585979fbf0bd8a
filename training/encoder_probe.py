"""Can the image encoder learn a task's target from its frames? A check before a long run.

    python -m training.encoder_probe --env iiwa [--stats 0.62/0.082,0/1] [--seeds 4]
    python -m training.encoder_probe --env iiwa --seeds 4 --frames scripted \
        --vary 'camera.view_half_width=1.0|1.67' --vary 'scene_sdfs=floor.sdf|floor_plain.sdf' \
        --csv probe.csv

Frames come from episodes of random actions, or of the scripted reach (``--frames scripted``:
the poses a competent policy passes through, the arm over its target at the end), every 4th
step. For each scene (``--vary KEY=A|B``: every combination of the task settings given, in
``--set``'s dialect), each pixel normalisation (``mean/std``; default: the task camera's) and
each seed (its own episodes and the encoder's initialisation), the encoder is fitted as in
training (Adam, lr 2.5e-4, batches of 64, ``fits`` times 2 epochs) on 80 % of the frames and
scored on the rest, whose targets it has not seen. A held-out MSE at or above that of
predicting zero means the encoder has not learned where the target is. Beside it, the error in
metres: over all held-out frames, per ring of target distance (four of equal width), in the
outer ring towards the image's +-x and +-y borders, and where the target lies within 10 px of
the image's border.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch as th

from diagrams import ReachEnv
from diagrams.camera import project
from diagrams.config import TaskConfig, parse_settings, replace_settings, task_config
from diagrams.scripted_reach import ScriptedReach, scripted_episode
from diagrams.task import ring_edges, ring_of
from models.encoder import EncoderTrainer, ImageEncoder
from training.settings.config import EncoderConfig

FRAME_SOURCES = ("random", "scripted")
BORDER_PX = 10  # a target nearer the image's border than this counts as "at the border"
RINGS = 4


def collect_frames(
    config: TaskConfig, episodes: int = 96, steps: int = 40, seed: int = 0, source: str = "random"
) -> tuple[th.Tensor, th.Tensor]:
    """(frames, normalised targets) every 4th step of ``episodes`` episodes (targets from
    ``seed``): of random actions (at most ``steps`` steps), or of the scripted reach."""
    if source not in FRAME_SOURCES:
        raise ValueError(f"unknown frame source {source!r}; valid: {', '.join(FRAME_SOURCES)}")
    env = ReachEnv(config=config, camera=True)
    rng = np.random.default_rng(seed)
    frames, targets = [], []

    def random_episode(episode: int):
        observation, _ = env.reset(seed=seed + episode)
        yield observation
        for _ in range(steps):
            action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
            observation, _, terminated, truncated, _ = env.step(action)
            yield observation
            if terminated or truncated:
                return

    try:
        scripted = ScriptedReach(env) if source == "scripted" else None
        for episode in range(episodes):
            if scripted is None:
                observations = random_episode(episode)
            else:
                observations = (o for o, _, _ in scripted_episode(env, scripted, seed + episode))
            for step, observation in enumerate(observations):
                if step % 4 == 1:  # the frames after the 1st, 5th, ... action
                    frames.append(observation["image"])
                    targets.append(observation["target"])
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
    predictions: np.ndarray  # the held-out frames' predicted normalised targets
    truth: np.ndarray  # and their true ones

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
    """Fit a new encoder (seeded) on the first 80 % of the frames, ``fits`` times; score the
    rest (later episodes: targets it has not seen)."""
    split = int(0.8 * len(frames))
    th.manual_seed(seed)
    encoder = ImageEncoder(pixel_mean=pixel_mean, pixel_std=pixel_std)
    settings = EncoderConfig()
    trainer = EncoderTrainer(encoder, settings.lr, settings.epochs, settings.batch_size)
    losses = tuple(trainer.fit(frames[:split], targets[:split]) for _ in range(fits))
    truth = targets[split:].float()
    with th.no_grad():
        predictions = encoder.predict(frames[split:])
    held_out = float(((predictions - truth) ** 2).mean())
    zero = float((truth**2).mean())
    return ProbeResult(
        pixel_mean, pixel_std, seed, losses, held_out, zero, predictions.numpy(), truth.numpy()
    )


def errors_in_metres(config: TaskConfig, result: ProbeResult) -> dict[str, float]:
    """The held-out error (m): mean, per ring of target distance, in the outer ring towards
    the image's +-x and +-y borders, and for targets within ``BORDER_PX`` of the border."""
    truth = result.truth * config.target_scale
    error = np.linalg.norm(result.predictions * config.target_scale - truth, axis=1)
    edges, ring = ring_edges(config, RINGS), ring_of(config, truth, RINGS)
    camera = config.camera
    pixels = np.array([project(camera, [x, y, 0.0]) for x, y in truth])
    size = np.array([camera.width_px, camera.height_px])
    margin = np.minimum(pixels, size - pixels).min(axis=1)
    outer = ring == RINGS - 1
    along_x = np.abs(truth[:, 0]) >= np.abs(truth[:, 1])

    def mean(mask: np.ndarray) -> float:
        return float(error[mask].mean()) if mask.any() else float("nan")

    row = {"error_m": float(error.mean())}
    for i in range(RINGS):
        row[f"ring{i + 1}_{edges[i]:.2f}_{edges[i + 1]:.2f}_m"] = mean(ring == i)
    row["outer_x_m"] = mean(outer & along_x)
    row["outer_y_m"] = mean(outer & ~along_x)
    row["border_m"] = mean(margin < BORDER_PX)
    return row


def _stats(text: str) -> list[tuple[float, float]]:
    try:
        pairs = [tuple(float(x) for x in item.split("/")) for item in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected MEAN/STD[,MEAN/STD...]") from None
    if any(len(pair) != 2 or pair[1] <= 0 for pair in pairs):
        raise argparse.ArgumentTypeError(f"{text!r}: expected MEAN/STD pairs with STD > 0")
    return pairs


def scenes(config: TaskConfig, vary: list[str]) -> list[tuple[dict[str, str], TaskConfig]]:
    """Every combination of ``vary``'s ``KEY=A|B`` alternatives: (the choice, the task)."""
    axes = []
    for item in vary:
        key, equals, values = item.partition("=")
        if not equals or not key or not values:
            raise ValueError(f"--vary {item!r}: expected KEY=A|B|...")
        axes.append([(key, value) for value in values.split("|")])
    combos = []
    for choice in itertools.product(*axes):
        settings = parse_settings(TaskConfig, [f"{k}={v}" for k, v in choice], flag="--vary")
        combos.append((dict(choice), replace_settings(config, settings)))
    return combos


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m training.encoder_probe",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--env", default="iiwa", help="a task name or a task file")
    parser.add_argument("--preset", default="paper", help="the task's env preset")
    parser.add_argument(
        "--stats", type=_stats, help="MEAN/STD,... (default: the task's)%(default).0s"
    )
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=96)
    parser.add_argument("--fits", type=int, default=6)
    parser.add_argument("--frames", choices=FRAME_SOURCES, default="random")
    parser.add_argument(
        "--vary", action="append", default=[], metavar="KEY=A|B", help="task settings to sweep"
    )
    parser.add_argument(
        "--csv",
        type=Path,
        help="write one row per scene, normalisation, seed (default: none)%(default).0s",
    )
    args = parser.parse_args(argv)
    try:
        combos = scenes(task_config(args.env, args.preset), args.vary)
    except (ValueError, FileNotFoundError) as error:
        parser.error(str(error))
    th.set_num_threads(1)
    rows = []
    print("scene | pixel mean/std | seed | train MSE after each fit | held-out MSE | "
          "predicting 0 | error (m) | outer ring (m)")  # fmt: skip
    for choice, config in combos:
        scene = ", ".join(f"{k}={v}" for k, v in choice.items()) or config.name
        stats = args.stats or [(config.camera.pixel_mean, config.camera.pixel_std)]
        for seed in range(args.seeds):
            frames, targets = collect_frames(
                config, args.episodes, seed=1000 * seed, source=args.frames
            )
            for mean, std in stats:
                r = probe(frames, targets, mean, std, seed, args.fits)
                metres = errors_in_metres(config, r)
                losses = ", ".join(f"{x:.3f}" for x in r.train_losses)
                mark = "" if r.learned else "  (not learned)"
                outer = next(v for k, v in metres.items() if k.startswith(f"ring{RINGS}_"))
                print(
                    f"{scene} | {mean:g}/{std:g} | {seed} | {losses} | {r.held_out:.3f} | "
                    f"{r.zero:.3f} | {metres['error_m']:.3f} | {outer:.3f}{mark}",
                    flush=True,
                )
                rows.append(
                    {**choice, "pixel_mean": mean, "pixel_std": std, "seed": seed,
                     "frames": len(frames), "held_out_mse": r.held_out, "zero_mse": r.zero,
                     **metres}
                )  # fmt: skip
    if args.csv is not None:
        import pandas as pd

        from training.files import atomic_path

        with atomic_path(args.csv) as tmp:
            pd.DataFrame(rows).to_csv(tmp, index=False, float_format="%.5g")
        print(f"wrote {args.csv}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
