"""Shared test helpers: a tiny training configuration and a trained tiny run."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

from training.learning.loop import train
from training.runs.folder import RunFolder
from training.settings.config import TrainConfig, train_config

ROOT = Path(__file__).resolve().parents[1]
# The tiny settings on the command line: 4 envs x 64 steps a rollout, the paper's PPO (4 epochs:
# faster than table1's 10).
TINY_ARGS = [
    "--preset", "paper",
    "--set", "n_steps=64", "--set", "batch_size=64", "--set", "eval_episodes=4",
    "--set", "eval_every=512", "--set", "checkpoint_every=256", "--n-envs", "4",
]  # fmt: skip


def cli_run_dir(out: Path, *args: str) -> Path:
    """The run folder ``python -m training.train ARGS --out OUT`` makes (its default name)."""
    from training.train import config_from_args, parser

    return Path(out) / config_from_args(parser().parse_args(list(args))).name


def tiny_config(**overrides) -> TrainConfig:
    """A few-hundred-step run: 4 envs x 64 steps a rollout, in-process envs."""
    settings = dict(
        env="planar", model="mlp", steps=256, n_envs=4, eval_every=256, eval_episodes=2,
        checkpoint_every=10_000, workers=0, ppo={"n_steps": 64, "batch_size": 64},
    )  # fmt: skip
    settings.update(overrides)
    return train_config(settings.pop("preset", "paper"), **settings)


def trained_run(out: Path, name: str | None = None, **overrides) -> RunFolder:
    run = RunFolder.create(tiny_config(**overrides), out, name)
    train(run)
    return run


def rows(path: Path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


def train_process(*args: str, **kwargs) -> subprocess.Popen:
    """``python -m training.train ARGS`` in a child process, output piped."""
    return subprocess.Popen(
        [sys.executable, "-m", "training.train", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **kwargs,
    )
