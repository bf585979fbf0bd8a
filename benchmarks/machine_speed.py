"""How fast this machine is right now, on the campaign's own kinds of work: quote it beside any
figure, so that figures measured on different days (this VM's speed varies) can be compared.

    python benchmarks/machine_speed.py

Each line is the best of three timings, in one process and one thread: a pure-Python loop; the
encoder's forward and backward pass on a batch of 64 frames (one encoder fit of a ``table1``
rollout is 160 of them); and the planar env's random steps without and with its camera.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable

import gymnasium as gym
import torch as th

import diagrams
from models.encoder import ImageEncoder


def best_of_three(work: Callable[[], None]) -> float:
    """The shortest of three timed calls of ``work``, in seconds (after one untimed call)."""
    work()
    timings = []
    for _ in range(3):
        start = time.perf_counter()
        work()
        timings.append(time.perf_counter() - start)
    return min(timings)


def python_loop() -> None:
    total = 0
    for i in range(2_000_000):
        total += i * i


def encoder_batches(batches: int = 10) -> Callable[[], None]:
    encoder = ImageEncoder()
    optimizer = th.optim.Adam(encoder.parameters(), lr=1e-3)
    images = th.randint(0, 256, (64, 1, 100, 100), dtype=th.uint8)
    labels = th.rand(64, 2) * 2 - 1

    def work() -> None:
        for _ in range(batches):
            optimizer.zero_grad()
            encoder.loss(images, labels).backward()
            optimizer.step()

    return work


def env_steps(camera: bool, steps: int) -> Callable[[], None]:
    env = gym.make(diagrams.ENV_IDS["planar"], camera=camera)
    env.reset(seed=0)
    env.action_space.seed(0)

    def work() -> None:
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()

    return work


def main() -> None:
    th.set_num_threads(1)
    print(f"# {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print("| work | time | rate |\n|---|---|---|")
    seconds = best_of_three(python_loop)
    print(f"| Python loop, 2M iterations | {seconds:.2f} s | {2 / seconds:.1f} M iterations/s |")
    seconds = best_of_three(encoder_batches())
    print(f"| encoder fit, 10 batches of 64 | {seconds:.2f} s | {640 / seconds:.0f} frames/s |")
    for camera, steps in ((False, 1000), (True, 300)):
        seconds = best_of_three(env_steps(camera, steps))
        name = f"planar env, {'camera' if camera else 'no camera'}, {steps} steps"
        print(f"| {name} | {seconds:.2f} s | {steps / seconds:.0f} steps/s |")


if __name__ == "__main__":
    main()
