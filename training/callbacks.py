"""Training callbacks: evaluation, checkpoints, signals, and progress lines."""

from __future__ import annotations

import csv
import signal
import sys
import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecEnv

from training.checkpoints import save_checkpoint, save_model

EVAL_FIELDS = ("step", "mean_return", "std_return", "mean_length", "success_rate")


class Evaluation(BaseCallback):
    """At the start and every ``every`` steps: one deterministic episode on each eval env.

    The eval envs are re-seeded with ``seed`` each time, so every evaluation sees the same
    targets. Logs eval/* to TensorBoard, appends a row to eval.csv, keeps best_model.zip.
    """

    def __init__(self, env: VecEnv, every: int, seed: int, run_dir: Path) -> None:
        super().__init__()
        self.env, self.every, self.seed = env, every, seed
        self.csv_path = Path(run_dir) / "eval.csv"
        self.best_path = Path(run_dir) / "best_model.zip"
        self.best = -np.inf
        self.last: dict | None = None
        self.done_at = -1

    def _on_training_start(self) -> None:
        if self.csv_path.exists():  # a resumed run: continue its table
            with open(self.csv_path) as f:
                rows = list(csv.DictReader(f))
            if rows:
                self.best = max(float(r["mean_return"]) for r in rows)
                self.done_at = int(rows[-1]["step"])
                self.last = rows[-1]
        if self.num_timesteps > self.done_at and self.num_timesteps % self.every == 0:
            self.evaluate()

    def _on_step(self) -> bool:
        if self.num_timesteps // self.every > self.done_at // self.every:
            self.evaluate()
        return True

    def evaluate(self) -> dict:
        successes: list[bool] = []

        def record_success(local: dict, _globals: dict) -> None:
            if local["done"]:
                successes.append(bool(local["info"].get("is_success", False)))

        self.env.seed(self.seed)
        returns, lengths = evaluate_policy(
            self.model,
            self.env,
            n_eval_episodes=self.env.num_envs,
            deterministic=True,
            return_episode_rewards=True,
            callback=record_success,
        )
        row = {
            "step": self.num_timesteps,
            "mean_return": float(np.mean(returns)),
            "std_return": float(np.std(returns)),
            "mean_length": float(np.mean(lengths)),
            "success_rate": float(np.mean(successes)) if successes else 0.0,
        }
        new_file = not self.csv_path.exists()
        with open(self.csv_path, "a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=EVAL_FIELDS)
            if new_file:
                writer.writeheader()
            writer.writerow(row)
        for key in ("mean_return", "mean_length", "success_rate"):
            self.logger.record(f"eval/{key}", row[key])
        self.logger.dump(self.num_timesteps)
        if row["mean_return"] > self.best:
            self.best = row["mean_return"]
            save_model(self.model, self.best_path)
        self.done_at = self.num_timesteps
        self.last = row
        return row


class Checkpoints(BaseCallback):
    """A checkpoint at the first rollout boundary past every ``every`` steps.

    A rollout starts right after the previous update (PPO's and the encoder's), so the
    checkpoint holds a complete state: resuming from it repeats no update and skips none.
    """

    def __init__(self, every: int, run_dir: Path) -> None:
        super().__init__()
        self.every, self.run_dir = every, Path(run_dir)
        self._last = 0

    def _on_training_start(self) -> None:
        self._last = self.num_timesteps

    def _on_rollout_start(self) -> None:
        if self.num_timesteps // self.every > self._last // self.every:
            save_checkpoint(self.model, self.model.get_env(), self.run_dir)
            self._last = self.num_timesteps

    def _on_step(self) -> bool:
        return True


class StopOnSignal(BaseCallback):
    """SIGINT or SIGTERM stops training at the next step, so that the caller can checkpoint.

    ``rollout_start`` is the step count at the start of the current rollout: the model's
    weights are those of that moment, as updates come only at a rollout's end.
    """

    def __init__(self) -> None:
        super().__init__()
        self.received: int | None = None
        self.rollout_start = 0
        self._previous: dict = {}

    def _on_rollout_start(self) -> None:
        self.rollout_start = self.num_timesteps

    def _handle(self, signum, _frame) -> None:
        self.received = signum

    def _on_training_start(self) -> None:
        for signum in (signal.SIGINT, signal.SIGTERM):
            self._previous[signum] = signal.signal(signum, self._handle)

    def _on_step(self) -> bool:
        return self.received is None

    def _on_training_end(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)


class ProgressLines(BaseCallback):
    """Plain progress lines (steps, rate, ETA, last evaluation) when not on a terminal."""

    def __init__(self, total: int, evaluation: Evaluation, every_s: float = 30.0) -> None:
        super().__init__()
        self.total, self.evaluation, self.every_s = total, evaluation, every_s

    def _on_training_start(self) -> None:
        self._start_time, self._start_steps = time.monotonic(), self.num_timesteps
        self._last_print = self._start_time

    def _on_step(self) -> bool:
        now = time.monotonic()
        if now - self._last_print >= self.every_s:
            self._last_print = now
            rate = (self.num_timesteps - self._start_steps) / max(now - self._start_time, 1e-9)
            eta = (self.total - self.num_timesteps) / max(rate, 1e-9)
            last = self.evaluation.last
            evaluation = f", eval return {float(last['mean_return']):.1f}" if last else ""
            print(
                f"step {self.num_timesteps}/{self.total}, {rate:.0f} steps/s, "
                f"ETA {eta / 60:.1f} min{evaluation}",
                file=sys.stdout,
                flush=True,
            )
        return True
