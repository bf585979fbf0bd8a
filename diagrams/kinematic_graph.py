"""The robot's kinematic graph, read from the MultibodyPlant's joint tree."""

from __future__ import annotations

from dataclasses import dataclass

from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, Joint


@dataclass(frozen=True)
class KinematicGraph:
    """Controlled joints as nodes (in tree order) and parent -> child edges between them.

    Plain data, so that models/ can take it without importing Drake.
    """

    joint_names: tuple[str, ...]
    edges: tuple[tuple[int, int], ...]  # (parent node, child node)
    end_effector_node: int  # the controlled joint nearest the end effector

    @property
    def num_nodes(self) -> int:
        return len(self.joint_names)


def read_kinematic_graph(
    plant: MultibodyPlant, joints: list[Joint], end_effector: Frame
) -> KinematicGraph:
    """Connect each joint in ``joints`` to its nearest controlled ancestor in the plant's tree."""
    node_of_joint = {joint.index(): i for i, joint in enumerate(joints)}
    inboard_joint = {
        plant.get_joint(j).child_body().index(): plant.get_joint(j) for j in plant.GetJointIndices()
    }

    def nearest_controlled_inboard(body_index) -> int | None:
        """The node of the nearest controlled joint between ``body_index`` and the world."""
        while body_index in inboard_joint:
            joint = inboard_joint[body_index]
            if joint.index() in node_of_joint:
                return node_of_joint[joint.index()]
            body_index = joint.parent_body().index()
        return None

    edges = []
    for child, joint in enumerate(joints):
        parent = nearest_controlled_inboard(joint.parent_body().index())
        if parent is not None:
            edges.append((parent, child))
    end_node = nearest_controlled_inboard(end_effector.body().index())
    if end_node is None:
        raise ValueError(
            f"no controlled joint moves the end-effector frame {end_effector.name()!r}"
        )
    return KinematicGraph(
        joint_names=tuple(joint.name() for joint in joints),
        edges=tuple(edges),
        end_effector_node=end_node,
    )
