"""Rules: a digraph with subgraphs L and R becomes a left- and right-hand side.

Attribute values are converted strictly here (spec grammar.md §1.3–§1.4, §2.4).
RoboGrammar reads numbers like a C++ stream, so ``length=0.15m`` silently
becomes 0.15 and ``length=abc`` becomes 0; we raise instead, because a design
search on a silently different grammar wastes days of compute.
"""

from __future__ import annotations

import dataclasses
import math
import re
import warnings
from typing import Callable

from .dot import DotGraph, Value
from .errors import GrammarError, GrammarWarning
from .types import (Edge, EdgeAttrs, Graph, JointControlMode, JointType, LinkShape, Node,
                    NodeAttrs)

_FLOAT = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z")


@dataclasses.dataclass(frozen=True)
class Rule:
    """One graph rewriting rule.

    ``common_nodes`` pairs LHS and RHS node indices of the nodes named in both
    sides (identity by name); ``common_edges`` pairs LHS and RHS edge indices
    sharing an ``id``. Their order is the order in which rewriting emits them.
    """
    index: int
    name: str
    lhs: Graph
    rhs: Graph
    common_nodes: tuple[tuple[int, int], ...]
    common_edges: tuple[tuple[int, int], ...]
    source: str = "<string>"
    line: int = 0

    def describe(self) -> str:
        """A one-line summary of what the rule rewrites (for ``moghs grammar show``)."""
        def side(g: Graph, lhs: bool) -> str:
            def node(n: Node) -> str:
                tag = n.attrs.require_label if lhs else n.attrs.label
                if not lhs and n.attrs.shape != LinkShape.NONE:
                    tag = f"{n.attrs.shape.name.lower()} {n.attrs.length:g}/{n.attrs.radius:g}"
                return f"{n.name}({tag})" if tag else n.name
            parts = [node(n) for n in g.nodes]
            for e in g.edges:
                a = e.attrs
                tag = a.require_label if lhs else (a.joint_type.name.lower()
                                                   if a.joint_type != JointType.NONE else a.label)
                if a.id:
                    tag = (tag + " #" + a.id).strip()
                if a.mirror:
                    tag = (tag + " mirror").strip()
                arrow = f"{g.nodes[e.tail].name}->{g.nodes[e.head].name}"
                parts.append(f"{arrow}[{tag}]" if tag else arrow)
            return ", ".join(parts) if parts else "(nothing)"
        return f"{side(self.lhs, True)}  =>  {side(self.rhs, False)}"


# -- value conversion ---------------------------------------------------------

class _Converter:
    def __init__(self, source: str, rule_name: str):
        self.source = source
        self.rule_name = rule_name

    def fail(self, key: str, value: Value, expected: str) -> GrammarError:
        return GrammarError(f"rule '{self.rule_name}': attribute {key}=\"{value.text}\": "
                            f"expected {expected}", self.source, value.line, value.column)

    def floats(self, key: str, value: Value, count: int) -> tuple[float, ...]:
        parts = value.text.split()
        noun = "a number" if count == 1 else f"{count} numbers separated by spaces"
        if len(parts) != count or not all(_FLOAT.match(p) for p in parts):
            raise self.fail(key, value, noun)
        out = tuple(float(p) for p in parts)
        if not all(math.isfinite(x) for x in out):
            raise self.fail(key, value, f"{noun} (finite)")
        return out

    def number(self, key, value):
        return self.floats(key, value, 1)[0]

    def boolean(self, key: str, value: Value) -> bool:
        text = value.text.strip().lower()
        if text in ("true", "yes", "1"):
            return True
        if text in ("false", "no", "0"):
            return False
        raise self.fail(key, value, "true, false, yes, no, 1 or 0")

    def choice(self, key: str, value: Value, options: dict):
        try:
            return options[value.text]
        except KeyError:
            raise self.fail(key, value, "one of " + ", ".join(options)) from None


_SHAPES = {"capsule": LinkShape.CAPSULE, "cylinder": LinkShape.CYLINDER}
_JOINT_TYPES = {"none": JointType.NONE, "free": JointType.FREE, "hinge": JointType.HINGE,
                "fixed": JointType.FIXED}
_CONTROL_MODES = {"position": JointControlMode.POSITION, "velocity": JointControlMode.VELOCITY}


def _axis_angle(c: _Converter, key: str, value: Value):
    ax, ay, az, deg = c.floats(key, value, 4)
    half = math.radians(deg) / 2.0
    s = math.sin(half)  # the axis is not normalised, as in the original
    return (math.cos(half), ax * s, ay * s, az * s)


def _limits(c: _Converter, key: str, value: Value):
    lo, hi = c.floats(key, value, 2)
    return math.radians(lo), math.radians(hi)


_NODE_KEYS: dict[str, tuple[str, Callable]] = {
    "label": ("label", lambda c, k, v: v.text),
    "require_label": ("require_label", lambda c, k, v: v.text),
    "shape": ("shape", lambda c, k, v: c.choice(k, v, _SHAPES)),
    "length": ("length", _Converter.number),
    "radius": ("radius", _Converter.number),
    "density": ("density", _Converter.number),
    "friction": ("friction", _Converter.number),
    "base": ("base", _Converter.boolean),
    "color": ("color", lambda c, k, v: c.floats(k, v, 3)),
}

