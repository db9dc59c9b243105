"""A complete description of one design: what ``moghs design inspect`` prints.

Poses are in RoboGrammar's frame (+y up, +x forward, root turned 180 degrees
about y), at the spawn orientation with the root at the origin, before any
physics step.
"""

from __future__ import annotations

from typing import Sequence

from moghs.grammar import MAX_NODES, MAX_RULES, Grammar, RuleNotApplicableError

from .links import build_normalized_robot
from .presim import presimulate, spawn_link_centres


def _clean(x: float, digits: int = 12) -> float:
    """Round away float noise and negative zeros so output is stable and readable."""
    return round(float(x), digits) + 0.0


def inspect_design(grammar: Grammar, rules: Sequence[int], *, max_rules: int = MAX_RULES,
                   max_nodes: int = MAX_NODES) -> dict:
    """Derive a rule sequence and describe the result.

    Raises RuleNotApplicableError (naming the step) when a rule has no match,
    and DesignTooLargeError past the size limits. Each prefix's graph is
    dropped once its applicable rules are known: holding them all made memory
    grow with the square of the sequence length.
    """
    final = grammar.initial()
    applicable = [grammar.applicable(final)]
    for final in grammar.iter_derivation(rules, max_rules=max_rules, max_nodes=max_nodes):
        applicable.append(grammar.applicable(final))
    out = {
        "grammar": grammar.name,
        "rules": list(rules),
        "applicable": applicable,
        "terminal": final.is_terminal,
        "node_count": len(final.nodes),
        "edge_count": len(final.edges),
    }
    if not final.is_terminal:
        return out
    robot = build_normalized_robot(final)
    pre = presimulate(robot)
    centres = spawn_link_centres(robot)
    out.update({
        "link_count": len(robot.links),
        "dof": robot.dof,
        "self_collision": pre.self_collision,
        "spawn": [_clean(v) for v in pre.spawn],
        "links": [{
            "parent": link.parent,
            "joint_type": link.joint_type.name.lower(),
            "shape": link.shape.name.lower(),
            "length": _clean(link.length),
            "radius": _clean(link.radius),
            "density": _clean(link.density),
            "joint_pos": _clean(link.joint_pos),
            "joint_rot": [_clean(v) for v in link.joint_rot],
            "joint_axis": [_clean(v) for v in link.joint_axis],
            "control_mode": link.control_mode.name.lower(),
            "world_pos": [_clean(v) for v in centres[link.index]],
        } for link in robot.links],
    })
    if pre.self_collision:
        out["colliding_links"] = [list(p) for p in pre.colliding_links]
    return out


__all__ = ["inspect_design", "RuleNotApplicableError"]
