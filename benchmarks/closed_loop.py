"""Closed-loop evaluation's cost per control step, wall and CPU, at 1 and 2 PyTorch threads:
what ``training.evaluate`` (and so ``training.robustness``) spends per step of a trained run.
For an image model, also the policy's part of a step on one thread: its action and the
encoder's estimate of the target from one pass of the encoder (``TrainedPolicy``), against
SB3's ``predict`` and the encoder's own ``predict``, a pass each.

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

import numpy as np
import torch as th

from diagrams.closed_loop import ClosedLoop
from diagrams.config import TaskConfig
from diagrams.task import sample_target
from training.evaluate import policy_loop
from training.learning.algorithm import torch_threads
from training.learning.checkpoints import TrainedPolicy


def per_step(loop: ClosedLoop, episodes: int, threads: int) -> tuple[float, float]:
    """(wall, CPU) milliseconds per control step over ``episodes`` episodes of seed 0."""
    rng = np.random.default_rng(0)
    steps = 0
    wall, cpu = time.perf_counter(), time.process_time()
    with torch_threads(threads):
        for _ in range(episodes):
            steps += loop.run(sample_target(loop.config, rng)).length
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return 1000 * wall / steps, 1000 * cpu / steps


def policy_part(
    closed: TrainedPolicy, task: TaskConfig, frames: int, repeats: int
) -> dict[str, list[float]]:
    """CPU ms per step of the action and the estimate, one pass of the encoder or two, on the
    observations of ``frames`` random-action steps of the run's own env."""
    import diagrams

    policy = closed.policy
    env = diagrams.ReachEnv(config=task, camera=True)
    env.action_space.seed(0)
    observations = [env.reset(seed=0)[0]]
    while len(observations) < frames:
        observation, _, terminated, truncated, _ = env.step(env.action_space.sample())
        observations.append(env.reset()[0] if terminated or truncated else observation)
    env.close()

    def one_pass(observation: dict) -> None:
        closed(observation), closed.predict_target(observation)

    def two_passes(observation: dict) -> None:
        policy.predict(observation, deterministic=True)
        with th.no_grad():
            policy.encoder.predict(th.as_tensor(observation["image"][None]))

    costs = {"one pass": [], "two passes": []}
    with torch_threads(1):
        for _ in range(repeats):
            for name, act in (("one pass", one_pass), ("two passes", two_passes)):
                cpu = time.process_time()
                for observation in observations:
                    act(observation)
                costs[name].append(1000 * (time.process_time() - cpu) / frames)
    return costs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    print(f"# {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    built = policy_loop(args.run_dir)  # the best model, as training.evaluate builds it
    loop = built.loop
    per_step(loop, 1, 1)  # warm-up
    print(f"{args.run_dir.name}: {args.episodes} episodes a setting, best model")
    print("threads | wall ms/step | CPU ms/step")
    for _ in range(args.repeats):
        for threads in (1, 2):
            wall, cpu = per_step(loop, args.episodes, threads)
            print(f"{threads} | {wall:.1f} | {cpu:.1f}", flush=True)
    if built.sees and built.policy.estimates_target:  # an image model's own encoder
        costs = policy_part(built.policy, built.config.task, 200, 3 * args.repeats)
        print("the policy's part, CPU ms/step (one thread; median of the repeats)")
        for name, values in costs.items():
            listed = ", ".join(f"{v:.2f}" for v in values)
            print(f"{name} | {np.median(values):.2f} ({listed})")


if __name__ == "__main__":
    main()
