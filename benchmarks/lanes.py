"""How many whole trainings at once give the most steps per hour: wall time of complete runs.

    python benchmarks/lanes.py [--lanes 1,2] [--model cnn-gn] [--env planar] [--steps 15360]

For each lane count N, N ``training.train`` runs (seeds 0 .. N-1, evaluations and checkpoints
included, each with ``--workers`` env processes and ``update_threads``) start together in
fresh folders; the aggregate rate is their total steps over the wall time until the last one
ends. Unlike ``contention.py``'s per-process windows, this counts what a campaign gets. Run it
on an otherwise idle machine; prints a Markdown table for BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _lanes(args: argparse.Namespace, lanes: int, out: Path) -> tuple[list[float], int]:
    """The wall time of each of ``lanes`` runs started together, and each run's step count."""
    command = [
        sys.executable, "-m", "training.train", "--env", args.env, "--model", args.model,
        "--preset", args.preset, "--steps", str(args.steps), "--workers", str(args.workers),
        "--set", f"update_threads={args.update_threads}", "--out", str(out),
    ]  # fmt: skip
    start = time.perf_counter()
    processes = [
        subprocess.Popen(
            [*command, "--seed", str(seed), "--name", f"lanes{lanes}-seed{seed}"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for seed in range(lanes)
    ]
    walls = []
    for process in processes:
        if process.wait() != 0:
            raise SystemExit(f"a run failed (exit {process.returncode}): {' '.join(command)}")
        walls.append(time.perf_counter() - start)
    rollout = 20 * 256  # the presets' 20 envs x 256 steps; a budget rounds up to whole rollouts
    return walls, -(-args.steps // rollout) * rollout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lanes", default="1,2", help="comma-separated lane counts")
    parser.add_argument("--model", default="cnn-gn")
    parser.add_argument("--env", default="planar")
    parser.add_argument("--preset", default="table1")
    parser.add_argument("--steps", type=int, default=15_360)
    parser.add_argument("--workers", type=int, default=1, help="env processes per run")
    parser.add_argument("--update-threads", type=int, default=1)
    args = parser.parse_args()
    print(f"{platform.processor() or platform.machine()}, {args.model} {args.env} {args.preset}")
    print(f"{args.steps:,} steps a run, --workers {args.workers}, {args.update_threads} thread(s)")
    print("| runs at once | wall time of each (s) | aggregate steps/s | against one run |")
    print("|---|---|---|---|")
    alone = None
    with tempfile.TemporaryDirectory() as out:
        for lanes in (int(n) for n in args.lanes.split(",")):
            walls, steps = _lanes(args, lanes, Path(out))
            rate = lanes * steps / max(walls)
            alone = alone or rate
            each = ", ".join(f"{w:.0f}" for w in walls)
            print(f"| {lanes} | {each} | {rate:.0f} | {rate / alone:.2f}x |", flush=True)


if __name__ == "__main__":
    main()
