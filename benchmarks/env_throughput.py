"""Env steps per second, one process, random actions: our envs with and without camera, and
Gymnasium's MuJoCo Reacher-v5 rendered (rgb_array, 100x100) at every step as the reference.

    MUJOCO_GL=egl python benchmarks/env_throughput.py [--steps 3000]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym

import diagrams


def run(env: gym.Env, steps: int, render: bool) -> None:
    """``steps`` random steps, rendering each if asked, a new episode whenever one ends."""
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if render:
            env.render()
        if terminated or truncated:
            env.reset()


def steps_per_second(env: gym.Env, steps: int, render: bool = False, repeats: int = 3) -> float:
    """The best of ``repeats`` timed runs (this VM's timings vary by up to 30 % run to run)."""
    env.reset(seed=0)
    env.action_space.seed(0)
    run(env, 50, render)  # warm-up
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        run(env, steps, render)
        best = max(best, steps / (time.perf_counter() - start))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    args = parser.parse_args()
    print(f"# {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    rows = []
    for task, env_id in diagrams.ENV_IDS.items():
        for camera in (True, False):
            env = gym.make(env_id, camera=camera)
            rows.append((f"{task}, camera={camera}", steps_per_second(env, args.steps)))
            env.close()
    try:
        reacher = gym.make("Reacher-v5", render_mode="rgb_array", width=100, height=100)
        rows.append(("Reacher-v5 rgb_array 100x100", steps_per_second(reacher, args.steps, True)))
    except Exception as error:  # mujoco is the optional "benchmark" extra
        print(f"Reacher-v5 skipped: {error}")
    for name, rate in rows:
        print(f"{name:32s} {rate:8.0f} steps/s")
    rates = dict(rows)
    if "Reacher-v5 rgb_array 100x100" in rates:
        ratio = rates["planar, camera=True"] / rates["Reacher-v5 rgb_array 100x100"]
        print(f"planar with camera / Reacher-v5 rgb: {ratio:.1f}x")


if __name__ == "__main__":
    main()
