"""Graph rewriting (spec grammar.md §3): matching order, the dangling check,
first-match choice, the common-node label rule, parallel edges, output order.

Besides hand-built cases, matching and rewriting are compared with a small,
deliberately naive reference written straight from the spec (brute force over
all injective assignments, in lexicographic order), on random graphs and on
graphs reached by random derivations, for every rule of every grammar.
"""

from __future__ import annotations

import itertools
import random

import pytest

from moghs.grammar import (Edge, EdgeAttrs, Graph, GrammarError, JointType, LinkShape, Node,
                           NodeAttrs, RuleNotApplicableError, UnknownRuleError, apply_rule,
                           applicable_matches, find_matches, first_applicable_match,
                           initial_graph, is_applicable, load_grammar, parse_grammar)

from conftest import REFERENCE_GRAMMARS

DEFAULT_NODE = NodeAttrs()


# -- a naive reference implementation of spec §3 --------------------------------

def ref_edge_lists(rule, g, match):
    out = []
    for e in rule.lhs.edges:
        req = e.attrs.require_label
        out.append([k for k, t in enumerate(g.edges)
                    if t.tail == match[e.tail] and t.head == match[e.head]
                    and (not req or t.attrs.label == req)])
    return out


def ref_matches(rule, g):
    """§3.1 by brute force: permutations of range(n) come in lexicographic order."""
    lhs = rule.lhs
    out = []
    for assign in itertools.permutations(range(len(g.nodes)), len(lhs.nodes)):
        if any(n.attrs.require_label and g.nodes[assign[i]].attrs.label != n.attrs.require_label
               for i, n in enumerate(lhs.nodes)):
            continue
        if all(ref_edge_lists(rule, g, assign)[k] for k in range(len(lhs.edges))):
            out.append(assign)
    return out


def ref_applicable(rule, g, match):
    """§3.2: no edge outside the match's edge images may touch a deleted node."""
    common = {l for l, _ in rule.common_nodes}
    deleted = {match[i] for i in range(len(rule.lhs.nodes)) if i not in common}
    matched = {k for ks in ref_edge_lists(rule, g, match) for k in ks}
    return not any((e.tail in deleted or e.head in deleted) and k not in matched
                   for k, e in enumerate(g.edges))


def ref_apply(rule, g, match):
    """§3.4, as a list of (name, attrs tuple) nodes and (tail, head, attrs tuple) edges."""
    lists = ref_edge_lists(rule, g, match)
    result_of_target = {}
    nodes = []
    for j, n in enumerate(g.nodes):
        if j not in match:
            result_of_target[j] = len(nodes)
            nodes.append((n.name, n.attrs.as_tuple()))
    result_of_rhs = {}
    for l, r in rule.common_nodes:
        target = g.nodes[match[l]]
        ra = rule.rhs.nodes[r].attrs
        values = {f: getattr(target.attrs, f) for f in NodeAttrs.FIELDS}
        for f in NodeAttrs.FIELDS:
            if getattr(ra, f) != getattr(DEFAULT_NODE, f):
                values[f] = getattr(ra, f)
        if ra.require_label:
            values["label"] = ra.label
        values["require_label"] = ""
        result_of_target[match[l]] = result_of_rhs[r] = len(nodes)
        nodes.append((target.name, NodeAttrs(**values).as_tuple()))
    for r, n in enumerate(rule.rhs.nodes):
        if r not in result_of_rhs:
            result_of_rhs[r] = len(nodes)
            nodes.append((n.name, n.attrs.as_tuple()))
    in_match = {k for ks in lists for k in ks}
    edges = [(result_of_target[e.tail], result_of_target[e.head], e.attrs.as_tuple())
             for k, e in enumerate(g.edges) if k not in in_match]
    common_r = set()
    for l, r in rule.common_edges:
        common_r.add(r)
        re_ = rule.rhs.edges[r]
        for k in lists[l]:
            edges.append((result_of_rhs[re_.tail], result_of_rhs[re_.head],
                          g.edges[k].attrs.as_tuple()))
    for r, re_ in enumerate(rule.rhs.edges):
        if r not in common_r:
            edges.append((result_of_rhs[re_.tail], result_of_rhs[re_.head], re_.attrs.as_tuple()))
    return nodes, edges


