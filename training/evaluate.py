"""Evaluate a trained policy in closed loop in Drake; export trajectories, video, Meshcat.

    python -m training.evaluate RUN_DIR --episodes 100 [--export [traj.parquet]]
        [--video [out.mp4]] [--meshcat] [--model best|final|latest|STEP] [--seed 0]
        [--sample-actions]

A bare --export or --video, or a bare file name, writes into the run folder.

The Parquet schema is documented in docs/trajectories.md.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa

from training.runs.folder import is_step

if TYPE_CHECKING:
    from pydrake.geometry import Meshcat

    from diagrams.closed_loop import ClosedLoop, Episode
    from diagrams.shifts import Shift
    from training.learning.checkpoints import TrainedPolicy
    from training.settings.config import TrainConfig

PROG = "python -m training.evaluate"
VIDEO_SIZE = 400  # px: each 100x100 view scaled up 4x, nearest neighbour


class EncodedTarget:
    """A state policy acting on an image model's estimate of the target instead of the truth:
    how much of an image model's gap the encoder's error alone explains."""

    def __init__(self, policy: TrainedPolicy, encoder: TrainedPolicy) -> None:
        self.policy, self.encoder = policy, encoder

    def __call__(self, observation: dict) -> np.ndarray:
        seen = {
            "joint_state": observation["joint_state"],
            "target": self.predict_target(observation),
        }
        return self.policy(seen)

    @property
    def estimates_target(self) -> bool:
        return self.encoder.estimates_target

    def predict_target(self, observation: dict) -> np.ndarray:
        return self.encoder.predict_target(observation)


class ShiftedView:
    """A policy that sees the camera's images as a visual shift's camera would give them
    (``diagrams.shifts``); the encoder's estimate is of the same shifted image."""

    def __init__(self, policy, shift: Shift, seed: int) -> None:
        self.policy, self.shift = policy, shift
        # Its own stream: the noise never moves the targets, which ``seed`` draws too.
        self.rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))
        # The last camera frame, its shifted image, and which of the action step and the
        # encoder's estimate have seen it.
        self._frame: np.ndarray | None = None
        self._shifted: np.ndarray | None = None
        self._used: set[str] = set()

    def _seen(self, observation: dict, user: str) -> dict:
        """The shifted image, drawn once per camera frame: the action step and the encoder's
        estimate of one control step see the same noise, the next step new noise."""
        grey = observation["image"]
        if self._frame is None or user in self._used or not np.array_equal(self._frame, grey):
            self._frame, self._used = grey.copy(), set()
            self._shifted = self.shift.image(grey, self.rng)
        self._used.add(user)
        return {**observation, "image": self._shifted}

    def __call__(self, observation: dict) -> np.ndarray:
        return self.policy(self._seen(observation, "action"))

    @property
    def estimates_target(self) -> bool:
        return self.policy.estimates_target

    def predict_target(self, observation: dict) -> np.ndarray:
        return self.policy.predict_target(self._seen(observation, "target"))


def _model_choice(text: str) -> str:
    if text in ("best", "final", "latest") or is_step(text):
        return text
    raise argparse.ArgumentTypeError(f"{text!r}: expected best, final, latest or a step")


def video_frame(colour: np.ndarray, grey: np.ndarray | None) -> np.ndarray:
    """The colour view and the policy's grey view side by side, scaled up to VIDEO_SIZE."""
    views = [colour] + ([np.repeat(grey, 3, axis=-1)] if grey is not None else [])
    scale = VIDEO_SIZE // colour.shape[0]
    return np.concatenate([v.repeat(scale, 0).repeat(scale, 1) for v in views], axis=1)


def trajectory_table(episodes: list[Episode]) -> pa.Table:
    """One row per step; see docs/trajectories.md."""

    def vectors(name: str, width: int) -> pa.Array:
        values = np.concatenate([getattr(e, name) for e in episodes]).astype(np.float64)
        return pa.FixedSizeListArray.from_arrays(pa.array(values.ravel()), width)

    n = episodes[0].q.shape[1]
    columns = {
        "episode": pa.array(
            np.concatenate([np.full(e.length, i) for i, e in enumerate(episodes)]), pa.int32()
        ),
        "step": pa.array(np.concatenate([np.arange(e.length) for e in episodes]), pa.int32()),
        "time": pa.array(np.concatenate([e.time for e in episodes])),
        "q": vectors("q", n),
        "qdot": vectors("qdot", n),
        "end_effector": vectors("end_effector", 3),
        "target": vectors("target", 3),
        "action": vectors("action", n),
        "reward": pa.array(np.concatenate([e.reward for e in episodes])),
        "distance": pa.array(np.concatenate([e.distance for e in episodes])),
    }
    if episodes[0].predicted_target is not None:
        columns["predicted_target"] = vectors("predicted_target", 2)
    else:
        columns["predicted_target"] = pa.nulls(len(columns["step"]), pa.list_(pa.float64(), 2))
    return pa.table(columns)


