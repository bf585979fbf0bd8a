"""VelocityController: commanded joint velocities in, actuator torques out."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Joint, ModelInstanceIndex, MultibodyForces
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from diagrams.joint_indices import local_velocity_index, robot_velocities

# 1/s: near a position limit the admissible speed is this gain times the distance to the limit.
LIMIT_GAIN = 10.0
# 1/s: held joints are servoed back to 0 with this velocity gain.
HOLD_GAIN = 10.0


class VelocityController(LeafSystem):
    """Velocity tracking by inverse dynamics, with gravity compensation.

    For the robot's velocities v and the desired velocities v_d it applies
    ``tau = M(q) K (v_d - v) + C(q, v) v - tau_g(q)``, clamped to the actuators' effort limits.
    ``v_d`` is the command saturated to each joint's velocity limit and reduced near its
    position limits so that the joint stops at the limit; held joints get ``v_d = -k q``.
    (Drake's InverseDynamicsController tracks states, not velocity commands; hence this system.)

    Input ports: ``robot_state`` [q; v] of the robot model instance, ``velocity_command`` (one per
    controlled joint). Output port: ``actuation``, for the plant's actuation input of the robot.
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        robot: ModelInstanceIndex,
        controlled: list[Joint],
        held: list[Joint],
        gain: float,
    ) -> None:
        super().__init__()
        self._plant = plant
        self._robot = robot
        self._plant_context = plant.CreateDefaultContext()
        self._gain = gain
        self._robot_v = robot_velocities(plant, robot)  # to pick the robot's block
        self._controlled = local_velocity_index(plant, robot, controlled)
        self._held = local_velocity_index(plant, robot, held)
        self._v_max = np.array([j.velocity_upper_limits()[0] for j in controlled])
        self._q_lower = np.full(len(self._robot_v), -np.inf)
        self._q_upper = np.full(len(self._robot_v), np.inf)
        self._q_lower[self._controlled] = [j.position_lower_limits()[0] for j in controlled]
        self._q_upper[self._controlled] = [j.position_upper_limits()[0] for j in controlled]
        actuators = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices(robot)]
        self._actuated_v = local_velocity_index(plant, robot, [a.joint() for a in actuators])
        self._effort = np.array([a.effort_limit() for a in actuators])
        self._zero_vdot = np.zeros(plant.num_velocities())
        self._no_forces = MultibodyForces(plant)

        n_q, n_v = plant.num_positions(robot), plant.num_velocities(robot)
        if n_q != n_v:
            raise ValueError("VelocityController supports robots with 1-DoF joints only (nq == nv)")
        self._n = n_v
        self.DeclareVectorInputPort("robot_state", 2 * n_v)
        self.DeclareVectorInputPort("velocity_command", len(controlled))
        self.DeclareVectorOutputPort("actuation", len(actuators), self._calc_actuation)

    @property
    def velocity_limits(self) -> np.ndarray:
        """The controlled joints' velocity limits, rad/s."""
        return self._v_max.copy()

    def desired_velocities(self, q: np.ndarray, command: np.ndarray) -> np.ndarray:
        """Desired robot velocities: the saturated, limit-respecting command; holds elsewhere."""
        v_d = np.zeros(self._n)
        v_d[self._controlled] = np.clip(command, -self._v_max, self._v_max)
        v_d = np.clip(v_d, LIMIT_GAIN * (self._q_lower - q), LIMIT_GAIN * (self._q_upper - q))
        v_d[self._held] = -HOLD_GAIN * q[self._held]
        return v_d

    def _calc_actuation(self, context: Context, output: BasicVector) -> None:
        state = self.get_input_port(0).Eval(context)
        if not np.all(np.isfinite(state)):
            # Fail as a RuntimeError here: Drake's own finiteness check would end the process.
            raise RuntimeError(f"robot state is not finite (the simulation diverged): {state}")
        q, v = state[: self._n], state[self._n :]
        v_d = self.desired_velocities(q, self.get_input_port(1).Eval(context))
        plant, plant_context = self._plant, self._plant_context
        plant.SetPositionsAndVelocities(plant_context, self._robot, state)
        vdot = self._zero_vdot.copy()
        vdot[self._robot_v] = self._gain * (v_d - v)
        # Inverse dynamics without applied forces gives M vdot + C v; subtract gravity's tau_g.
        tau = plant.CalcInverseDynamics(plant_context, vdot, self._no_forces)
        tau -= plant.CalcGravityGeneralizedForces(plant_context)
        tau_robot = tau[self._robot_v][self._actuated_v]
        output.SetFromVector(np.clip(tau_robot, -self._effort, self._effort))