def signature(g):
    return ([(n.name, n.attrs.as_tuple()) for n in g.nodes],
            [(e.tail, e.head, e.attrs.as_tuple()) for e in g.edges])


# -- graph builders ----------------------------------------------------------------

def node(name, label="", **attrs):
    return Node(name, NodeAttrs(label=label, **attrs))


def edge(tail, head, label="", **attrs):
    return Edge(tail, head, EdgeAttrs(label=label, **attrs))


def random_graph(rng, node_labels, edge_labels, max_nodes=7, max_edges=9):
    n = rng.randint(1, max_nodes)
    nodes = [node(rng.choice(["a", "body", "tail", "x"]), rng.choice(node_labels)) for _ in range(n)]
    edges = []
    for _ in range(rng.randint(0, max_edges)):
        t, h = rng.randrange(n), rng.randrange(n)
        edges.append(edge(t, h, rng.choice(edge_labels), joint_type=rng.choice(list(JointType)),
                          joint_pos=rng.choice([0.5, 1.0])))
        if rng.random() < 0.2:  # a parallel edge
            edges.append(edge(t, h, rng.choice(edge_labels), mirror=True))
    return Graph(nodes, edges)


def grammar_labels(grammar):
    node_labels = sorted({n.attrs.require_label for r in grammar.rules for n in r.lhs.nodes})
    edge_labels = sorted({e.attrs.require_label for r in grammar.rules for e in r.lhs.edges}
                         | {"other"})
    return node_labels + ["zzz"], edge_labels


def derivation_states(grammar, rng, n_derivations=15, depth=30):
    for _ in range(n_derivations):
        g = initial_graph()
        for _ in range(depth):
            yield g
            app = grammar.applicable(g)
            if not app:
                break
            g = grammar.try_apply(g, rng.choice(app))
        yield g


def check_against_reference(grammar, g):
    before = signature(g)
    for rule in grammar.rules:
        got = list(find_matches(rule, g))
        want = ref_matches(rule, g)
        assert got == want, f"{rule.name}: matches {got} != {want}"
        applicable = [m for m in want if ref_applicable(rule, g, m)]
        assert list(applicable_matches(rule, g)) == applicable, rule.name
        assert first_applicable_match(rule, g) == (applicable[0] if applicable else None)
        for m in applicable:
            assert signature(apply_rule(rule, g, m)) == ref_apply(rule, g, m), (rule.name, m)
        out = grammar.try_apply(g, rule.index)
        if applicable:
            assert signature(out) == ref_apply(rule, g, applicable[0])
        else:
            assert out is None
    assert grammar.applicable(g) == [r.index for r in grammar.rules
                                     if any(ref_applicable(r, g, m) for m in ref_matches(r, g))]
    assert signature(g) == before, "rewriting must not modify its input graph"


@pytest.mark.parametrize("name", sorted(REFERENCE_GRAMMARS))
def test_against_reference_on_random_graphs(name, reference_grammar_path):
    grammar = load_grammar(reference_grammar_path(name))
    node_labels, edge_labels = grammar_labels(grammar)
    rng = random.Random(f"random-graphs-{name}")
    for _ in range(60):
        check_against_reference(grammar, random_graph(rng, node_labels, edge_labels))


@pytest.mark.parametrize("name", sorted(REFERENCE_GRAMMARS))
def test_against_reference_on_derivations(name, reference_grammar_path):
    grammar = load_grammar(reference_grammar_path(name))
    rng = random.Random(f"derivations-{name}")
    for g in derivation_states(grammar, rng, n_derivations=6, depth=20):
        if len(g.nodes) <= 9:  # keep the brute force cheap
            check_against_reference(grammar, g)


# -- matching order ----------------------------------------------------------------

