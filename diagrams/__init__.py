"""Drake diagrams of the reaching tasks; importing this package registers the Gymnasium envs.

One env id per registered task file (``sdf/*.task.toml``): ``graphreach/PlanarReach-v0``,
``graphreach/IiwaAuthorsSceneReach-v0``, ... with kwargs ``camera`` (bool), ``preset``
(``"paper"`` or one of the task file's presets), ``render_mode`` (None | "rgb_array") and
``config`` (a full TaskConfig). ``gym.make("graphreach/Reach-v0", task="arm.task.toml")``
takes any task.
"""

import importlib

import gymnasium as gym

from diagrams.config import TASKS, CameraConfig, RandomiseConfig, TaskConfig, presets, task_config

# Drake loads on first use, so that the configuration (``diagrams.config``, and the training
# configuration built on it) imports without pydrake.
_LAZY = {
    "ReachDiagram": "diagrams.builder",
    "build_reach_diagram": "diagrams.builder",
    "ReachEnv": "diagrams.env",
    "KinematicGraph": "diagrams.kinematic_graph",
    "PaddedArm": "diagrams.padded_arm",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'diagrams' has no attribute {name!r}")


def env_id(task: str) -> str:
    """The Gymnasium id of a registered task: ``planar`` -> ``graphreach/PlanarReach-v0``,
    ``iiwa-authors-scene`` -> ``graphreach/IiwaAuthorsSceneReach-v0``."""
    words = task.replace("_", "-").split("-")
    return f"graphreach/{''.join(w[:1].upper() + w[1:] for w in words)}Reach-v0"


ENV_IDS = {task: env_id(task) for task in TASKS}

for _task, _env_id in {**ENV_IDS, None: "graphreach/Reach-v0"}.items():
    if _env_id not in gym.registry:
        kwargs = {"task": _task} if _task is not None else {}
        gym.register(id=_env_id, entry_point="diagrams.env:ReachEnv", kwargs=kwargs)

__all__ = [
    "ENV_IDS",
    "TASKS",
    "CameraConfig",
    "KinematicGraph",
    "PaddedArm",
    "RandomiseConfig",
    "ReachDiagram",
    "ReachEnv",
    "TaskConfig",
    "build_reach_diagram",
    "env_id",
    "presets",
    "task_config",
]