_EDGE_KEYS: dict[str, tuple[str, Callable]] = {
    "id": ("id", lambda c, k, v: v.text),
    "label": ("label", lambda c, k, v: v.text),
    "require_label": ("require_label", lambda c, k, v: v.text),
    "type": ("joint_type", lambda c, k, v: c.choice(k, v, _JOINT_TYPES)),
    "offset": ("joint_pos", _Converter.number),
    "axis_angle": ("joint_rot", _axis_angle),
    "joint_axis": ("joint_axis", lambda c, k, v: c.floats(k, v, 3)),
    "kp": ("joint_kp", _Converter.number),
    "kd": ("joint_kd", _Converter.number),
    "torque": ("joint_torque", _Converter.number),
    "limits": (None, _limits),
    "control_mode": ("control_mode", lambda c, k, v: c.choice(k, v, _CONTROL_MODES)),
    "scale": ("scale", _Converter.number),
    "mirror": ("mirror", _Converter.boolean),
    "color": ("color", lambda c, k, v: c.floats(k, v, 3)),
}


def _convert(raw: dict, table: dict, conv: _Converter, what: str) -> dict:
    fields = {}
    for key, (written, value) in raw.items():
        entry = table.get(key)
        if entry is None:
            warnings.warn(GrammarWarning(
                f"{conv.source}:{value.line}:{value.column}: rule '{conv.rule_name}': "
                f"unknown {what} attribute '{written}' is ignored"), stacklevel=4)
            continue
        field, fn = entry
        result = fn(conv, key, value)
        if field is None:  # limits: two fields
            fields["joint_lower_limit"], fields["joint_upper_limit"] = result
        else:
            fields[field] = result
    return fields


# -- rule construction --------------------------------------------------------

def build_rule(dg: DotGraph, index: int, source: str = "<string>") -> Rule:
    """Build a rule from one parsed digraph (spec grammar.md §2.4)."""
    name = dg.name
    conv = _Converter(source, name or f"#{index}")

    def err(msg, line=dg.line, col=dg.column):
        return GrammarError(f"rule '{name or index}': {msg}", source, line, col)

    for side in ("L", "R"):
        if side not in dg.subgraph_names:
            raise err(f"missing subgraph '{side}' (every rule needs a left side L and a right side R)")
    in_l, in_r = dg.node_members["L"], dg.node_members["R"]

    node_attrs = [NodeAttrs(**_convert(n.attrs, _NODE_KEYS, conv, "node")) for n in dg.nodes]
    edge_attrs = [EdgeAttrs(**_convert(e.attrs, _EDGE_KEYS, conv, "edge")) for e in dg.edges]

    lhs_idx: dict[int, int] = {}
    rhs_idx: dict[int, int] = {}
    for i, n in enumerate(dg.nodes):
        if i in in_l:
            lhs_idx[i] = len(lhs_idx)
        if i in in_r:
            rhs_idx[i] = len(rhs_idx)
        if i not in in_l and i not in in_r:
            raise err(f"node '{n.name}' is in neither L nor R", n.line, n.column)
    if not lhs_idx:
        raise err("the left side L has no nodes, so the rule would match anywhere")

    lhs_nodes = [Node(dg.nodes[i].name, node_attrs[i]) for i in lhs_idx]
    rhs_nodes = [Node(dg.nodes[i].name, node_attrs[i]) for i in rhs_idx]
    common_nodes = tuple((lhs_idx[i], rhs_idx[i]) for i in lhs_idx if i in rhs_idx)

    e_l, e_r = dg.edge_members["L"], dg.edge_members["R"]
    lhs_edges, rhs_edges = [], []
    lhs_ids: dict[str, int] = {}
    rhs_ids: dict[str, int] = {}
    for k, e in enumerate(dg.edges):
        a = edge_attrs[k]
        t, h = dg.nodes[e.tail].name, dg.nodes[e.head].name
        if (k in e_l) == (k in e_r):
            where = "both L and R" if k in e_l else "neither L nor R"
            raise err(f"edge {t} -> {h} is in {where}", e.line, e.column)
        if k in e_l:
            side, ids, mapping = lhs_edges, lhs_ids, lhs_idx
        else:
            side, ids, mapping = rhs_edges, rhs_ids, rhs_idx
        if a.id:
            if a.id in ids:
                raise err(f"edge id '{a.id}' is used twice on the same side", e.line, e.column)
            ids[a.id] = len(side)
        side.append(Edge(mapping[e.tail], mapping[e.head], a))

    # The original iterates a hash map here; for the two-id rules of apr24/jan21
    # it came out in reverse LHS-edge order, which we use for any number of ids.
    common_edges = tuple((lhs_ids[i], rhs_ids[i])
                         for i in sorted(lhs_ids, key=lhs_ids.get, reverse=True) if i in rhs_ids)
    return Rule(index, name, Graph(lhs_nodes, lhs_edges), Graph(rhs_nodes, rhs_edges),
                common_nodes, common_edges, source, dg.line)