def test_matches_are_lexicographic_in_lhs_order(terrestrial):
    """Rule 10 (parent, child): ordered by parent index, then child index, not by edge order."""
    rule = terrestrial.rules[10]
    g = Graph([node("b", "body") for _ in range(5)],
              [edge(3, 1, "body_joint"), edge(2, 0, "body_joint"), edge(1, 4, "body_joint"),
               edge(2, 4, "body_joint"), edge(0, 3, "limb_joint"), edge(4, 0, "")])
    assert list(find_matches(rule, g)) == [(1, 4), (2, 0), (2, 4), (3, 1)]
    assert first_applicable_match(rule, g) == (1, 4)
    out = terrestrial.try_apply(g, 10)
    # parent (node 1) and child (node 4) move to the end, in rule order: 1 -> 3, 4 -> 4.
    assert [(out.nodes[e.tail].name, e.tail, e.head, e.attrs.joint_type)
            for e in out.edges][-1] == ("b", 3, 4, JointType.FIXED)
    assert out.nodes[3] is g.nodes[1] and out.nodes[4] is g.nodes[4]


def test_lhs_node_order_is_file_order_not_alphabetical():
    """A rule whose LHS mentions 'zeta' before 'alpha': tuples are (zeta, alpha)."""
    rule = parse_grammar("""
        digraph r {
          subgraph L { zeta [require_label="z"]; alpha [require_label="a"]; zeta -> alpha }
          subgraph R { zeta; alpha }
        }""").rules[0]
    assert [n.name for n in rule.lhs.nodes] == ["zeta", "alpha"]
    g = Graph([node("n0", "a"), node("n1", "z"), node("n2", "a"), node("n3", "z")],
              [edge(3, 0), edge(1, 2), edge(1, 0)])
    assert list(find_matches(rule, g)) == [(1, 0), (1, 2), (3, 0)]


def test_matching_ignores_other_attributes_and_extra_edges(terrestrial):
    rule = terrestrial.rules[4]  # limb (req limb), parent -> limb
    g = Graph([node("p", "", shape=LinkShape.CAPSULE, length=3.0), node("l", "limb"),
               node("q", "whatever")],
              [edge(0, 1, "anything", joint_type=JointType.HINGE), edge(2, 0), edge(0, 2)])
    assert list(find_matches(rule, g)) == [(1, 0)]


def test_edge_direction_matters(terrestrial):
    rule = terrestrial.rules[10]
    g = Graph([node("a", "body"), node("b", "body")], [edge(1, 0, "body_joint")])
    assert list(find_matches(rule, g)) == [(1, 0)]


def test_matching_is_injective():
    rule = parse_grammar("""
        digraph r {
          subgraph L { a [require_label="x"]; b [require_label="x"] }
          subgraph R { a; b }
        }""").rules[0]
    g = Graph([node("n", "x"), node("n", "y"), node("n", "x")], [])
    assert list(find_matches(rule, g)) == [(0, 2), (2, 0)]
    assert list(find_matches(rule, Graph([node("n", "x")], []))) == []


# -- the dangling check (apr24, where bodies are replaced) ---------------------------

@pytest.fixture(scope="module")
def apr24(reference_grammar_path):
    return load_grammar(reference_grammar_path("apr24"))


def test_dangling_edge_blocks_replacement(apr24, terrestrial):
    """apr24 rule 3 deletes the body node: an extra child edge would dangle."""
    rule = apr24.rules[3]
    assert [n.name for n in rule.lhs.nodes] == ["body", "parent", "child"]
    g = Graph([node("p", "head"), node("body", "body"), node("c1", "tail"), node("c2", "limb")],
              [edge(0, 1, "body_joint"), edge(1, 2, "body_joint"), edge(1, 3)])
    assert list(find_matches(rule, g)) == [(1, 0, 2), (1, 0, 3)]
    assert not any(is_applicable(rule, g, m) for m in find_matches(rule, g))
    assert first_applicable_match(rule, g) is None
    assert apr24.try_apply(g, 3) is None
    assert 2 not in apr24.applicable(g) and 3 not in apr24.applicable(g)
    assert 3 not in apr24.count_matches(g)
    # In apr30 the body is a common node (relabelled, not deleted): no dangling check.
    assert terrestrial.try_apply(g, 3) is not None
    # Remove the extra edge and apr24's rule applies.
    g2 = Graph(g.nodes, g.edges[:2])
    assert list(applicable_matches(rule, g2)) == [(1, 0, 2)]
    out = apr24.try_apply(g2, 3)
    # c2 untouched; then the common nodes parent, child; then the new body_link.
    assert [n.name for n in out.nodes] == ["c2", "p", "c1", "body_link"]
    assert [(out.nodes[e.tail].name, out.nodes[e.head].name, e.attrs.label)
            for e in out.edges] == [("body_link", "c1", "body_joint"),  # child_edges first
                                    ("p", "body_link", "body_joint")]


