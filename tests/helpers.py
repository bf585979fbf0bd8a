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
# The tiny settings of every test that trains: 4 envs x 64 steps a rollout, the paper's PPO
# (4 epochs: faster than table1's 10), in-process envs, evaluations of 2 episodes.
TINY = {
    "preset": "paper", "steps": 256, "n_envs": 4, "workers": 0, "eval_every": 256,
    "eval_episodes": 2, "checkpoint_every": 10_000, "ppo": {"n_steps": 64, "batch_size": 64},
}  # fmt: skip


def _tiny(overrides: dict) -> dict:
    """TINY with ``overrides`` (a ``ppo`` dict changes only the PPO settings it names)."""
    return {**TINY, **overrides, "ppo": {**TINY["ppo"], **overrides.get("ppo", {})}}


def tiny_args(**overrides) -> list[str]:
    """The tiny settings with ``overrides`` as flags: ``--preset`` and ``--steps``, the rest
    ``--set KEY=VALUE`` (``training.train``'s dialect, and the grid's)."""
    settings = _tiny(overrides)
    args = ["--preset", settings.pop("preset"), "--steps", str(settings.pop("steps"))]
    ppo = {f"ppo.{key}": value for key, value in settings.pop("ppo").items()}
    for key, value in {**settings, **ppo}.items():
        args += ["--set", f"{key}={value}"]
    return args


def cli_run_dir(out: Path, *args: str) -> Path:
    """The run folder ``python -m training.train ARGS --out OUT`` makes (its default name)."""
    from training.train import config_from_args, parser

    return Path(out) / config_from_args(parser().parse_args(list(args))).name


def tiny_config(**overrides) -> TrainConfig:
    """The tiny settings with ``overrides`` (planar MLP unless they say otherwise)."""
    settings = {"env": "planar", "model": "mlp", **_tiny(overrides)}
    return train_config(settings.pop("preset"), **settings)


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
