"""What domain randomisation costs in env steps/s: the camera envs with and without
``randomise=True``, in one process, timed in turns (off, on, off, on, ...) in the same run.

    python benchmarks/randomisation_cost.py [--steps 600] [--turns 15]
    python benchmarks/randomisation_cost.py --parts [--turns 8]   # which part costs the steps

Episodes are cut at a set length (a reset every L steps): the cost is per episode, so it
depends on how long episodes are. The lengths: the task's limit (what random actions give) and
a trained policy's mean evaluation episode (planar CNN-MLP at 375k steps: 61; iiwa CNN-GN on
the authors' scene at 225k: 220; their eval.csv). Rates are steps per second of this
process's CPU time (``time.process_time``: llvmpipe renders in this thread), so that other jobs
on the machine do not enter them; each is the median of ``--turns`` turns of ``--steps`` steps,
the two envs taking turns, and the cost is the median (and quartiles) of the turns' ratios.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time

import numpy as np

import diagrams

LENGTHS = {"planar": (300, 60), "iiwa": (500, 200)}
# Each part of the planar [randomise] table switched off in turn.
PARTS = {
    "no blocks": {"distractors": (0, 0)},
    "no noise, no blur": {"noise": (0.0, 0.0), "blur": 0.0},
    "no camera jitter": {"camera_shift": (0.0, 0.0), "camera_tilt": (0.0, 0.0)},
    "never reconfigured": {"reconfigure_every": 0},
}


def stepping(env: diagrams.ReachEnv, steps: int, length: int) -> tuple[float, float]:
    """CPU seconds of ``steps`` random-action steps (seed 0), episodes cut at ``length``:
    (all, the steps alone, resets not counted)."""
    rng = np.random.default_rng(0)
    in_steps = 0.0
    start = time.process_time()
    env.reset()
    for step in range(1, steps + 1):
        action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        before = time.process_time()
        _, _, terminated, truncated, _ = env.step(action)
        in_steps += time.process_time() - before
        if terminated or truncated or step % length == 0:
            env.reset()
    return time.process_time() - start, in_steps


def reset_costs(env: diagrams.ReachEnv, resets: int) -> tuple[float, float]:
    """CPU ms per reset: (mean over all, mean over those that reconfigure the scene)."""
    every = env.config.randomise.reconfigure_every
    times = []
    env.reset(seed=1)
    for _ in range(resets):
        start = time.process_time()
        env.reset()
        times.append(1e3 * (time.process_time() - start))
    reconfiguring = times[every - 1 :: every] if env.look is not None else []
    return float(np.mean(times)), float(np.mean(reconfiguring)) if reconfiguring else np.nan


def step_costs(turns: int, steps: int = 240, length: int = 60) -> None:
    """CPU ms a step, resets not counted, of the planar env plain, randomised, and randomised
    with each of PARTS off; the envs take turns; medians over the turns."""
    task = diagrams.task_config("planar")
    configs = {"plain": (task, False), "randomised": (task, True)}
    for name, change in PARTS.items():
        configs[name] = (
            task.replace(randomise=dataclasses.replace(task.randomise, **change)),
            True,
        )
    envs = {
        name: diagrams.ReachEnv(config=config, camera=True, randomise=on)
        for name, (config, on) in configs.items()
    }
    times: dict[str, list[float]] = {name: [] for name in envs}
    for env in envs.values():
        env.reset(seed=0)
    for _ in range(turns):
        for name, env in envs.items():
            times[name].append(1e3 * stepping(env, steps, length)[1] / steps)
    print("| planar env | CPU ms a step | against plain, median of the turns |")
    print("|---|---|---|")
    plain = np.array(times["plain"])
    for name, spent in times.items():
        ratio = np.median(np.array(spent) / plain)
        print(f"| {name} | {np.median(spent):.2f} | {ratio:.3f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--turns", type=int, default=15)
    parser.add_argument("--parts", action="store_true", help="step costs with each part off")
    args = parser.parse_args()
    print(f"# {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    if args.parts:
        step_costs(args.turns)
        return
    print(
        "| task | episode length | steps per CPU-s, plain | randomised | cost: median (quartiles) |"
    )
    print("|---|---|---|---|---|")
    resets = []
    for task, lengths in LENGTHS.items():
        envs = {on: diagrams.ReachEnv(task, camera=True, randomise=on) for on in (False, True)}
        for env in envs.values():
            env.reset(seed=0)
        for length in lengths:
            rates = {False: [], True: []}
            for _ in range(args.turns):
                for on, env in envs.items():
                    rates[on].append(args.steps / stepping(env, args.steps, length)[0])
            plain, randomised = (float(np.median(rates[on])) for on in (False, True))
            costs = 1 - np.array(rates[True]) / np.array(rates[False])  # turn by turn
            low, high = np.percentile(costs, [25, 75])
            print(
                f"| {task} | {length} | {plain:.0f} | {randomised:.0f} | "
                f"{np.median(costs):.1%} ({low:.1%} to {high:.1%}) |"
            )
        plain, _ = reset_costs(envs[False], 50)
        randomised, reconfiguring = reset_costs(envs[True], 50)
        resets.append((task, plain, randomised, reconfiguring))
        for env in envs.values():
            env.close()
    print("\n| task | CPU ms a reset, plain | randomised, mean | reconfiguring ones |")
    print("|---|---|---|---|")
    for task, plain, randomised, reconfiguring in resets:
        print(f"| {task} | {plain:.1f} | {randomised:.1f} | {reconfiguring:.1f} |")


if __name__ == "__main__":
    main()