def test_dangling_incoming_edge(apr24):
    """apr24 rule 5 (end_limb) deletes the limb: a second parent edge dangles."""
    g = Graph([node("k", "limb_link"), node("limb", "limb"), node("m", "")],
              [edge(0, 1), edge(2, 1)])
    assert list(find_matches(apr24.rules[5], g)) == [(1, 0), (1, 2)]
    assert apr24.try_apply(g, 5) is None


def test_parallel_edges_are_not_dangling(apr24):
    """Both parallel body->child edges map to the one LHS edge, so nothing dangles."""
    g = Graph([node("p", "head"), node("body", "body"), node("c", "tail")],
              [edge(0, 1, "body_joint"), edge(1, 2, "a"), edge(1, 2, "b", mirror=True)])
    out = apr24.try_apply(g, 3)
    assert out is not None
    assert [(out.nodes[e.tail].name, out.nodes[e.head].name, e.attrs.label, e.attrs.mirror)
            for e in out.edges] == [("body_link", "c", "a", False), ("body_link", "c", "b", True),
                                    ("p", "body_link", "body_joint", False)]


def test_apr24_natural_derivation_respects_replacement(apr24):
    g = apr24.derive([0])  # head -> body -> tail
    assert apr24.count_matches(g)[3] == 1
    out = apr24.try_apply(g, 3)
    assert [n.name for n in out.nodes] == ["head", "tail", "body_link"]
    assert [(out.nodes[e.tail].name, out.nodes[e.head].name) for e in out.edges] == [
        ("body_link", "tail"), ("head", "body_link")]
    assert out.nodes[2].attrs.shape == LinkShape.CAPSULE


# -- first-match choice -------------------------------------------------------------

def test_first_applicable_match_skips_inapplicable_earlier_matches(apr24):
    g = Graph([node("h", "head"), node("b1", "body"), node("b2", "body"), node("t", "tail"),
               node("x", "limb")],
              [edge(0, 1, "body_joint"), edge(1, 2, "body_joint"), edge(2, 3, "body_joint"),
               edge(1, 4)])
    rule = apr24.rules[3]
    assert next(find_matches(rule, g)) == (1, 0, 2)  # b1 first, but it would dangle
    assert first_applicable_match(rule, g) == (2, 1, 3)
    out = apr24.try_apply(g, 3)
    assert signature(out) == signature(apply_rule(rule, g, (2, 1, 3)))
    assert [n.name for n in out.nodes] == ["h", "x", "b1", "t", "body_link"]


def test_try_apply_uses_the_first_of_several_matches(terrestrial):
    g = Graph([node("t", "x"), node("b", "body"), node("c", "body")], [])
    out = terrestrial.try_apply(g, 3)  # make_body_without_legs
    assert [(n.name, n.attrs.label, n.attrs.shape) for n in out.nodes] == [
        ("t", "x", LinkShape.NONE), ("c", "body", LinkShape.NONE), ("b", "", LinkShape.CAPSULE)]
    assert terrestrial.count_matches(g) == {2: 2, 3: 2}


