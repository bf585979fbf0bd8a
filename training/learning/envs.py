"""Env factories for training and evaluation (picklable, for the worker processes)."""

from __future__ import annotations

from functools import partial

import gymnasium as gym
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from diagrams.config import TaskConfig
from training.learning.vec_env import MultiEnvVecEnv
from training.settings.config import TrainConfig


def make_env(
    task: TaskConfig, camera: bool, randomise: bool = False, padding: tuple | None = None
) -> gym.Env:
    """The task's env; ``padding`` (joints, arm, arms): as one arm of a run on several."""
    import diagrams  # imported in the worker process, where the env lives

    env = diagrams.ReachEnv(config=task, camera=camera, randomise=randomise)
    return env if padding is None else diagrams.PaddedArm(env, *padding)


def arm_joints(config: TrainConfig) -> list[int]:
    """Each arm's joint count, read from its plant (built without a camera, in this process)."""
    from diagrams import build_reach_diagram

    return [build_reach_diagram(task, camera=False).graph.num_nodes for task in config.tasks]


def make_vec_env(
    config: TrainConfig, n_envs: int, workers: int | None = None, training: bool = False
) -> VecEnv:
    """``n_envs`` envs of the run's task (the TaskConfig travels whole); in-process when
    ``workers == 0``. ``training``: the training envs, randomised if the run is.

    On several arms, env i is arm i mod arms, its joint axis padded to the largest arm's
    (``diagrams.PaddedArm``): envs ``0 .. arms - 1`` are one of each, in ``config.tasks``'
    order."""
    workers = config.workers if workers is None else workers
    randomise = training and config.randomise
    tasks = config.tasks
    if len(tasks) == 1:
        fns = [partial(make_env, config.task, config.camera, randomise) for _ in range(n_envs)]
    else:
        joints = max(arm_joints(config))
        fns = [
            partial(make_env, tasks[i % len(tasks)], config.camera, randomise,
                    (joints, i % len(tasks), len(tasks)))
            for i in range(n_envs)
        ]  # fmt: skip
    venv = DummyVecEnv(fns) if workers == 0 else MultiEnvVecEnv(fns, workers=workers)
    if len(tasks) > 1:
        _check_same_spaces(venv, config)
    return venv


def _check_same_spaces(venv: VecEnv, config: TrainConfig) -> None:
    """The arms' padded spaces must be one: their joints carry the same features."""
    spaces = venv.get_attr("observation_space", list(range(len(config.tasks))))
    for task, space in zip(config.tasks, spaces, strict=True):
        if space != venv.observation_space:
            venv.close()
            raise ValueError(
                f"the arms' joints carry different features ({config.tasks[0].name}: "
                f"{venv.observation_space['joint_state'].shape[1]} per joint, {task.name}: "
                f"{space['joint_state'].shape[1]}): one policy cannot act on both"
            )
