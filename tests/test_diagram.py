"""The Diagram itself: ports, the VelocityController, gravity compensation, the kinematic graph."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from diagrams import build_reach_diagram, task_config


def _ports(system, kind):
    count = system.num_input_ports() if kind == "input" else system.num_output_ports()
    get = system.get_input_port if kind == "input" else system.get_output_port
    return {get(i).get_name(): get(i) for i in range(count)}


@pytest.mark.parametrize(("task", "n", "k"), [("planar", 2, 2), ("iiwa", 6, 5)])
def test_ports_names_and_sizes(task, n, k):
    built = build_reach_diagram(task_config(task), camera=True)
    inputs = _ports(built.diagram, "input")
    outputs = _ports(built.diagram, "output")
    assert set(inputs) == {"velocity_command"}
    assert inputs["velocity_command"].size() == n
    assert {"image", "joint_state", "target", "end_effector", "reward"} <= set(outputs)
    assert outputs["joint_state"].size() == n * k
    assert outputs["target"].size() == 2
    assert outputs["end_effector"].size() == 3
    assert outputs["reward"].size() == 1
    context = built.diagram.CreateDefaultContext()
    built.diagram.GetInputPort("velocity_command").FixValue(context, np.zeros(n))
    image = outputs["image"].Eval(context)
    assert (image.width(), image.height()) == (100, 100)
    assert image.data.dtype == np.uint8


def test_no_camera_builds_no_renderer():
    built = build_reach_diagram(task_config("planar"), camera=False)
    assert not built.diagram.HasOutputPort("image")
    scene_graph = built.diagram.GetSubsystemByName("scene_graph")
    assert scene_graph.RendererCount() == 0


def _simulate(built, command, duration, q0=None):
    simulator = Simulator(built.diagram)
    context = simulator.get_mutable_context()
    plant_context = built.plant.GetMyMutableContextFromRoot(context)
    if q0 is not None:
        built.plant.SetPositions(plant_context, built.robot, q0)
    built.diagram.GetInputPort("velocity_command").FixValue(context, command)
    simulator.AdvanceTo(duration)
    return built.plant.GetPositions(plant_context, built.robot), built.plant.GetVelocities(
        plant_context, built.robot
    )


@pytest.mark.parametrize("task", ["planar", "iiwa"])
def test_velocity_controller_tracks_a_constant_command(task):
    built = build_reach_diagram(task_config(task), camera=False)
    limits = np.array(built.velocity_limits)
    command = limits * np.resize([0.6, -0.4, 0.8], len(limits))  # mixed signs and sizes
    _, v = _simulate(built, command, 0.2)
    np.testing.assert_allclose(v[: len(command)], command, rtol=0.05)


def test_velocity_command_saturates_at_the_limits():
    built = build_reach_diagram(task_config("planar"), camera=False)
    _, v = _simulate(built, np.array([10.0, -10.0]), 0.2)
    np.testing.assert_allclose(v, [np.pi, -np.pi], rtol=0.02)


def test_iiwa_position_limits_are_respected():
    built = build_reach_diagram(task_config("iiwa"), camera=False)
    limits = np.array([j.position_upper_limits()[0] for j in built.controlled_joints])
    q, _ = _simulate(built, np.array(built.velocity_limits), 3.0)  # long enough to hit them
    assert np.all(q[:6] <= limits + 0.01)
    assert np.all(q[:6] >= limits - 0.05)  # it did get there


def test_gravity_compensation_holds_the_iiwa_under_zero_command():
    built = build_reach_diagram(task_config("iiwa"), camera=False)
    q0 = np.array([0.3, 0.7, -0.2, -1.1, 0.4, 0.8, 0.0])  # gravity loads joints 2, 4, 6
    q, v = _simulate(built, np.zeros(6), 1.0, q0=q0)
    np.testing.assert_allclose(q, q0, atol=1e-3)
    np.testing.assert_allclose(v, 0.0, atol=1e-3)


def test_iiwa_joint_7_is_held_at_zero():
    built = build_reach_diagram(task_config("iiwa"), camera=False)
    q, _ = _simulate(built, np.array(built.velocity_limits) * 0.5, 0.5)
    assert abs(q[6]) < 1e-3


@pytest.mark.parametrize(
    ("task", "names", "edges"),
    [
        ("planar", ("joint1", "joint2"), ((0, 1),)),
        (
            "iiwa",
            tuple(f"iiwa_joint_{i}" for i in range(1, 7)),
            tuple((i, i + 1) for i in range(5)),
        ),
    ],
)
def test_kinematic_graph_read_from_the_plant(task, names, edges):
    graph = build_reach_diagram(task_config(task), camera=False).graph
    assert graph.joint_names == names
    assert graph.edges == edges
    assert graph.end_effector_node == len(names) - 1
