"""From a design graph to a tree of links (spec grammar.md §4.1–§4.2, §4.5).

The graph is a DAG in which one node may be reached by several edges (a leg
mount reached by a plain and a mirrored edge). Breadth-first expansion without
a visited set turns each path into its own link, which is how one graph node
becomes a left and a right leg. Link order is the emission order of that
expansion; it fixes the DOF order used by every controller input.
"""

from __future__ import annotations

import dataclasses

from moghs.errors import MoghsError
from moghs.grammar.types import (EdgeAttrs, Graph, JointControlMode, JointType, LinkShape, Quat,
                                 Vec3)

BODY_RADIUS = 0.045  # body segments of the terrestrial grammar, selected for mass normalisation
MAX_LINKS = 10_000  # the grammars never come close; more means a cycle in the graph
_BODY_TOLERANCE = 1e-8 + 1e-5 * BODY_RADIUS  # numpy.isclose's atol + rtol * BODY_RADIUS


class RobotBuildError(MoghsError, ValueError):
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


# The root's joint: (type, pos, rot, axis, kp, kd, torque, control mode, color, label).
_ROOT_JOINT = (JointType.FREE, 0.0, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, 1.0,
               JointControlMode.POSITION, (0.0, 0.0, 0.0), "")


def _joint(ea: EdgeAttrs, mirror: bool) -> tuple:
    """The joint fields of a link entered through edge ``ea``, in :class:`Link` order;
    a mirrored path reflects the rotation and the joint axis."""
    rot, axis = ea.joint_rot, ea.joint_axis
    if mirror:
        rot = (rot[0], -rot[1], -rot[2], rot[3])
        axis = (axis[0], axis[1], -axis[2])
    return (ea.joint_type, ea.joint_pos, rot, axis, ea.joint_kp, ea.joint_kd, ea.joint_torque,
            ea.control_mode, ea.color, ea.label)


def link_tree(g: Graph) -> list[tuple[int, int, EdgeAttrs | None, bool]]:
    """The breadth-first expansion behind :func:`build_robot`, without building links.

    One entry per link, in link order: (graph node, parent link, attributes of the
    incoming edge (None at the root), whether the path to it is mirrored). The
    list doubles as the queue: entry i is expanded when link i is emitted.
    """
    if not g.nodes:
        raise RobotBuildError("the design graph has no nodes")
    out_edges: list[list[tuple[int, EdgeAttrs]]] = [[] for _ in g.nodes]
    for e in g.edges:
        out_edges[e.tail].append((e.head, e.attrs))
    tree: list[tuple[int, int, EdgeAttrs | None, bool]] = [(find_root(g), -1, None, False)]
    append = tree.append
    index = 0
    while index < len(tree):
        if index >= MAX_LINKS:
            raise RobotBuildError(f"more than {MAX_LINKS} links: the design graph has a cycle")
        node_i, _, _, mirror = tree[index]
        for head, ea in out_edges[node_i]:
            append((head, index, ea, mirror != ea.mirror))
        index += 1
    return tree


def build_robot(g: Graph) -> Robot:
    """Breadth-first link tree of a (partial or complete) design graph."""
    nodes = g.nodes
    links: list[Link] = []
    for index, (node_i, parent, ea, mirror) in enumerate(link_tree(g)):
        na = nodes[node_i].attrs
        # positional arguments in field order: much cheaper than keywords, and this runs
        # for every child the search scores
        links.append(Link(index, parent, node_i,
                          *(_ROOT_JOINT if ea is None else _joint(ea, mirror)),
                          mirror, na.shape, na.length, na.radius, na.density, na.friction,
                          na.color, na.label))
    return Robot(links)


def normalize_body_mass(robot: Robot) -> Robot:
    """Give every body segment the same density so the body's total mass is fixed.

    RoboGrammar does this so that adding segments does not make a robot
    heavier; it selects body links by radius and takes the last one's mass as
    the target (spec grammar.md §4.5).
    """
    # numpy.isclose's tolerances, without its per-call overhead (this runs for every
    # design the search scores)
    body = [link for link in robot.links if abs(link.radius - BODY_RADIUS) <= _BODY_TOLERANCE]
    if body:
        target_mass = body[-1].length * body[-1].density
        total_length = sum(link.length for link in body)
        if total_length > 0:
            density = target_mass / total_length
            for link in body:
                link.density = density
    return robot


def build_normalized_robot(g: Graph) -> Robot:
    return normalize_body_mass(build_robot(g))
