"""The reaching task: target sampling, reward, and the normalised observations."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, Joint, RevoluteJoint
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from diagrams.config import TaskConfig
from diagrams.joint_indices import local_velocity_index


def sample_target(config: TaskConfig, rng: np.random.Generator) -> np.ndarray:
    """A target (x, y) on the ground plane, drawn from the task's distribution."""
    low, high = config.target_radius
    if config.target_sampler == "disc-uniform-area":
        # The square root of a uniform variate makes the density uniform by area.
        radius = np.sqrt(rng.uniform(low**2, high**2))
        angle = rng.uniform(-np.pi, np.pi)
    elif config.target_sampler == "signed-radius":
        radius = rng.uniform(low, high)
        angle = rng.uniform(-np.pi, np.pi)
    else:  # "annulus"
        radius = rng.uniform(low, high)
        angle = rng.uniform(0.0, 2.0 * np.pi)
    return np.array([radius * np.cos(angle), radius * np.sin(angle)])


def ring_edges(config: TaskConfig, rings: int = 4) -> np.ndarray:
    """Edges of ``rings`` rings of equal width over the targets' distances from the base."""
    low, high = config.target_radius
    if config.target_sampler == "signed-radius":
        low, high = 0.0, max(abs(low), abs(high))
    return np.linspace(low, high, rings + 1)


def ring_of(config: TaskConfig, targets: np.ndarray, rings: int = 4) -> np.ndarray:
    """The ring (0: nearest) of each target (x, y), ``ring_edges``' rings."""
    radius = np.linalg.norm(np.asarray(targets, dtype=float).reshape(-1, 2), axis=1)
    index = np.searchsorted(ring_edges(config, rings), radius, side="right") - 1
    return np.clip(index, 0, rings - 1)


class ReachTask(LeafSystem):
    """Reward and observations of the reaching task, from the plant's body poses and state.

    Input ports: ``body_poses`` (the plant's), ``robot_state`` [q; v] of the robot.
    Output ports: ``end_effector`` and ``target_position`` (world, m), ``distance`` (m),
    ``success`` (1 when the distance is under the task's threshold, else 0), ``reward`` (the
    bonus on success, else minus the distance), ``joint_state`` (normalised, one row of
    features per controlled joint, flattened) and ``target`` (normalised ground-plane (x, y)).
    """

    def __init__(
        self,
        config: TaskConfig,
        plant: MultibodyPlant,
        controlled: list[Joint],
        end_effector: Frame,
        target: Frame,
    ) -> None:
        super().__init__()
        self._config = config
        robot = controlled[0].model_instance()
        self._n = plant.num_velocities(robot)
        self._joint_v = local_velocity_index(plant, robot, controlled)
        self._ee_body = int(end_effector.body().index())
        self._X_BE = end_effector.GetFixedPoseInBodyFrame()
        self._target_body = int(target.body().index())
        self._X_BT = target.GetFixedPoseInBodyFrame()
        if config.jacobian_scale is not None:
            self._axes = _revolute_axes(controlled)
        velocity_limits = np.array([j.velocity_upper_limits()[0] for j in controlled])
        scale = config.velocity_scale
        self._velocity_scale = velocity_limits if scale is None else np.full(len(controlled), scale)

        self._body_poses = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()])
        )
        self._robot_state = self.DeclareVectorInputPort("robot_state", 2 * self._n)
        self.DeclareVectorOutputPort("end_effector", 3, self._calc_end_effector)
        self.DeclareVectorOutputPort("target_position", 3, self._calc_target_position)
        self.DeclareVectorOutputPort("distance", 1, self._calc_distance)
        self.DeclareVectorOutputPort("success", 1, self._calc_success)
        self.DeclareVectorOutputPort("reward", 1, self._calc_reward)
        self.DeclareVectorOutputPort(
            "joint_state", len(controlled) * config.joint_features, self._calc_joint_state
        )
        self.DeclareVectorOutputPort("target", 2, self._calc_target)

    def _points(self, context: Context) -> tuple[np.ndarray, np.ndarray]:
        poses = self._body_poses.Eval(context)
        end_effector = (poses[self._ee_body] @ self._X_BE).translation()
        target = (poses[self._target_body] @ self._X_BT).translation()
        return end_effector, target

    def _calc_end_effector(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._points(context)[0])

    def _calc_target_position(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._points(context)[1])

    def _outcome(self, context: Context) -> tuple[float, bool]:
        """The distance and the success test, which every port and the reward read."""
        end_effector, target = self._points(context)
        distance = float(np.linalg.norm(end_effector - target))
        return distance, distance < self._config.success_distance

    def _calc_distance(self, context: Context, output: BasicVector) -> None:
        output.SetAtIndex(0, self._outcome(context)[0])

    def _calc_success(self, context: Context, output: BasicVector) -> None:
        output.SetAtIndex(0, float(self._outcome(context)[1]))

    def _calc_reward(self, context: Context, output: BasicVector) -> None:
        distance, success = self._outcome(context)
        output.SetAtIndex(0, self._config.success_bonus if success else -distance)

    def _calc_joint_state(self, context: Context, output: BasicVector) -> None:
        config = self._config
        state = self._robot_state.Eval(context)
        q = state[self._joint_v] + config.angle_offset
        if config.wrap_angles:
            q = np.mod(q + np.pi, 2.0 * np.pi) - np.pi
        features = [q / config.angle_scale, state[self._n + self._joint_v] / self._velocity_scale]
        if config.end_effector_scale is not None:
            ee = self._points(context)[0] / np.asarray(config.end_effector_scale)
            features += [np.full(len(q), c) for c in ee]
        if config.jacobian_scale is not None:
            features += list(self._jacobian(context).T / config.jacobian_scale)
        output.SetFromVector(np.stack(features, axis=1).ravel())

    def _jacobian(self, context: Context) -> np.ndarray:
        """(n, 3): each controlled joint's column of the end effector's translational Jacobian
        in the world frame, a_W x (p_WE - p_WJ), from the bodies' poses."""
        poses = self._body_poses.Eval(context)
        end_effector = self._points(context)[0]
        axes, arms = [], []
        for body, X_CJ, axis in self._axes:
            X_WJ = poses[body] @ X_CJ
            axes.append(X_WJ.rotation() @ axis)
            arms.append(end_effector - X_WJ.translation())
        return np.cross(axes, arms)  # one call: np.cross costs 0.2 ms a call, whatever its size

    def _calc_target(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._points(context)[1][:2] / self._config.target_scale)


def _revolute_axes(joints: list[Joint]) -> list[tuple[int, RigidTransform, np.ndarray]]:
    """(child body index, the joint frame's pose in it, the axis in the joint frame) of each
    joint; a joint that is not revolute has no such column here, and is refused."""
    axes = []
    for joint in joints:
        if not isinstance(joint, RevoluteJoint):
            raise ValueError(
                f"jacobian_scale: joint {joint.name()!r} is a {joint.type_name()} joint; "
                "Jacobian-column features are defined for revolute joints only"
            )
        child = joint.frame_on_child()
        axes.append((int(child.body().index()), child.GetFixedPoseInBodyFrame(),
                     np.asarray(joint.revolute_axis())))  # fmt: skip
    return axes
