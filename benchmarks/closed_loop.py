"""Closed-loop evaluation's cost per control step, wall and CPU, at 1 and 2 PyTorch threads:
what ``training.evaluate`` (and so ``training.robustness``) spends per step of a trained run.

    python benchmarks/closed_loop.py RUN_DIR [--episodes 3] [--repeats 2]

Each setting runs the same targets; the settings alternate, ``repeats`` times each, so that a
changing load beside it falls on both alike.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import torch._dynamo  # noqa: F401  (before any rendering: see training.evaluate)

from diagrams import build_reach_diagram
from diagrams.closed_loop import ClosedLoop
from diagrams.task import sample_target
from models import variant
from training.learning.algorithm import torch_threads
from training.learning.checkpoints import DeterministicPolicy, load_policy, model_path
from training.runs.folder import RunFolder


def closed_loop(run: RunFolder) -> ClosedLoop:
    """The run's best model in closed loop, as ``training.evaluate`` builds it."""
    config = run.config
    images = variant(config.model).uses_images
    reach = build_reach_diagram(config.task, camera=False)
    spec = reach.observation_spec(images)
    policy, _ = load_policy(
        model_path(run, "best"), config, spec.observation_space(), spec.action_space(),
        reach.graph,
    )  # fmt: skip
    policy = DeterministicPolicy(policy)
    estimate = policy.predict_target if images and policy.estimates_target else None
    return ClosedLoop(config.task, policy, camera=images, predict_target=estimate)


def per_step(loop: ClosedLoop, episodes: int, threads: int) -> tuple[float, float]:
    """(wall, CPU) milliseconds per control step over ``episodes`` episodes of seed 0."""
    import numpy as np

    rng = np.random.default_rng(0)
    steps = 0
    wall, cpu = time.perf_counter(), time.process_time()
    with torch_threads(threads):
        for _ in range(episodes):
            steps += loop.run(sample_target(loop.config, rng)).length
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return 1000 * wall / steps, 1000 * cpu / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    print(f"# {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    run = RunFolder(args.run_dir)
    loop = closed_loop(run)
    per_step(loop, 1, 1)  # warm-up
    print(f"{run.path.name}: {args.episodes} episodes a setting, best model")
    print("threads | wall ms/step | CPU ms/step")
    for _ in range(args.repeats):
        for threads in (1, 2):
            wall, cpu = per_step(loop, args.episodes, threads)
            print(f"{threads} | {wall:.1f} | {cpu:.1f}", flush=True)


if __name__ == "__main__":
    main()
