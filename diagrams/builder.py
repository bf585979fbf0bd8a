"""One builder: a task configuration in, one Drake Diagram of the reaching task out."""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import Joint, ModelInstanceIndex
from pydrake.systems.framework import Context, Diagram, DiagramBuilder

import sdf
from diagrams.camera import GreyscaleImage, add_top_down_camera
from diagrams.config import TaskConfig
from diagrams.controller import VelocityController
from diagrams.kinematic_graph import KinematicGraph, read_kinematic_graph
from diagrams.observations import OBSERVED, OUTCOME, ObservationSpec
from diagrams.task import ReachTask


class _FloorTextureNotice(logging.Filter):
    """Drop Drake's one-time notice that the floor's texture is for the camera only (it is)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "'diffuse_map') property are not currently used in illustration" not in (
            record.getMessage()
        )


logging.getLogger("drake").addFilter(_FloorTextureNotice())

END_EFFECTOR_FRAME = "end_effector"
TARGET_FRAME = "target"


@dataclass(frozen=True)
class ReachDiagram:
    """The built diagram and the handles a caller needs to drive it."""

    diagram: Diagram
    plant: MultibodyPlant
    robot: ModelInstanceIndex
    target: ModelInstanceIndex
    controlled_joints: tuple[Joint, ...]
    graph: KinematicGraph
    velocity_limits: tuple[float, ...]
    config: TaskConfig

    def observation_spec(self, images: bool) -> ObservationSpec:
        """What a policy of this task observes; ``images``: the camera's grey image too."""
        camera = self.config.camera
        return ObservationSpec(
            joint_shape=(len(self.controlled_joints), self.config.joint_features),
            velocity_limits=self.velocity_limits,
            image_shape=(camera.height_px, camera.width_px) if images else None,
        )

    def start_episode(self, root: Context, initial: Context, target_xy: np.ndarray) -> None:
        """Set ``root`` (this diagram's context, or that of a diagram holding it) to an
        episode's start: time and state as in ``initial``, the target at ``target_xy``. The env
        and the closed loop start every episode here: what varies per episode is set here, what
        a scene fixes is built by ``build_reach_diagram``.

        Parameters are left as they are: SceneGraph's are its geometry, renderer included, and
        copying them cloned the render engine, whose first frame then took 50 ms and 8 kB
        that were never given back (BENCHMARKS.md, "Episode starts")."""
        root.SetTime(initial.get_time())
        root.SetDiscreteState(initial.get_discrete_state())
        root.get_mutable_continuous_state().SetFrom(initial.get_continuous_state())
        root.get_mutable_abstract_state().SetFrom(initial.get_abstract_state())
        plant_context = self.plant.GetMyMutableContextFromRoot(root)
        target = np.asarray(target_xy, dtype=float).reshape(2)
        self.plant.SetPositions(plant_context, self.target, target)


FETCHED = re.compile(r"(package|model)://")
URI = re.compile(r"<uri>\s*([^<]*?)\s*</uri>")


def _refuse_fetched_uris(path: Path, seen: set[Path]) -> None:
    """Raise a ValueError if ``path``, or a model file it includes, names a ``package://`` or
    ``model://`` URI: Drake would resolve it by downloading (a subprocess, the network, a
    cache in the home folder)."""
    if path in seen or not path.is_file():
        return
    seen.add(path)
    text = path.read_text(errors="replace")
    if FETCHED.search(text):
        raise ValueError(
            f"SDF file {path} names a package:// or model:// URI, which Drake resolves by "
            "downloading: ship the files it names and refer to them by relative paths"
        )
    for uri in URI.findall(text):
        included = path.parent / uri.removeprefix("file://")
        if included.suffix in (".sdf", ".urdf", ".xml", ".config"):
            _refuse_fetched_uris(included, seen)
        elif included.is_dir():  # an <include> of a model folder: its model.sdf
            _refuse_fetched_uris(included / "model.sdf", seen)


def _load(parser: Parser, name: str) -> ModelInstanceIndex:
    """Load one SDF model, with errors that name the file; refuse one that Drake would fetch
    over the network (``_refuse_fetched_uris``)."""
    path: Path = sdf.path(name)
    _refuse_fetched_uris(path, set())
    try:
        (instance,) = parser.AddModels(str(path))
    except (RuntimeError, ValueError) as error:
        raise ValueError(f"could not load SDF file {path}: {error}") from error
    return instance


def _frame(plant: MultibodyPlant, name: str, instance: ModelInstanceIndex, file: str):
    if not plant.HasFrameNamed(name, instance):
        raise ValueError(f"SDF file {sdf.path(file)} has no frame named {name!r}")
    return plant.GetFrameByName(name, instance)