def encoder_error(episode: Episode, target_scale: float) -> float:
    """The encoder's mean error (m) over an episode's frames: its estimate against the truth."""
    truth = episode.target[:, :2]
    return float(np.linalg.norm(episode.predicted_target * target_scale - truth, axis=1).mean())


def per_target(episodes: list[Episode], target_scale: float, bins: int = 4) -> list[dict]:
    """Success, return and (for image models) the encoder's error by the target's distance from
    the base: up to ``bins`` groups of episodes of about equal size, at least two each, nearest
    first."""
    radius = np.array([np.linalg.norm(e.target[0, :2]) for e in episodes])
    rows = []
    groups = max(min(bins, len(episodes) // 2), 1)
    for group in np.array_split(np.argsort(radius, kind="stable"), groups):
        chosen = [episodes[i] for i in group]
        row = {
            "radius_from": float(radius[group].min()),
            "radius_to": float(radius[group].max()),
            "episodes": len(chosen),
            "success_rate": float(np.mean([e.success for e in chosen])),
            "mean_return": float(np.mean([e.episode_return for e in chosen])),
        }
        if chosen[0].predicted_target is not None:
            row["encoder_error_m"] = float(
                np.mean([encoder_error(e, target_scale) for e in chosen])
            )
        rows.append(row)
    return rows


@dataclasses.dataclass(frozen=True)
class PolicyLoop:
    """A run's trained policy in closed loop (``policy_loop``), and what it was built from."""

    loop: ClosedLoop
    policy: TrainedPolicy  # the trained policy the loop drives (before any wrapper)
    config: TrainConfig  # the run's, on the arm the policy acts on
    model: Path  # the model file
    step: int  # its training step
    sees: bool  # whether it sees the camera (an image model, or one driven by an encoder)
    meshcat: Meshcat | None  # the Meshcat it plays in, if asked for


def policy_loop(
    run_dir: Path,
    which: str = "best",
    seed: int = 0,
    target_from: Path | None = None,
    target_model: str = "best",
    env: str | None = None,
    shift: Shift | None = None,
    record_frames: bool = False,
    meshcat: bool = False,
    sample_actions: bool = False,
) -> PolicyLoop:
    """``run_dir``'s ``which`` model as a ClosedLoop, with ``evaluate``'s options (the same
    meaning); ``record_frames`` keeps each episode's frames, for a video. Meshcat starts once
    every option has been checked and the model loaded.

    Imports torch._dynamo first: with a CUDA build of torch, importing triton after VTK has
    rendered crashes the process, and the policy's loading may import it.
    """
    import torch._dynamo  # noqa: F401

    from diagrams import build_reach_diagram
    from diagrams.closed_loop import ClosedLoop
    from diagrams.config import task_config
    from models import variant
    from training.learning.checkpoints import TrainedPolicy, load_policy, model_path
    from training.runs.folder import RunFolder, same_arm
    from training.settings.config import ENV_PRESET

    run = RunFolder(run_dir)
    config = run.config
    other_arm = False
    if env is None and config.more_tasks:
        print(f"on {config.task.name}, the first of its arms {config.arms} (--env: another)")
    if env is not None:
        if target_from is not None:
            raise ValueError("--env and --target-from: one at a time")
        task = task_config(env, ENV_PRESET[config.preset])
        other_arm = not same_arm(config.task, task)
        config = dataclasses.replace(config, env=str(env), task=task, more_tasks=())
    images = variant(config.model).uses_images
    path = model_path(run, which)
    reach = build_reach_diagram(config.task, camera=False)
    spec = reach.observation_spec(images)
    policy, step = load_policy(
        path, config, spec.observation_space(), spec.action_space(), reach.graph,
        other_arm=other_arm,
    )  # fmt: skip
    print(f"model: {path} (step {step:,})", flush=True)
    policy = trained = TrainedPolicy(policy, deterministic=not sample_actions)
    task = config.task
    if target_from is not None:
        source = RunFolder(target_from)
        if images or not variant(source.config.model).uses_images:
            raise ValueError(
                f"--target-from drives a state model ({run_dir} is {config.model}) with an "
                f"image model's encoder ({target_from} is {source.config.model})"
            )
        task = source.config.task  # the scene its encoder learned, the state run's task else
        if config.task.replace(camera=task.camera) != task:
            raise ValueError(f"{target_from} was trained on another task than {run_dir}")
        source_spec = reach.observation_spec(images=True)
        encoder_path = model_path(source, target_model)
        encoder, encoder_step = load_policy(
            encoder_path, source.config, source_spec.observation_space(),
            source_spec.action_space(), reach.graph,
        )  # fmt: skip
        print(f"target from the encoder of {encoder_path} (step {encoder_step:,})", flush=True)
        policy = EncodedTarget(policy, TrainedPolicy(encoder))
        if not policy.estimates_target:
            raise ValueError(f"{target_from}'s encoder does not predict the target")
    sees = images or target_from is not None
    if shift is not None:
        if not sees:
            raise ValueError(f"{run_dir} is a state model ({config.model}): it sees no images")
        task = shift.scene(task)
        policy = ShiftedView(policy, shift, seed)
    visualizer = None
    if meshcat:
        from pydrake.geometry import StartMeshcat

        visualizer = StartMeshcat()
    loop = ClosedLoop(
        task,
        policy,
        camera=sees,
        predict_target=policy.predict_target if sees and policy.estimates_target else None,
        record_frames=record_frames,
        meshcat=visualizer,
    )
    return PolicyLoop(loop, trained, config, path, step, sees, visualizer)


def evaluate(
    run_dir: Path,
    episodes: int,
    which: str = "best",
    seed: int = 0,
    export: Path | None = None,
    video: Path | None = None,
    video_episodes: int = 5,
    meshcat: bool = False,
    progress: bool = True,
    target_from: Path | None = None,
    target_model: str = "best",
    env: str | None = None,
    shift: Shift | None = None,
    sample_actions: bool = False,
) -> dict:
    """Run ``episodes`` closed-loop episodes of ``run_dir``'s policy (``which`` model); with
    ``target_from``, a state policy acts on that image run's encoder's estimate of the target;
    with ``env`` (a task or a task file), on that arm instead of its own: zero-shot; with
    ``shift``, an image policy sees its scene under that visual shift (the same targets); with
    ``sample_actions``, each action is drawn from the policy's Gaussian (seeded by ``seed``), as
    in training, instead of being its mean."""
    import imageio.v2 as imageio
    import pyarrow.parquet as pq
    import torch as th
    from tqdm import tqdm

    from diagrams.task import sample_target
    from training.files import atomic_path
    from training.learning.algorithm import torch_threads

    built = policy_loop(
        run_dir,
        which,
        seed,
        target_from=target_from,
        target_model=target_model,
        env=env,
        shift=shift,
        record_frames=video is not None,
        meshcat=meshcat,
        sample_actions=sample_actions,
    )
    loop, config, path, step, sees = built.loop, built.config, built.model, built.step, built.sees
    visualizer = built.meshcat
    rng = np.random.default_rng(seed)
    if sample_actions:
        th.manual_seed(seed)  # SB3 samples actions from torch's global generator
    results = []
    with contextlib.ExitStack() as files:
        # One sample at a time: a second thread spins, doubling the CPU time (BENCHMARKS.md).
        files.enter_context(torch_threads(1))
        # Opened first, so that an unwritable destination fails before any episode runs.
        export_tmp = files.enter_context(atomic_path(export)) if export is not None else None
        writer = None
        if video is not None:
            fps = round(1 / loop.config.control_period)
            video_tmp = files.enter_context(atomic_path(video))
            # Frame by frame: the whole video never sits in memory (5 episodes: about 1.4 GB).
            writer = files.enter_context(imageio.get_writer(video_tmp, format="FFMPEG", fps=fps))
        for i in tqdm(range(episodes), desc="episodes", disable=not progress, unit="episode"):
            if visualizer is not None:
                visualizer.StartRecording()
            episode = loop.run(sample_target(loop.config, rng))
            if writer is not None and i < video_episodes:
                greys = episode.grey_frames or [None] * len(episode.frames)
                for colour, grey in zip(episode.frames, greys, strict=True):
                    writer.append_data(video_frame(colour, grey))
            results.append(dataclasses.replace(episode, frames=None, grey_frames=None))
            if visualizer is not None:
                visualizer.StopRecording()
                visualizer.PublishRecording()
        if export_tmp is not None:
            pq.write_table(trajectory_table(results), export_tmp)
    summary = {
        "task": config.task.name,
        "shift": None if shift is None else shift.name,
        "episodes": episodes,
        "model": str(path),
        "step": step,
        "actions": "sampled" if sample_actions else "mean",
        "mean_return": float(np.mean([e.episode_return for e in results])),
        "std_return": float(np.std([e.episode_return for e in results])),
        "success_rate": float(np.mean([e.success for e in results])),
        "mean_length": float(np.mean([e.length for e in results])),
        "per_target": per_target(results, config.task.target_scale),
    }
    if sees:
        errors = [encoder_error(e, config.task.target_scale) for e in results]
        summary["encoder_error_m"] = float(np.mean(errors))
    if visualizer is not None:
        summary["meshcat"] = visualizer.web_url()
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--episodes", type=int, default=100, help="episodes to run")
    parser.add_argument(
        "--model", type=_model_choice, default="best",
        help="best, final, latest (checkpoint) or the step of a checkpoint, e.g. 450560",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, help="seeds the episodes' targets")
    parser.add_argument(
        "--export", type=Path, nargs="?", const=Path("trajectories.parquet"),
        help="trajectories as Parquet (a bare --export: RUN_DIR/trajectories.parquet; "
        "default: none)%(default).0s",
    )  # fmt: skip
    parser.add_argument(
        "--video", type=Path, nargs="?", const=Path("episodes.mp4"),
        help="colour and policy views of the first episodes, mp4 (bare: RUN_DIR/episodes.mp4; "
        "default: none)%(default).0s",
    )  # fmt: skip
    parser.add_argument("--video-episodes", type=int, default=5, help="episodes in the video")
    parser.add_argument("--meshcat", action="store_true", help="play the episodes in Meshcat")
    parser.add_argument(
        "--target-from", type=Path, metavar="IMAGE_RUN",
        help="a state model acts on IMAGE_RUN's encoder's estimate of the target, not the truth "
        "(default: the truth)%(default).0s",
    )  # fmt: skip
    parser.add_argument(
        "--target-model", type=_model_choice, default="best", help="IMAGE_RUN's model"
    )
    parser.add_argument(
        "--env", metavar="TASK",
        help="act on another arm than the run's, zero-shot: a task or a task file (the "
        "*-any-arm models only; default: the run's own task)%(default).0s",
    )  # fmt: skip
    parser.add_argument(
        "--sample-actions", action="store_true",
        help="draw each action from the policy's Gaussian, as in training, seeded by --seed "
        "(default: its mean, as the evaluations during training)%(default).0s",
    )  # fmt: skip
    args = parser.parse_args(argv)
    for name in ("export", "video"):  # relative names go into the run folder
        path = getattr(args, name)
        if path is not None and not path.is_absolute() and path.parent == Path("."):
            setattr(args, name, args.run_dir / path)
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    if not args.run_dir.is_dir():  # before evaluate's imports: a mistyped path says so at once
        print(f"error: run folder {args.run_dir} does not exist", file=sys.stderr)
        return 2
    try:
        summary = evaluate(
            args.run_dir,
            args.episodes,
            args.model,
            args.seed,
            args.export,
            args.video,
            args.video_episodes,
            args.meshcat,
            target_from=args.target_from,
            target_model=args.target_model,
            env=args.env,
            sample_actions=args.sample_actions,
        )
    except (ValueError, OSError) as error:  # OSError: e.g. an --export path that cannot be
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(
        f"{summary['task']}, {summary['episodes']} episodes"
        + (", sampled actions" if summary["actions"] == "sampled" else "")
        + f": return {summary['mean_return']:.1f} +- {summary['std_return']:.1f}, "
        f"success {summary['success_rate']:.0%}, length {summary['mean_length']:.1f}"
        + (
            f", encoder error {summary['encoder_error_m']:.3f} m"
            if "encoder_error_m" in summary
            else ""
        )
    )
    print(_per_target_table(summary["per_target"]))
    if args.export:
        print(f"trajectories: {args.export} (schema: docs/trajectories.md)")
    if args.video:
        print(f"video: {args.video}")
    if "meshcat" in summary:
        print(f"Meshcat: {summary['meshcat']} (Enter to quit)")
        if sys.stdin.isatty():
            input()
    return 0


def _per_target_table(rows: list[dict]) -> str:
    encoder = "encoder_error_m" in rows[0]
    lines = [
        "target distance from the base (m) | episodes | success | mean return"
        + (" | encoder error (m)" if encoder else "")
    ]
    for row in rows:
        line = (
            f"{row['radius_from']:.2f}-{row['radius_to']:.2f} | {row['episodes']} | "
            f"{row['success_rate']:.0%} | {row['mean_return']:.1f}"
        )
        lines.append(line + (f" | {row['encoder_error_m']:.3f}" if encoder else ""))
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
