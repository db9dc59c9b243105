"""From a design graph to a tree of links (spec grammar.md §4.1–§4.2, §4.5).

The graph is a DAG in which one node may be reached by several edges (a leg
mount reached by a plain and a mirrored edge). Breadth-first expansion without
a visited set turns each path into its own link, which is how one graph node
becomes a left and a right leg. Link order is the emission order of that
expansion; it fixes the DOF order used by every controller input.
"""

from __future__ import annotations

import dataclasses
from collections import deque


from moghs.grammar.types import (Graph, JointControlMode, JointType, LinkShape, Quat, Vec3)

BODY_RADIUS = 0.045  # body segments of the terrestrial grammar, selected for mass normalisation
MAX_LINKS = 10_000  # the grammars never come close; more means a cycle in the graph


class RobotBuildError(ValueError):
    """The design graph cannot be turned into a robot (no nodes, a cycle, a bad link)."""


@dataclasses.dataclass
class Link:
    """One rigid link and the joint that connects it to its parent.

    Joint fields come from the incoming edge (already mirrored); body fields
    from the node. ``density`` is mass per unit length, as in RoboGrammar.
    """
    index: int
    parent: int
    node: int
    joint_type: JointType
    joint_pos: float
    joint_rot: Quat
    joint_axis: Vec3
    joint_kp: float
    joint_kd: float
    joint_torque: float
    control_mode: JointControlMode
    joint_color: Vec3
    joint_label: str
    mirrored: bool
    shape: LinkShape
    length: float
    radius: float
    density: float
    friction: float
    color: Vec3
    label: str

    @property
    def mass(self) -> float:
        return self.length * self.density

    @property
    def is_hinge(self) -> bool:
        return self.joint_type == JointType.HINGE


@dataclasses.dataclass
class Robot:
    links: list[Link]

    @property
    def dof(self) -> int:
        return sum(1 for link in self.links if link.is_hinge)

    @property
    def hinge_links(self) -> list[int]:
        """Link indices of the hinges, in DOF order."""
        return [link.index for link in self.links if link.is_hinge]

    @property
    def total_mass(self) -> float:
        return sum(link.mass for link in self.links)

    def children(self) -> list[list[int]]:
        out: list[list[int]] = [[] for _ in self.links]
        for link in self.links[1:]:
            out[link.parent].append(link.index)
        return out


def find_root(g: Graph) -> int:
    """The first ``base`` node, else walk from node 0 up the first incoming edges."""
    for i, node in enumerate(g.nodes):
        if node.attrs.base:
            return i
    current = 0
    for _ in range(len(g.edges)):
        parent = next((e.tail for e in g.edges if e.head == current), None)
        if parent is None:
            break
        current = parent
    return current


def build_robot(g: Graph) -> Robot:
    """Breadth-first link tree of a (partial or complete) design graph."""
    if not g.nodes:
        raise RobotBuildError("the design graph has no nodes")
    out_edges: list[list[int]] = [[] for _ in g.nodes]
    for k, e in enumerate(g.edges):
        out_edges[e.tail].append(k)
    root = find_root(g)
    # queue entries: (node, parent link, incoming edge attrs or None for the root, mirror)
    queue = deque([(root, -1, None, False)])
    links: list[Link] = []
    while queue:
        if len(links) >= MAX_LINKS:
            raise RobotBuildError(f"more than {MAX_LINKS} links: the design graph has a cycle")
        node_i, parent, ea, mirror = queue.popleft()
        na = g.nodes[node_i].attrs
        if ea is None:
            joint = dict(joint_type=JointType.FREE, joint_pos=0.0, joint_rot=(1.0, 0.0, 0.0, 0.0),
                         joint_axis=(0.0, 0.0, 0.0), joint_kp=0.0, joint_kd=0.0, joint_torque=1.0,
                         control_mode=JointControlMode.POSITION, joint_color=(0.0, 0.0, 0.0),
                         joint_label="")
        else:
            rot, axis = ea.joint_rot, ea.joint_axis
            if mirror:
                rot = (rot[0], -rot[1], -rot[2], rot[3])
                axis = (axis[0], axis[1], -axis[2])
            joint = dict(joint_type=ea.joint_type, joint_pos=ea.joint_pos, joint_rot=rot,
                         joint_axis=axis, joint_kp=ea.joint_kp, joint_kd=ea.joint_kd,
                         joint_torque=ea.joint_torque, control_mode=ea.control_mode,
                         joint_color=ea.color, joint_label=ea.label)
        index = len(links)
        links.append(Link(index=index, parent=parent, node=node_i, mirrored=mirror,
                          shape=na.shape, length=na.length, radius=na.radius, density=na.density,
                          friction=na.friction, color=na.color, label=na.label, **joint))
        for k in out_edges[node_i]:
            e = g.edges[k]
            queue.append((e.head, index, e.attrs, mirror != e.attrs.mirror))
    return Robot(links)


def normalize_body_mass(robot: Robot) -> Robot:
    """Give every body segment the same density so the body's total mass is fixed.

    RoboGrammar does this so that adding segments does not make a robot
    heavier; it selects body links by radius and takes the last one's mass as
    the target (spec grammar.md §4.5).
    """
    # numpy.isclose's tolerances, without its per-call overhead (this runs for every
    # design the search scores)
    body = [link for link in robot.links if abs(link.radius - BODY_RADIUS) <= 1e-8 + 1e-5 * BODY_RADIUS]
    if body:
        target_mass = body[-1].length * body[-1].density
        total_length = sum(link.length for link in body)
        if total_length > 0:
            for link in body:
                link.density = target_mass / total_length
    return robot


def build_normalized_robot(g: Graph) -> Robot:
    return normalize_body_mass(build_robot(g))