def build_reach_diagram(config: TaskConfig, camera: bool = True) -> ReachDiagram:
    """Build the reaching task as a Diagram.

    Input port: ``velocity_command`` (rad/s, one per controlled joint). Output ports: ``image``
    (ImageGrey8U) and ``color_image`` (ImageRgba8U) when ``camera``; ``joint_state``, ``target``,
    ``end_effector``, ``target_position``, ``distance``, ``success``, ``reward``, ``robot_state``
    [q; v] and ``query_object`` (for visualisers).
    Without the camera no renderer is built.
    """
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, config.plant_time_step)
    parser = Parser(plant)
    robot = _load(parser, config.robot_sdf)
    target = _load(parser, config.target_sdf)
    for name in config.scene_sdfs:
        _load(parser, name)
    end_effector = _frame(plant, END_EFFECTOR_FRAME, robot, config.robot_sdf)
    target_frame = _frame(plant, TARGET_FRAME, target, config.target_sdf)
    for name, angle in config.initial_positions:
        if not plant.HasJointNamed(name, robot):
            raise ValueError(f"initial_positions: {config.robot_sdf} has no joint named {name!r}")
        plant.GetJointByName(name, robot).set_default_positions([angle])
    plant.Finalize()

    actuated = [plant.get_joint_actuator(a).joint() for a in plant.GetJointActuatorIndices(robot)]
    unknown = set(config.held_joints) - {j.name() for j in actuated}
    if unknown:
        raise ValueError(f"held joints not actuated in {config.robot_sdf}: {sorted(unknown)}")
    actuated.sort(key=lambda joint: joint.velocity_start())
    controlled = [j for j in actuated if j.name() not in config.held_joints]
    held = [j for j in actuated if j.name() in config.held_joints]
    if not controlled:
        raise ValueError(f"SDF file {sdf.path(config.robot_sdf)} has no actuated joints")
    actuated_names = {j.name() for j in actuated}
    unactuated = [
        joint.name()
        for joint in map(plant.get_joint, plant.GetJointIndices(robot))
        if joint.num_velocities() > 0 and joint.name() not in actuated_names
    ]
    if unactuated:
        raise ValueError(f"{config.robot_sdf}: joints without actuators: {unactuated}")
    unlimited = [j.name() for j in controlled if not np.isfinite(j.velocity_upper_limits()).all()]
    if unlimited:  # an action in [-1, 1] commands that fraction of the joint's limit
        raise ValueError(
            f"SDF file {sdf.path(config.robot_sdf)}: joints without a velocity limit, which "
            f"scales their commands: {unlimited} (give each a <velocity> limit)"
        )

    controller = builder.AddNamedSystem(
        "velocity_controller",
        VelocityController(plant, robot, controlled, held, config.velocity_gain),
    )
    builder.Connect(plant.get_state_output_port(robot), controller.GetInputPort("robot_state"))
    builder.Connect(controller.GetOutputPort("actuation"), plant.get_actuation_input_port(robot))
    builder.ExportInput(controller.GetInputPort("velocity_command"), "velocity_command")

    task = builder.AddNamedSystem(
        "task", ReachTask(config, plant, controlled, end_effector, target_frame)
    )
    builder.Connect(plant.get_body_poses_output_port(), task.GetInputPort("body_poses"))
    builder.Connect(plant.get_state_output_port(robot), task.GetInputPort("robot_state"))
    for name in (*OBSERVED, *OUTCOME, "reward"):
        builder.ExportOutput(task.GetOutputPort(name), name)
    builder.ExportOutput(plant.get_state_output_port(robot), "robot_state")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")

    if camera:
        sensor = add_top_down_camera(builder, scene_graph, config.camera)
        grey = builder.AddNamedSystem(
            "greyscale",
            GreyscaleImage(config.camera.width_px, config.camera.height_px, config.camera.blur),
        )
        builder.Connect(sensor.color_image_output_port(), grey.get_input_port(0))
        builder.ExportOutput(grey.get_output_port(0), "image")
        builder.ExportOutput(sensor.color_image_output_port(), "color_image")

    graph = read_kinematic_graph(plant, controlled, end_effector)
    return ReachDiagram(
        diagram=builder.Build(),
        plant=plant,
        robot=robot,
        target=target,
        controlled_joints=tuple(controlled),
        graph=graph,
        velocity_limits=tuple(float(v) for v in controller.velocity_limits),
        config=config,
    )