def test_not_applicable_and_unknown_rules(terrestrial):
    g = initial_graph()
    assert terrestrial.try_apply(g, 5) is None
    with pytest.raises(RuleNotApplicableError) as info:
        terrestrial.derive([0, 1, 0])
    err = info.value
    assert (err.step, err.rule_index, err.rule_name) == (2, 0, "make_robot")
    assert err.applicable == terrestrial.applicable(terrestrial.derive([0, 1]))
    assert isinstance(err, GrammarError)
    with pytest.raises(RuleNotApplicableError):
        terrestrial.derivation([0, 0])
    for bad in (-1, 20, 1000):
        with pytest.raises(UnknownRuleError):
            terrestrial.try_apply(g, bad)
        with pytest.raises(GrammarError):
            terrestrial.derive([bad])


# -- common-node updates (§3.4 step 2) ----------------------------------------------

LABEL_RULES = parse_grammar("""
digraph overwrite_with_empty {
  subgraph L { n [require_label="x"] }
  subgraph R { n }
}
digraph overwrite_with_label {
  subgraph L { n [require_label="x"] }
  subgraph R { n [label="y", shape=cylinder, length=0.3] }
}
digraph no_require_keeps_label {
  subgraph L { n [require_label="x"]; n -> m }
  subgraph R { n [label="y"]; m }
}
digraph no_require_sets_label {
  subgraph L { n [require_label="x"]; n -> m }
  subgraph R { n; m [label="new", radius=0.2] }
}
digraph cannot_reset_to_default {
  subgraph L { n [require_label="x"] }
  subgraph R { n [label="x", length=1.0, radius=0.05] }
}
digraph attrs_written_on_l_apply {
  subgraph L { n [require_label="x", length=0.3] }
  subgraph R { n }
}
""", "labels.dot")


def _apply_named(rule_name, g):
    rule = next(r for r in LABEL_RULES.rules if r.name == rule_name)
    return LABEL_RULES.try_apply(g, rule.index)


def test_require_label_overwrites_label_even_with_empty():
    g = Graph([node("t", "x", length=0.5)], [])
    out = _apply_named("overwrite_with_empty", g)
    a = out.nodes[0].attrs
    assert (out.nodes[0].name, a.label, a.require_label, a.length) == ("t", "", "", 0.5)


def test_require_label_overwrites_label_and_copies_non_defaults():
    g = Graph([node("t", "x", length=0.5, radius=0.1)], [])
    a = _apply_named("overwrite_with_label", g).nodes[0].attrs
    assert (a.label, a.shape, a.length, a.radius) == ("y", LinkShape.CYLINDER, 0.3, 0.1)


def test_common_node_without_require_label():
    g = Graph([node("t", "x"), node("u", "keep", density=2.0)], [edge(0, 1)])
    out = _apply_named("no_require_keeps_label", g)
    # m has no require_label and no label: the target's label and attributes stay.
    assert [(n.name, n.attrs.label, n.attrs.density) for n in out.nodes] == [
        ("t", "y", 1.0), ("u", "keep", 2.0)]
    assert out.nodes[1] is g.nodes[1]  # unchanged nodes are shared, not copied
    out = _apply_named("no_require_sets_label", g)
    # m has a label but no require_label: the label is set; n's label becomes "".
    assert [(n.name, n.attrs.label, n.attrs.radius) for n in out.nodes] == [
        ("t", "", 0.05), ("u", "new", 0.2)]


def test_attributes_cannot_be_reset_to_default():
    g = Graph([node("t", "x", length=0.5, radius=0.1)], [])
    a = _apply_named("cannot_reset_to_default", g).nodes[0].attrs
    assert (a.label, a.length, a.radius) == ("x", 0.5, 0.1)


def test_attributes_written_on_the_l_copy_apply():
    g = Graph([node("t", "x")], [])
    a = _apply_named("attrs_written_on_l_apply", g).nodes[0].attrs
    assert (a.label, a.length, a.require_label) == ("", 0.3, "")


