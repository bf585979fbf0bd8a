"""How far an image model's encoder's error alone takes a reach: the scripted reach aimed at the
encoder's estimate of the target instead of the target.

    python -m training.encoder_reach RUN_DIR [--model best] [--episodes 100] [--seed 0] [--csv F]

The scripted reach (``diagrams.scripted_reach``: inverse kinematics, then full joint speed)
reaches nearly every target it is given. Here it is given, at every step, the estimate that the
run's encoder makes from the current frame, and solves its goal again whenever the estimate
moves by more than 1 cm. Its success per ring of target distance (four of equal width) says how
many episodes the encoder's error alone would lose, whatever the policy: the rest of an image
model's gap is the policy's. Beside it, the same reach given the true target, on the same
targets (those ``training.evaluate --seed`` draws).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

RINGS = 4


def reach_episodes(run_dir: Path, which: str, episodes: int, seed: int) -> list[dict]:
    """One record per episode and per aim (``true`` or ``encoder``): target, success, return,
    length and the encoder's mean error over the frames (m)."""
    # Before any rendering: with a CUDA build of torch, importing triton after VTK has rendered
    # crashes the process, and the policy's loading may import it.
    import torch._dynamo  # noqa: F401

    from diagrams import ReachEnv
    from diagrams.scripted_reach import ScriptedReach
    from diagrams.task import sample_target
    from training.learning.checkpoints import TrainedPolicy, load_policy, model_path
    from training.runs.folder import RunFolder

    run = RunFolder(run_dir)
    config = run.config
    if not config.camera:
        raise ValueError(f"{run_dir} is a {config.model} run: it has no encoder")
    env = ReachEnv(config=config.task, camera=True)
    path = model_path(run, which)
    spaces = (env.observation_space, env.action_space)
    policy, step = load_policy(path, config, *spaces, env.kinematic_graph)
    print(f"encoder: {path} (step {step:,})", flush=True)
    encoder = TrainedPolicy(policy)
    if not encoder.estimates_target:
        raise ValueError(f"{run_dir}'s encoder predicts {config.encoder.objective}, not the target")
    scale = config.task.target_scale
    rng = np.random.default_rng(seed)
    targets = [sample_target(config.task, rng) for _ in range(episodes)]
    records = []
    try:
        reach = ScriptedReach(env)
        for episode, target in enumerate(targets):
            for aim in ("true", "encoder"):
                observation, info = env.reset(options={"target": target})
                total, errors, done, length = 0.0, [], False, 0
                while not done:
                    estimate = encoder.predict_target(observation) * scale
                    errors.append(float(np.linalg.norm(estimate - target)))
                    action = reach(info, aim=estimate if aim == "encoder" else None)
                    observation, reward, terminated, truncated, info = env.step(action)
                    total, length, done = total + reward, length + 1, terminated or truncated
                records.append(
                    {"episode": episode, "aim": aim, "target_x": target[0],
                     "target_y": target[1], "success": bool(info["is_success"]),
                     "return": total, "length": length, "encoder_error_m": np.mean(errors)}
                )  # fmt: skip
    finally:
        env.close()
    return records


def by_ring(records: list[dict], config) -> list[dict]:
    """Success and return of each aim, and the encoder's error, per ring of target distance."""
    from diagrams.task import ring_edges, ring_of

    edges = ring_edges(config, RINGS)
    rows = []
    for ring in range(RINGS):
        chosen = [
            r for r in records if ring_of(config, [r["target_x"], r["target_y"]], RINGS)[0] == ring
        ]
        row = {"ring_m": f"{edges[ring]:.2f}-{edges[ring + 1]:.2f}"}
        for aim in ("true", "encoder"):
            mine = [r for r in chosen if r["aim"] == aim]
            row["episodes"] = len(mine)
            row[f"success_{aim}"] = float(np.mean([r["success"] for r in mine])) if mine else np.nan
            row[f"return_{aim}"] = float(np.mean([r["return"] for r in mine])) if mine else np.nan
        aimed = [r for r in chosen if r["aim"] == "encoder"]
        errors = [r["encoder_error_m"] for r in aimed]
        row["encoder_error_m"] = float(np.mean(errors)) if errors else np.nan
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m training.encoder_reach",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("run_dir", type=Path, help="an image model's run folder")
    parser.add_argument("--model", default="best", help="best, final, latest or a step")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0, help="seeds the targets")
    parser.add_argument(
        "--csv", type=Path, help="write one row per episode and aim (default: none)%(default).0s"
    )
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    try:
        import pandas as pd

        from training.files import atomic_path
        from training.runs.folder import RunFolder

        records = reach_episodes(args.run_dir, args.model, args.episodes, args.seed)
        task = RunFolder(args.run_dir).config.task
    except (ValueError, FileNotFoundError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if args.csv is not None:
        with atomic_path(args.csv) as tmp:
            pd.DataFrame(records).to_csv(tmp, index=False, float_format="%.5g")
    print(pd.DataFrame(by_ring(records, task)).to_markdown(index=False, floatfmt=".3f"))
    for aim in ("true", "encoder"):
        mine = [r for r in records if r["aim"] == aim]
        success = np.mean([r["success"] for r in mine])
        total = np.mean([r["return"] for r in mine])
        print(f"aimed at the {aim} target: success {success:.0%}, return {total:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
