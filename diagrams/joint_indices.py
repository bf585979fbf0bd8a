"""Where a robot's joints sit in the plant's and in the robot's own state vectors."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Joint, ModelInstanceIndex


def robot_velocities(plant: MultibodyPlant, robot: ModelInstanceIndex) -> np.ndarray:
    """The plant velocity index of each of the robot's velocities, in the robot's order."""
    return plant.GetVelocitiesFromArray(robot, np.arange(plant.num_velocities())).astype(int)


def local_velocity_index(
    plant: MultibodyPlant, robot: ModelInstanceIndex, joints: list[Joint]
) -> np.ndarray:
    """Each (1-DoF) joint's index in the robot's velocity vector."""
    local = {v: i for i, v in enumerate(robot_velocities(plant, robot))}
    return np.array([local[j.velocity_start()] for j in joints], dtype=int)


def local_position_index(
    plant: MultibodyPlant, robot: ModelInstanceIndex, joints: list[Joint]
) -> np.ndarray:
    """Each (1-DoF) joint's index in the robot's position vector."""
    positions = plant.GetPositionsFromArray(robot, np.arange(plant.num_positions())).astype(int)
    local = {q: i for i, q in enumerate(positions)}
    return np.array([local[j.position_start()] for j in joints], dtype=int)