def test_apr30_label_rules(terrestrial):
    g = terrestrial.derive([0])
    out = terrestrial.try_apply(g, 2)  # make_body_with_legs
    labels = [(n.name, n.attrs.label) for n in out.nodes]
    assert labels == [("head", "head"), ("tail", "tail"), ("body", ""), ("limb_mount", ""),
                      ("limb_link", "limb_link"), ("limb", "limb")]
    out = terrestrial.try_apply(g, 1)  # append_body: tail keeps its label
    assert [(n.name, n.attrs.label) for n in out.nodes] == [
        ("head", "head"), ("tail", "tail"), ("body", "body"), ("body", "body")]


# -- parallel edges and edge order ---------------------------------------------------

def test_parallel_edges_are_all_moved_with_their_attributes(terrestrial):
    """append_body: every parent->tail edge becomes parent->body, keeping its attributes."""
    g = Graph([node("body", "body"), node("tail", "tail")],
              [edge(0, 1, "body_joint", joint_type=JointType.HINGE, joint_axis=(0, 1, 0)),
               edge(0, 1, "other", mirror=True)])
    out = terrestrial.try_apply(g, 1)
    assert [n.name for n in out.nodes] == ["tail", "body", "body"]
    assert [(e.tail, e.head) for e in out.edges] == [(1, 2), (1, 2), (2, 0)]
    assert out.edges[0].attrs is g.edges[0].attrs and out.edges[1].attrs is g.edges[1].attrs
    assert out.edges[2].attrs.label == "body_joint"
    assert out.edges[2].attrs.joint_type == JointType.NONE


def test_parallel_edges_are_all_deleted(terrestrial):
    """end_head deletes every head->child edge; the limb_mount pair shows the same for legs."""
    g = Graph([node("head", "head"), node("b", "body")],
              [edge(0, 1, "body_joint"), edge(0, 1, "x", joint_type=JointType.FIXED)])
    out = terrestrial.try_apply(g, 7)
    assert [n.name for n in out.nodes] == ["b"] and out.edges == ()


def test_labelled_lhs_edge_captures_only_matching_parallel_edges(terrestrial):
    g = Graph([node("a", ""), node("b", "")],
              [edge(0, 1, "other"), edge(0, 1, "body_joint"), edge(0, 1, "body_joint", mirror=True)])
    out = terrestrial.try_apply(g, 10)  # make_fixed_body_joint
    assert [(e.tail, e.head, e.attrs.label, e.attrs.joint_type) for e in out.edges] == [
        (0, 1, "other", JointType.NONE), (0, 1, "", JointType.FIXED)]


def test_rewrite_output_order(terrestrial):
    """Untouched nodes first, then common nodes in rule order, then new nodes; edges alike."""
    g = terrestrial.derive([0, 1, 1])  # H b1 b2 b3 T ; order after steps: H b1 T b2 b3
    names = [n.name for n in g.nodes]
    assert names == ["head", "body", "tail", "body", "body"]
    out = terrestrial.try_apply(g, 1)  # matches tail=2, parent=4
    assert first_applicable_match(terrestrial.rules[1], g) == (2, 4)
    assert [n.name for n in out.nodes] == ["head", "body", "body", "tail", "body", "body"]
    assert out.nodes[0] is g.nodes[0] and out.nodes[1] is g.nodes[1] and out.nodes[2] is g.nodes[3]
    assert out.nodes[3] is g.nodes[2] and out.nodes[4] is g.nodes[4]
    assert signature(out) == ref_apply(terrestrial.rules[1], g, (2, 4))
    assert out.name == ""


def test_numpy_integer_rule_indices(terrestrial):
    """Searches often hold actions as numpy integers (argmax, rng.choice). Such an index
    must behave like the equal int, not be reported as "rule index 0 is out of range"."""
    np = pytest.importorskip("numpy")
    g = terrestrial.derive([0])
    for index in (np.int64(1), np.int32(1), np.intp(1)):
        out = terrestrial.try_apply(g, index)
        assert out is not None
        assert signature(out) == signature(terrestrial.try_apply(g, 1))
    assert signature(terrestrial.derive(np.array([0, 1]))) == signature(terrestrial.derive([0, 1]))
