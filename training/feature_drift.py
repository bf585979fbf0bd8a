"""How far an image model's features move from one saved model of a run to the next, and what
each model scores: does a late fall come from the policy, or from the features moving under it?

    python -m training.feature_drift RUN [--models all|best,final,latest,STEP,...] [--frames 24]
        [--episodes 20] [--seed 0] [--out CSV]

The models: the run's checkpoints, best and final models in step order (``--models`` names some
of them). One fixed set of frames serves them all: the scripted reach's in the run's scene, every
4th step of ``--frames`` episodes (``training.encoder_probe``'s frames; targets from ``--seed``).
Per model:
- the encoder's error on those frames (m), over all and in the outer ring of target distance
  (if its objective is the target);
- how far its 128 features of those frames moved from the previous model's and from the first
  model's: the relative change ||F - F0|| / ||F0|| over all frames' features (Frobenius), and
  the mean over frames of the cosine similarity of a frame's two feature vectors;
- with ``--episodes`` N > 0, its closed-loop success and mean return on N targets drawn from
  ``--seed`` (``training.evaluate``: the same targets for every model).

Writes the table to CSV (default RUN/feature_drift.csv) after each model, and prints it. A rerun
keeps the closed-loop scores of that file's rows made with the same model file, step, episodes
and seed (an evaluation is deterministic), and runs only the others' evaluations; until a kept
row's model is reached, the file holds that row as it was.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from training.files import earlier_rows, made_with, write_text_atomic

PROG = "python -m training.feature_drift"
RINGS = 4
SCORES = ("success_rate", "mean_return")
SAME = ("model_file", "step", "episodes", "seed")  # what a kept score must match


def saved_models(run, names: list[str] | None) -> list[tuple[str, Path, int]]:
    """(name, model zip, step) of the run's checkpoints, best and final models, in step order;
    with ``names`` (``best``, ``final``, ``latest`` or a checkpoint's step), those only."""
    from training.learning.checkpoints import model_path, model_step

    if names is None:
        names = [str(step) for step, _ in run.checkpoints()]
        names += [which for which in ("best", "final") if run.model_file(which).exists()]
    models = []
    for name in names:
        path = model_path(run, name)
        models.append((name, path, model_step(path)))
    paths = [path.resolve() for _, path, _ in models]
    if len(set(paths)) < len(paths):
        raise ValueError(f"--models names a model twice: {', '.join(names)}")
    if not models:
        raise FileNotFoundError(f"{run.path} has no saved model")
    return sorted(models, key=lambda model: (model[2], model[0]))


def change(before: np.ndarray, after: np.ndarray) -> tuple[float, float]:
    """(||after - before|| / ||before|| (NaN if ``before`` is all 0), mean cosine similarity of
    each frame's two feature vectors; a frame whose features are all 0 in either counts as 0)."""
    scale = np.linalg.norm(before)
    relative = np.linalg.norm(after - before) / scale if scale > 0 else np.nan
    norms = np.linalg.norm(before, axis=1) * np.linalg.norm(after, axis=1)
    dots = (before * after).sum(axis=1)
    cosine = np.divide(dots, norms, out=np.zeros_like(dots), where=norms > 0)
    return float(relative), float(cosine.mean())


def drift(
    run_dir: Path, names: list[str] | None, frame_episodes: int, episodes: int, seed: int, out: Path
) -> pd.DataFrame:
    """The table of the module's docstring, written to ``out`` after each model."""
    import torch as th
    import torch._dynamo  # before any rendering (the frames'): see training.evaluate

    from diagrams import build_reach_diagram
    from diagrams.task import ring_of
    from models import variant
    from training.encoder_probe import collect_frames
    from training.evaluate import evaluate
    from training.learning.algorithm import torch_threads
    from training.learning.checkpoints import TrainedPolicy, load_policy
    from training.runs.folder import RunFolder

    run = RunFolder(run_dir)
    config = run.config
    if not variant(config.model).uses_images:
        raise ValueError(f"{run_dir} is a state model ({config.model}): it has no encoder")
    models = saved_models(run, names)
    print(f"{len(models)} models; frames of {frame_episodes} scripted reaches", flush=True)
    frames, targets = collect_frames(config.task, frame_episodes, seed=seed, source="scripted")
    truth = targets.numpy() * config.task.target_scale
    outer = ring_of(config.task, truth, RINGS) == RINGS - 1
    reach = build_reach_diagram(config.task, camera=False)
    spec = reach.observation_spec(images=True)
    spaces = spec.observation_space(), spec.action_space(), reach.graph
    kept = earlier_rows(out, ("model",), (*SAME, *SCORES))
    rows, first, previous = [], None, None
    for name, path, step in models:
        policy, _ = load_policy(path, config, *spaces)
        with torch_threads(1), th.no_grad():
            features = policy.image_features(frames)
            estimate = policy.encoder.head(features).numpy() * config.task.target_scale
        features = features.numpy()
        row = {"model": name, "model_file": str(path), "step": step}
        row.update(frame_episodes=frame_episodes, frames=len(frames), episodes=episodes, seed=seed)
        if TrainedPolicy(policy).estimates_target:  # its head predicts the target
            error = np.linalg.norm(estimate - truth, axis=1)
            row["encoder_error_m"] = float(error.mean())
            row["outer_ring_error_m"] = float(error[outer].mean()) if outer.any() else np.nan
        first = features if first is None else first
        for against, before in (("previous", previous), ("first", first)):
            moved, cosine = change(before, features) if before is not None else (np.nan, np.nan)
            row[f"change_from_{against}"], row[f"cosine_to_{against}"] = moved, cosine
        previous = features
        earlier = kept.get((name,))
        if episodes > 0 and earlier is not None and made_with(earlier, {k: row[k] for k in SAME}):
            row.update({key: earlier[key] for key in SCORES})
            print(f"{name}: scores kept from {out.name}")
        elif episodes > 0:
            summary = evaluate(run.path, episodes, name, seed, progress=False)
            row.update({key: summary[key] for key in SCORES})
        print(f"{name} (step {step:,}) done", flush=True)
        rows.append(row)
        to_come = [kept[(later,)] for later, _, _ in models[len(rows) :] if (later,) in kept]
        write_text_atomic(out, pd.DataFrame(rows + to_come).to_csv(index=False))
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("run_dir", type=Path, help="an image model's run folder")
    parser.add_argument(
        "--models", default="all",
        help="all, or a comma-separated list of best, final and checkpoints' steps",
    )  # fmt: skip
    parser.add_argument("--frames", type=int, default=24, help="scripted episodes of frames")
    parser.add_argument(
        "--episodes", type=int, default=20, help="closed-loop episodes per model (0: none)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seeds the frames' and the targets")
    parser.add_argument(
        "--out", type=Path, help="the CSV (default: RUN_DIR/feature_drift.csv)%(default).0s"
    )
    args = parser.parse_args(argv)
    if args.frames < 1 or args.episodes < 0:
        parser.error("--frames must be at least 1 and --episodes at least 0")
    if not args.run_dir.is_dir():
        print(f"error: run folder {args.run_dir} does not exist", file=sys.stderr)
        return 2
    names = None if args.models == "all" else [n.strip() for n in args.models.split(",")]
    out = args.out or args.run_dir / "feature_drift.csv"
    if out.is_dir() or not out.parent.is_dir():  # before any model: not after the first
        print(f"error: --out {out} is a folder, or in none", file=sys.stderr)
        return 2
    try:
        table = drift(args.run_dir, names, args.frames, args.episodes, args.seed, out)
    except (ValueError, OSError) as error:  # OSError: e.g. an --out it cannot write
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(table.to_markdown(index=False, floatfmt=".3f"))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
