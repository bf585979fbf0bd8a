"""What an episode's start costs: time per ``reset`` and memory kept per reset, and memory kept
per camera env made and closed.

    python benchmarks/episode_starts.py [--resets 1000] [--envs 20]

Memory is the process's resident set, read from /proc (Linux), after a warm-up.
"""

from __future__ import annotations

import argparse
import gc
import time
from pathlib import Path

import diagrams


def resident_mb() -> float:
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * 4096 / 1e6


def resets(task: str, camera: bool, count: int) -> tuple[float, float]:
    """(ms per reset, kB kept per reset) over ``count`` resets of one env."""
    env = diagrams.ReachEnv(task, camera=camera)
    env.reset(seed=0)
    for _ in range(20):
        env.reset()
    before, start = resident_mb(), time.perf_counter()
    for _ in range(count):
        env.reset()
    seconds = time.perf_counter() - start
    kept = resident_mb() - before
    env.close()
    return 1e3 * seconds / count, 1e3 * kept / count


def envs_made(task: str, count: int) -> float:
    """MB kept per camera env made, reset once and closed."""

    def make_and_close() -> None:
        env = diagrams.ReachEnv(task, camera=True)
        env.reset(seed=0)
        env.close()
        del env
        gc.collect()

    for _ in range(3):
        make_and_close()
    before = resident_mb()
    for _ in range(count):
        make_and_close()
    return (resident_mb() - before) / count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--resets", type=int, default=1000)
    parser.add_argument("--envs", type=int, default=20)
    args = parser.parse_args()
    print("| task | camera | ms per reset | kB kept per reset |")
    print("|---|---|---|---|")
    for task in ("planar", "iiwa"):
        for camera in (False, True):
            ms, kb = resets(task, camera, args.resets)
            print(f"| {task} | {'yes' if camera else 'no'} | {ms:.2f} | {kb:.2f} |")
    for task in ("planar", "iiwa"):
        print(f"{task}: {envs_made(task, args.envs):.2f} MB kept per camera env made and closed")


if __name__ == "__main__":
    main()
