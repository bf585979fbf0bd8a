"""Env factories for training and evaluation (picklable, for the worker processes)."""

from __future__ import annotations

from functools import partial

import gymnasium as gym
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from diagrams.config import TaskConfig
from training.learning.vec_env import MultiEnvVecEnv
from training.settings.config import TrainConfig


def make_env(task: TaskConfig, camera: bool, randomise: bool = False) -> gym.Env:
    import diagrams  # imported in the worker process, where the env lives

    return diagrams.ReachEnv(config=task, camera=camera, randomise=randomise)


def make_vec_env(
    config: TrainConfig, n_envs: int, workers: int | None = None, training: bool = False
) -> VecEnv:
    """``n_envs`` envs of the run's task (the TaskConfig travels whole); in-process when
    ``workers == 0``. ``training``: the training envs, randomised if the run is."""
    workers = config.workers if workers is None else workers
    randomise = training and config.randomise
    fns = [partial(make_env, config.task, config.camera, randomise) for _ in range(n_envs)]
    return DummyVecEnv(fns) if workers == 0 else MultiEnvVecEnv(fns, workers=workers)
