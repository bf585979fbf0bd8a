"""End-to-end training throughput with its breakdown, and the peak memory of the processes.

    python benchmarks/train_throughput.py [--model cnn-gn] [--env planar] [--rollouts 4]

Paper preset (20 envs x 256 steps per rollout, 32 minibatches of 160, 4 epochs; the encoder's
2 epochs of minibatch 64 on the rollout's frames). Evaluation is left out; its cost is reported
apart. The first rollout is a warm-up and is not timed.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

# Before any rendering: with a CUDA build of torch, importing triton after VTK has rendered
# crashes the process (PPO's optimiser may import it).
import torch._dynamo  # noqa: F401
from stable_baselines3.common.vec_env import VecEnvWrapper

from training.learning.algorithm import EncoderPPO, build_model
from training.learning.envs import make_vec_env
from training.settings.config import train_config


class TimedEnv(VecEnvWrapper):
    """Accumulates the wall time spent stepping the envs."""

    def __init__(self, venv) -> None:
        super().__init__(venv)
        self.seconds = 0.0

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        start = time.perf_counter()
        result = self.venv.step_wait()
        self.seconds += time.perf_counter() - start
        return result


def _peak_rss_mb(pids: list[int]) -> float:
    """Sum of the processes' peak resident set sizes (VmHWM), MiB."""
    total = 0
    for pid in pids:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                total += int(line.split()[1])
    return total / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="planar")
    parser.add_argument("--model", default="cnn-gn")
    parser.add_argument("--rollouts", type=int, default=4)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--preset", default="paper", help="paper | authors-code | table1")
    parser.add_argument(
        "--update-threads",
        type=lambda text: None if text == "none" else int(text),
        default=1,
        help="PyTorch threads for the updates, or none: measured before each (default: 1)",
    )
    args = parser.parse_args()
    threads = {"update_threads": args.update_threads}
    config = train_config(
        args.preset, env=args.env, model=args.model, workers=args.workers, **threads
    )
    vec = make_vec_env(config, config.n_envs)
    env = TimedEnv(vec)
    model: EncoderPPO = build_model(config, env)
    times = {"collect": 0.0, "ppo": 0.0, "encoder": 0.0}
    collect, train = model.collect_rollouts, model.train
    fit = model.encoder_trainer.fit if model.encoder_trainer else None

    def timed(name, fn):
        def wrapper(*a, **k):
            start = time.perf_counter()
            result = fn(*a, **k)
            times[name] += time.perf_counter() - start
            return result

        return wrapper

    model.collect_rollouts = timed("collect", collect)
    used: list[int] = []  # each update's threads

    def update() -> None:
        train()
        used.append(model.last_update_threads)

    model.train = timed("ppo", update)  # includes the encoder's epochs; subtracted below
    if fit is not None:
        model.encoder_trainer.fit = timed("encoder", fit)
    rollout = config.rollout
    model.learn(total_timesteps=rollout)  # warm-up
    times.update(collect=0.0, ppo=0.0, encoder=0.0)
    warm_up, used[:] = list(used), []
    env.seconds = 0.0
    start = time.perf_counter()
    model.learn(total_timesteps=rollout * args.rollouts, reset_num_timesteps=False)
    total = time.perf_counter() - start
    steps = rollout * args.rollouts
    pids = [os.getpid(), *(p.pid for p in getattr(vec, "_processes", []))]
    peak = _peak_rss_mb(pids)
    env.close()
    breakdown = {
        "env stepping": env.seconds,
        "policy inference (rollouts)": times["collect"] - env.seconds,
        "PPO update (features once + epochs)": times["ppo"] - times["encoder"],
        "encoder update": times["encoder"],
    }
    machine = f"{platform.machine()}, {os.cpu_count()} cores"
    print(f"# {machine}; {args.env} {args.model}, {args.preset} preset")
    print(f"{steps} steps in {total:.1f} s: {steps / total:.0f} steps/s end to end (no eval)")
    for name, seconds in breakdown.items():
        print(f"  {name:38s} {seconds / args.rollouts:6.2f} s/rollout ({seconds / total:4.0%})")
    print(f"peak memory, main + {len(pids) - 1} workers: {peak:.0f} MiB")
    print(f"update threads: warm-up {warm_up}, each timed update {used}")


if __name__ == "__main__":
    main()
