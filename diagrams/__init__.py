"""Drake diagrams of the reaching tasks; importing this package registers the Gymnasium envs.

``graphreach/PlanarReach-v0`` (2-DoF planar arm) and ``graphreach/IiwaReach-v0`` (KUKA iiwa,
6 controlled joints), with kwargs ``camera`` (bool), ``preset`` ("paper" | "authors-code"),
``render_mode`` (None | "rgb_array") and ``config`` (a full TaskConfig, e.g. for your own arm).
"""

import gymnasium as gym

from diagrams.builder import ReachDiagram, build_reach_diagram
from diagrams.config import PRESETS, TASKS, CameraConfig, TaskConfig, task_config
from diagrams.env import ReachEnv
from diagrams.kinematic_graph import KinematicGraph

ENV_IDS = {"planar": "graphreach/PlanarReach-v0", "iiwa": "graphreach/IiwaReach-v0"}

for _task, _env_id in ENV_IDS.items():
    if _env_id not in gym.registry:
        gym.register(id=_env_id, entry_point="diagrams.env:ReachEnv", kwargs={"task": _task})

__all__ = [
    "ENV_IDS",
    "PRESETS",
    "TASKS",
    "CameraConfig",
    "KinematicGraph",
    "ReachDiagram",
    "ReachEnv",
    "TaskConfig",
    "build_reach_diagram",
    "task_config",
]
