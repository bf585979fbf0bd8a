"""Run folders and checkpoints, written atomically (temporary file, then rename)."""

from __future__ import annotations

import os
import pickle
import random
import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

CONFIG = "config.json"
CHECKPOINTS = "checkpoints"
_STEP = re.compile(r"step_(\d+)\.zip$")


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` once written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        with open(tmp, "rb") as written:
            os.fsync(written.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def save_model(model: BaseAlgorithm, path: Path) -> None:
    with atomic_path(path) as tmp:
        model.save(tmp)


def save_checkpoint(model: BaseAlgorithm, env: VecEnv, run_dir: Path) -> Path:
    """Model, both optimisers and step count (one SB3 zip), then the RNG states beside it."""
    path = Path(run_dir) / CHECKPOINTS / f"step_{model.num_timesteps:09d}.zip"
    with atomic_path(path.with_suffix(".rng")) as tmp:
        tmp.write_bytes(pickle.dumps(_rng_states(env)))
    save_model(model, path)  # last: a checkpoint counts once its zip exists
    return path


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint of a run folder, if any."""
    folder = Path(run_dir) / CHECKPOINTS
    found = [
        (int(m.group(1)), p)
        for p in folder.glob("step_*.zip")
        if (m := _STEP.search(p.name)) and p.with_suffix(".rng").exists()
    ]
    return max(found)[1] if found else None


def restore_rng(checkpoint: Path, env: VecEnv) -> None:
    """Restore Python's, NumPy's, torch's and every env's RNG to the checkpoint's states."""
    try:
        states = pickle.loads(checkpoint.with_suffix(".rng").read_bytes())
    except (OSError, pickle.UnpicklingError, EOFError) as error:
        raise ValueError(f"corrupt checkpoint {checkpoint}: {error}") from error
    random.setstate(states["python"])
    np.random.set_state(states["numpy"])  # noqa: NPY002 (SB3 seeds the legacy global RNG)
    th.set_rng_state(states["torch"])
    if len(states["envs"]) != env.num_envs:
        raise ValueError(
            f"checkpoint {checkpoint} has {len(states['envs'])} envs, this run {env.num_envs}"
        )
    for i, generator in enumerate(states["envs"]):
        env.set_attr("np_random", generator, indices=[i])


def _rng_states(env: VecEnv) -> dict:
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),  # noqa: NPY002
        "torch": th.get_rng_state(),
        "envs": env.get_attr("np_random"),
    }
