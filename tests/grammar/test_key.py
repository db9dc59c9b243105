"""Design keys (spec grammar.md §5, §8.4): order-invariant, attribute-sensitive, stable."""

from __future__ import annotations

import json
import os
import random
import re
import subprocess
import sys
from pathlib import Path

import pytest

from moghs.grammar import (Edge, EdgeAttrs, Graph, JointControlMode, JointType, LinkShape, Node,
                           NodeAttrs, design_key, initial_graph)

from conftest import README_DESIGNS

# The four README sequences (spec grammar.md §8, grammar_traces.md).
README = README_DESIGNS

SRC = Path(__file__).resolve().parents[2] / "src"


@pytest.fixture(scope="module")
def designs(terrestrial):
    return {name: terrestrial.derive(seq) for name, seq in README.items()}


def rebuild(g: Graph) -> Graph:
    """A structurally identical graph made of brand-new objects (no cached hashes)."""
    return Graph([Node(n.name, n.attrs.replace()) for n in g.nodes],
                 [Edge(e.tail, e.head, e.attrs.replace()) for e in g.edges], g.name)


def permuted(g: Graph, rng: random.Random) -> Graph:
    n = len(g.nodes)
    perm = list(range(n))
    rng.shuffle(perm)  # old index i -> new index perm[i]
    nodes = [None] * n
    for i, node in enumerate(g.nodes):
        nodes[perm[i]] = Node(node.name, node.attrs.replace())
    edges = [Edge(perm[e.tail], perm[e.head], e.attrs.replace()) for e in g.edges]
    rng.shuffle(edges)
    return Graph(nodes, edges, g.name)


def test_key_format_and_cache(designs):
    for g in designs.values():
        key = design_key(g)
        assert re.fullmatch(r"[0-9a-f]{16}", key)
        assert design_key(g) == key == design_key(rebuild(g))
    assert len({design_key(g) for g in designs.values()}) == 4
    assert re.fullmatch(r"[0-9a-f]{16}", design_key(initial_graph()))


def test_rule_order_equivalence(terrestrial):
    """§8.4: the two orders give the same graph (b1 -fixed-> b2) and the same key."""
    a = terrestrial.derive([0, 1, 7, 6, 3, 3, 10])
    b = terrestrial.derive([0, 1, 6, 7, 3, 3, 10])
    c = terrestrial.derive([0, 1, 10, 7, 6, 3, 3])
    assert design_key(a) == design_key(b)
    for g in (a, b):
        assert len(g.nodes) == 2 and len(g.edges) == 1
        assert g.edges[0].attrs.joint_type == JointType.FIXED and g.is_terminal
    # The fixed joint lands on H->b1 and is deleted: b1->b2 stays a body_joint.
    assert design_key(c) != design_key(a)
    assert [(e.attrs.label, e.attrs.joint_type) for e in c.edges] == [("body_joint", JointType.NONE)]
    assert not c.is_terminal


def _refined_signature(g: Graph, rounds: int = 6) -> str:
    """Colour refinement over names, attributes and directed labelled edges. Different
    results prove two graphs non-isomorphic (equal results prove nothing)."""
    colours = [repr((n.name, n.attrs.as_tuple())) for n in g.nodes]
    for _ in range(rounds):
        colours = [repr((colours[i],
                         sorted((repr(e.attrs.as_tuple()), colours[e.tail]) for e in g.edges if e.head == i),
                         sorted((repr(e.attrs.as_tuple()), colours[e.head]) for e in g.edges if e.tail == i)))
                   for i in range(len(g.nodes))]
        colours = [str(hash(c)) for c in colours]  # in-process only
    return repr(sorted(colours))


def test_different_routes_to_one_design_share_a_key(terrestrial):
    a = terrestrial.derive([0, 1, 2, 3, 5, 8, 16, 7, 6, 10])
    b = terrestrial.derive([0, 1, 7, 6, 2, 3, 10, 5, 8, 16])
    assert _refined_signature(a) == _refined_signature(b)
    assert design_key(a) == design_key(b)


# Pairs of designs that are certainly not isomorphic (legs on the front vs the rear
# segment; a short leg in front and a long one behind vs the reverse). RoboGrammar's
# one-hop hash structure (spec §5) gives each pair one key; the refined key must not.
COLLIDING = [
    ([0, 1, 2, 3], [0, 1, 3, 2]),  # partial: H -> b1 -> b2 -> T, legs on b1 vs on b2
    ([0, 2, 14, 7, 12, 8, 1, 5, 10, 6, 2, 5, 14, 9],  # complete designs
     [0, 11, 12, 2, 14, 9, 1, 10, 5, 7, 6, 2, 14, 8, 5]),
]


@pytest.mark.parametrize("seq_a,seq_b", COLLIDING)
def test_structurally_different_designs_get_different_keys(terrestrial, seq_a, seq_b):
    a, b = terrestrial.derive(seq_a), terrestrial.derive(seq_b)
    assert _refined_signature(a) != _refined_signature(b)  # certainly different designs
    assert design_key(a) != design_key(b)


