"""Env factories for training and evaluation (picklable, for the worker processes)."""

from __future__ import annotations

import functools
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


@functools.cache  # a run makes its training and its evaluation envs from the same arms
def _joint_shape(task: TaskConfig) -> tuple[int, int]:
    """(joints, features per joint) of the task's arm, read from its plant (built without a
    camera, in this process)."""
    from diagrams import build_reach_diagram

    return build_reach_diagram(task, camera=False).observation_spec(False).joint_shape


def arm_joints(config: TrainConfig) -> int:
    """The joint axis of a run on several arms: the largest arm's joint count. A ValueError if
    the arms' joints carry different features: one policy cannot act on them all."""
    shapes = {task.name: _joint_shape(task) for task in config.tasks}
    if len({k for _, k in shapes.values()}) > 1:
        features = ", ".join(f"{name} {k}" for name, (_, k) in shapes.items())
        raise ValueError(f"the arms' joints carry different features ({features} per joint)")
    return max(n for n, _ in shapes.values())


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
        joints = arm_joints(config)
        fns = [
            partial(make_env, tasks[i % len(tasks)], config.camera, randomise,
                    (joints, i % len(tasks), len(tasks)))
            for i in range(n_envs)
        ]  # fmt: skip
    return DummyVecEnv(fns) if workers == 0 else MultiEnvVecEnv(fns, workers=workers)
