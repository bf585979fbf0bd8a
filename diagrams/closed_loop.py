"""Closed-loop episodes in one Drake diagram: reaching task + PolicySystem, without Gymnasium."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat, MeshcatVisualizer
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, DiagramBuilder, EventStatus, LeafSystem
from pydrake.systems.primitives import LogVectorOutput
from pydrake.systems.sensors import ImageGrey8U, ImageRgba8U

from diagrams.builder import build_reach_diagram
from diagrams.config import TaskConfig
from diagrams.joint_indices import local_position_index, local_velocity_index
from diagrams.observations import OUTCOME
from diagrams.policy_system import Policy, PolicySystem

LOGGED = ("robot_state", *OUTCOME, "reward")


@dataclass
class Episode:
    """One episode, one row per step k: the state at t_k, the action chosen there, and the
    reward and distance after the step (at t_k+1)."""

    time: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    end_effector: np.ndarray
    target: np.ndarray  # world position of the target point
    action: np.ndarray
    reward: np.ndarray
    distance: np.ndarray
    predicted_target: np.ndarray | None  # the policy's estimate of the normalised target
    success: bool
    frames: list[np.ndarray] | None = None  # colour camera views at t_0 .. t_K
    grey_frames: list[np.ndarray] | None = None  # the policy's grey views (H, W, 1), when it sees

    @property
    def episode_return(self) -> float:
        return float(self.reward.sum())

    @property
    def length(self) -> int:
        return len(self.reward)


class FrameRecorder(LeafSystem):
    """Keeps a copy of the colour image (and the grey one, if connected) at every control step."""

    def __init__(self, period: float, width: int, height: int) -> None:
        super().__init__()
        self.frames: list[np.ndarray] = []
        self.grey_frames: list[np.ndarray] = []
        self._image = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U(width, height))
        )
        self._grey = self.DeclareAbstractInputPort(
            "image", AbstractValue.Make(ImageGrey8U(width, height))
        )
        self.DeclarePeriodicPublishEvent(period, 0.0, self._record)

    def clear(self) -> None:
        self.frames, self.grey_frames = [], []

    def _record(self, context: Context) -> None:
        self.frames.append(self._image.Eval(context).data[..., :3].copy())
        if self._grey.HasValue(context):
            self.grey_frames.append(self._grey.Eval(context).data.copy())


class ClosedLoop:
    """The reaching Diagram with ``policy`` closing the loop; one Simulator for all episodes.

    Signals are logged with VectorLogSinks at the control period; an episode ends on success
    (distance under the threshold after a step) or at the time limit.
    """

    def __init__(
        self,
        config: TaskConfig,
        policy: Policy,
        camera: bool,
        predict_target: Policy | None = None,
        record_frames: bool = False,
        meshcat: Meshcat | None = None,
    ) -> None:
        if abs(config.control_period - config.plant_time_step) > 1e-12:
            # The policy's output would change at every plant step, not once a control period.
            raise ValueError(
                "ClosedLoop needs control_period == plant_time_step (it has no zero-order hold), "
                f"got {config.control_period} and {config.plant_time_step}"
            )
        self.config = config
        reach = build_reach_diagram(config, camera=camera or record_frames)
        self._reach = reach
        builder = DiagramBuilder()
        task = builder.AddNamedSystem("reach", reach.diagram)
        spec = reach.observation_spec(images=camera)
        controller = builder.AddNamedSystem(
            "policy", PolicySystem(policy, spec, predict_target=predict_target)
        )
        for name in spec.ports:
            builder.Connect(task.GetOutputPort(name), controller.GetInputPort(name))
        builder.Connect(
            controller.GetOutputPort("velocity_command"), task.GetInputPort("velocity_command")
        )
        dt = config.control_period
        self._logs = {
            name: LogVectorOutput(task.GetOutputPort(name), builder, dt) for name in LOGGED
        }
        self._logs["action"] = LogVectorOutput(controller.GetOutputPort("action"), builder, dt)
        if predict_target is not None:
            port = controller.GetOutputPort("predicted_target")
            self._logs["predicted_target"] = LogVectorOutput(port, builder, dt)
        self._recorder = None
        if record_frames:
            camera_size = (config.camera.width_px, config.camera.height_px)
            self._recorder = builder.AddNamedSystem("frames", FrameRecorder(dt, *camera_size))
            builder.Connect(
                task.GetOutputPort("color_image"), self._recorder.GetInputPort("color_image")
            )
            if camera:  # the policy's own view beside the colour one
                builder.Connect(task.GetOutputPort("image"), self._recorder.GetInputPort("image"))
        self._meshcat = meshcat
        if meshcat is not None:
            MeshcatVisualizer.AddToBuilder(builder, task.GetOutputPort("query_object"), meshcat)
        self.diagram = builder.Build()
        self._simulator = Simulator(self.diagram)
        self._context = self._simulator.get_mutable_context()
        self._initial = self._context.Clone()
        self._success = task.GetOutputPort("success")
        self._task = task
        self._simulator.set_monitor(self._stop_on_success)
        plant, robot = reach.plant, reach.robot
        joints = list(reach.controlled_joints)
        self._q_index = local_position_index(plant, robot, joints)  # in robot_state [q; v]
        self._v_index = plant.num_positions(robot) + local_velocity_index(plant, robot, joints)

    def _stop_on_success(self, context: Context) -> EventStatus:
        success = self._success.Eval(self._task.GetMyContextFromRoot(context))[0]
        if context.get_time() > 0 and success:
            return EventStatus.ReachedTermination(self.diagram, "reached the target")
        return EventStatus.DidNothing()

    def run(self, target_xy: np.ndarray) -> Episode:
        """One episode from the initial state with the target at ``target_xy``."""
        context = self._context
        self._reach.start_episode(context, self._initial, target_xy)
        for logger in self._logs.values():
            logger.FindMutableLog(context).Clear()
        if self._recorder is not None:
            self._recorder.clear()
        if self._meshcat is not None:
            self._meshcat.Delete()
        self._simulator.Initialize()
        dt = self.config.control_period
        self._simulator.AdvanceTo(self.config.max_steps * dt + 0.5 * dt)
        # Copies: the logs' data() are views of Drake's buffers, which the next episode reuses.
        data = {name: np.array(log.FindLog(context).data().T) for name, log in self._logs.items()}
        steps = min(int(np.floor(context.get_time() / dt + 1e-6)), self.config.max_steps)
        state = data["robot_state"]
        reward = data["reward"][1 : steps + 1, 0]
        distance = data["distance"][1 : steps + 1, 0]
        success = data["success"][1 : steps + 1, 0]
        return Episode(
            time=np.arange(steps) * dt,
            q=state[:steps, self._q_index],
            qdot=state[:steps, self._v_index],
            end_effector=data["end_effector"][:steps],
            target=data["target_position"][:steps],
            action=data["action"][:steps],
            reward=reward,
            distance=distance,
            predicted_target=data["predicted_target"][:steps]
            if "predicted_target" in data
            else None,
            success=bool(len(success) and success[-1]),
            frames=self._recorder.frames[: steps + 1] if self._recorder is not None else None,
            grey_frames=(self._recorder.grey_frames[: steps + 1] or None)
            if self._recorder is not None
            else None,
        )