def test_no_structural_collisions_in_random_derivations(terrestrial):
    """Every state of 400 random derivations: equal keys only for indistinguishable graphs."""
    rng = random.Random(7)
    by_key: dict[str, str] = {}
    for _ in range(400):
        g = initial_graph()
        for _ in range(40):
            options = terrestrial.applicable(g)
            if not options:
                break
            g = terrestrial.try_apply(g, rng.choice(options))
            sig = _refined_signature(g)
            assert by_key.setdefault(design_key(g), sig) == sig
    assert len(by_key) > 2000


@pytest.mark.parametrize("seed", range(5))
def test_key_invariant_under_permutation(designs, terrestrial, seed):
    rng = random.Random(seed)
    for g in designs.values():
        assert design_key(permuted(g, rng)) == design_key(g)
    # partial designs from random derivations
    for _ in range(10):
        g = initial_graph()
        for _ in range(rng.randint(1, 25)):
            app = terrestrial.applicable(g)
            if not app:
                break
            g = terrestrial.try_apply(g, rng.choice(app))
        assert design_key(permuted(g, rng)) == design_key(g)


def _changed(value, field):
    if isinstance(value, bool):
        return not value
    if isinstance(value, LinkShape):
        return LinkShape.CYLINDER if value != LinkShape.CYLINDER else LinkShape.CAPSULE
    if isinstance(value, JointType):
        return JointType.FREE if value != JointType.FREE else JointType.HINGE
    if isinstance(value, JointControlMode):
        return JointControlMode(1 - int(value))
    if isinstance(value, str):
        return value + "_x"
    if isinstance(value, float):
        return value + 0.125
    if isinstance(value, tuple):
        return (value[0] + 0.5,) + value[1:]
    raise AssertionError(f"no change for field {field} of type {type(value)}")


@pytest.mark.parametrize("field", NodeAttrs.FIELDS)
def test_key_sensitive_to_every_node_attribute(designs, field):
    for g in designs.values():
        base = design_key(g)
        for i in (0, len(g.nodes) // 2, len(g.nodes) - 1):
            attrs = g.nodes[i].attrs
            new = attrs.replace(**{field: _changed(getattr(attrs, field), field)})
            nodes = list(g.nodes)
            nodes[i] = Node(g.nodes[i].name, new)
            assert design_key(Graph(nodes, g.edges)) != base, (field, i)


@pytest.mark.parametrize("field", EdgeAttrs.FIELDS)
def test_key_sensitive_to_every_edge_attribute(designs, field):
    for g in designs.values():
        base = design_key(g)
        for k in (0, len(g.edges) // 2, len(g.edges) - 1):
            attrs = g.edges[k].attrs
            new = attrs.replace(**{field: _changed(getattr(attrs, field), field)})
            edges = list(g.edges)
            edges[k] = Edge(g.edges[k].tail, g.edges[k].head, new)
            assert design_key(Graph(g.nodes, edges)) != base, (field, k)


def test_key_sensitive_to_names_direction_and_multiplicity(designs):
    for g in designs.values():
        base = design_key(g)
        for i in range(len(g.nodes)):
            nodes = list(g.nodes)
            nodes[i] = Node(nodes[i].name + "_", nodes[i].attrs)
            assert design_key(Graph(nodes, g.edges)) != base
        for k, e in enumerate(g.edges):
            edges = list(g.edges)
            edges[k] = Edge(e.head, e.tail, e.attrs)  # reversed
            assert design_key(Graph(g.nodes, edges)) != base
        assert design_key(Graph(g.nodes, g.edges + (g.edges[0],))) != base  # extra parallel edge
        assert design_key(Graph(g.nodes, g.edges[1:])) != base
        assert design_key(Graph(g.nodes, g.edges, name="other")) != base


def test_key_small_float_changes_and_signed_zero():
    def one(length, pos):
        return Graph([Node("a", NodeAttrs(length=length, shape=LinkShape.CAPSULE)),
                      Node("b", NodeAttrs())], [Edge(0, 1, EdgeAttrs(joint_pos=pos))])
    assert design_key(one(0.1, 0.0)) != design_key(one(0.1 + 1e-15, 0.0))
    assert design_key(one(0.1, 0.0)) == design_key(one(0.1, -0.0))


_CHILD = """
import json, sys
from moghs.grammar import load_grammar, design_key
g = load_grammar()
seqs = json.loads(sys.argv[1])
print(json.dumps({name: design_key(g.derive(seq)) for name, seq in seqs.items()}))
"""


@pytest.mark.parametrize("hashseed", ["0", "1", "987654321"])
def test_key_stable_across_processes(designs, hashseed):
    env = dict(os.environ, PYTHONHASHSEED=hashseed,
               PYTHONPATH=os.pathsep.join(filter(None, [str(SRC), os.environ.get("PYTHONPATH")])))
    proc = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(README)], env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    keys = json.loads(proc.stdout)
    assert keys == {name: design_key(g) for name, g in designs.items()}
