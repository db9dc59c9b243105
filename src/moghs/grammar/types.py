"""The graph data model shared by every layer: enums, attributes, nodes, edges, graphs.

Objects here are immutable by convention. Rewriting builds new graphs that
share unchanged nodes and attribute records with their parents; that sharing
is what makes a derivation step cheap, and it is why nothing may mutate an
attribute record in place (use :meth:`NodeAttrs.replace`).

Integer values of the enums are part of the feature encoding of the heuristic
and of the design key, so they follow RoboGrammar exactly.
"""

from __future__ import annotations

import enum
from typing import Iterator

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # (w, x, y, z)


class LinkShape(enum.IntEnum):
    NONE = 0
    CAPSULE = 1
    CYLINDER = 2


class JointType(enum.IntEnum):
    NONE = 0
    FREE = 1
    HINGE = 2
    FIXED = 3


class JointControlMode(enum.IntEnum):
    POSITION = 0
    VELOCITY = 1


class NodeAttrs:
    """Attributes of a graph node; a node with shape NONE is a nonterminal."""

    __slots__ = ("label", "shape", "length", "radius", "density", "friction",
                 "base", "color", "require_label", "_stable")

    FIELDS = ("label", "shape", "length", "radius", "density", "friction",
              "base", "color", "require_label")

    def __init__(self, label: str = "", shape: LinkShape = LinkShape.NONE,
                 length: float = 1.0, radius: float = 0.05, density: float = 1.0,
                 friction: float = 0.9, base: bool = False,
                 color: Vec3 = (0.45, 0.5, 0.55), require_label: str = ""):
        self.label = label
        self.shape = LinkShape(shape)
        self.length = float(length)
        self.radius = float(radius)
        self.density = float(density)
        self.friction = float(friction)
        self.base = bool(base)
        self.color = tuple(float(c) for c in color)
        self.require_label = require_label
        self._stable = None

    def as_tuple(self) -> tuple:
        return tuple(getattr(self, f) for f in self.FIELDS)

    def replace(self, **changes) -> "NodeAttrs":
        values = {f: getattr(self, f) for f in self.FIELDS}
        values.update(changes)
        return NodeAttrs(**values)

    def __eq__(self, other):
        return isinstance(other, NodeAttrs) and self.as_tuple() == other.as_tuple()

    def __hash__(self):
        return hash(self.as_tuple())

    def __repr__(self):
        return f"NodeAttrs({', '.join(f'{f}={getattr(self, f)!r}' for f in self.FIELDS)})"


class EdgeAttrs:
    """Attributes of a graph edge (a joint); joint type NONE marks a nonterminal."""

    __slots__ = ("id", "label", "joint_type", "joint_pos", "joint_rot", "joint_axis",
                 "joint_kp", "joint_kd", "joint_torque", "joint_lower_limit",
                 "joint_upper_limit", "control_mode", "scale", "mirror", "color",
                 "require_label", "_stable")

    FIELDS = ("id", "label", "joint_type", "joint_pos", "joint_rot", "joint_axis",
              "joint_kp", "joint_kd", "joint_torque", "joint_lower_limit",
              "joint_upper_limit", "control_mode", "scale", "mirror", "color",
              "require_label")

    def __init__(self, id: str = "", label: str = "",
                 joint_type: JointType = JointType.NONE, joint_pos: float = 1.0,
                 joint_rot: Quat = (1.0, 0.0, 0.0, 0.0), joint_axis: Vec3 = (0.0, 0.0, 1.0),
                 joint_kp: float = 0.01, joint_kd: float = 0.5, joint_torque: float = 1.0,
                 joint_lower_limit: float = 0.0, joint_upper_limit: float = 0.0,
                 control_mode: JointControlMode = JointControlMode.POSITION,
                 scale: float = 1.0, mirror: bool = False, color: Vec3 = (1.0, 0.5, 0.3),
                 require_label: str = ""):
        self.id = id
        self.label = label
        self.joint_type = JointType(joint_type)
        self.joint_pos = float(joint_pos)
        self.joint_rot = tuple(float(c) for c in joint_rot)
        self.joint_axis = tuple(float(c) for c in joint_axis)
        self.joint_kp = float(joint_kp)
        self.joint_kd = float(joint_kd)
        self.joint_torque = float(joint_torque)
        self.joint_lower_limit = float(joint_lower_limit)
        self.joint_upper_limit = float(joint_upper_limit)
        self.control_mode = JointControlMode(control_mode)
        self.scale = float(scale)
        self.mirror = bool(mirror)
        self.color = tuple(float(c) for c in color)
        self.require_label = require_label
        self._stable = None

    def as_tuple(self) -> tuple:
        return tuple(getattr(self, f) for f in self.FIELDS)

    def replace(self, **changes) -> "EdgeAttrs":
        values = {f: getattr(self, f) for f in self.FIELDS}
        values.update(changes)
        return EdgeAttrs(**values)

    def __eq__(self, other):
        return isinstance(other, EdgeAttrs) and self.as_tuple() == other.as_tuple()

    def __hash__(self):
        return hash(self.as_tuple())

    def __repr__(self):
        return f"EdgeAttrs({', '.join(f'{f}={getattr(self, f)!r}' for f in self.FIELDS)})"


DEFAULT_NODE_ATTRS = NodeAttrs()
DEFAULT_EDGE_ATTRS = EdgeAttrs()


class Node:
    __slots__ = ("name", "attrs", "_stable")

    def __init__(self, name: str, attrs: NodeAttrs):
        self.name = name
        self.attrs = attrs
        self._stable = None

    def __repr__(self):
        return f"Node({self.name!r}, label={self.attrs.label!r}, shape={self.attrs.shape.name})"


class Edge:
    """A directed edge: ``tail`` is the parent node index, ``head`` the child."""

    __slots__ = ("tail", "head", "attrs")

    def __init__(self, tail: int, head: int, attrs: EdgeAttrs):
        self.tail = tail
        self.head = head
        self.attrs = attrs

    def __repr__(self):
        return (f"Edge({self.tail}->{self.head}, label={self.attrs.label!r}, "
                f"type={self.attrs.joint_type.name})")


class Graph:
    """A (partial or complete) robot design graph.

    Node and edge order is semantically significant: it decides which match of
    a rule is the first one and the order of links in the robot.
    """

    __slots__ = ("name", "nodes", "edges", "_index", "_key", "_matches")

    def __init__(self, nodes: tuple[Node, ...] | list[Node],
                 edges: tuple[Edge, ...] | list[Edge], name: str = ""):
        self.name = name
        self.nodes = tuple(nodes)
        self.edges = tuple(edges)
        # per-graph memos, exact because graphs are immutable: the matching index,
        # the design key, and the first applicable match per matching plan
        self._index = None
        self._key = None
        self._matches = None

    def has_nonterminals(self) -> bool:
        """A graph is complete when every node has a shape and every edge a joint type."""
        # plain loops: the search asks this of every new design
        for n in self.nodes:
            if n.attrs.shape == LinkShape.NONE:
                return True
        for e in self.edges:
            if e.attrs.joint_type == JointType.NONE:
                return True
        return False

    @property
    def is_terminal(self) -> bool:
        return not self.has_nonterminals()

    def iter_edges(self) -> Iterator[Edge]:
        return iter(self.edges)

    def __repr__(self):
        return f"Graph(nodes={len(self.nodes)}, edges={len(self.edges)})"


def initial_graph() -> Graph:
    """The start symbol of every derivation: one node named and labelled ``robot``."""
    return Graph([Node("robot", NodeAttrs(label="robot"))], [])
