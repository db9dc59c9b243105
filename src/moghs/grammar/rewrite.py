"""Graph rewriting with RoboGrammar's exact semantics (spec grammar.md §3).

Three orders must be reproduced bit for bit, because they decide which match
is "first" and therefore which segment gets the legs: matches come in
lexicographic order of target node indices; a rewrite emits untouched nodes
first, then common nodes in rule order, then new nodes; edges follow the same
pattern. Candidate pruning below (neighbours of already-matched nodes, label
indices) only skips target nodes that would fail the checks, so it keeps the
lexicographic order while making matching linear in practice.
"""

from __future__ import annotations

from typing import Iterator

from .rules import Rule
from .types import DEFAULT_NODE_ATTRS, Edge, Graph, Node, NodeAttrs

_NODE_UPDATE_FIELDS = tuple(f for f in NodeAttrs.FIELDS)


class _Index:
    """Adjacency and label lookups of one target graph, built once per graph."""

    __slots__ = ("out_edges", "in_edges", "by_label", "between", "ends_by_label")

    def __init__(self, g: Graph):
        n = len(g.nodes)
        self.out_edges: list[list[int]] = [[] for _ in range(n)]
        self.in_edges: list[list[int]] = [[] for _ in range(n)]
        self.between: dict[tuple[int, int], list[int]] = {}
        for k, e in enumerate(g.edges):
            self.out_edges[e.tail].append(k)
            self.in_edges[e.head].append(k)
            self.between.setdefault((e.tail, e.head), []).append(k)
        self.by_label: dict[str, list[int]] = {}
        for i, node in enumerate(g.nodes):
            self.by_label.setdefault(node.attrs.label, []).append(i)
        # (is tail, edge label) -> sorted nodes with such an edge; label "" means any edge
        ends: dict[tuple[bool, str], set[int]] = {}
        for e in g.edges:
            for label in ("", e.attrs.label):
                ends.setdefault((True, label), set()).add(e.tail)
                ends.setdefault((False, label), set()).add(e.head)
        self.ends_by_label = {k: sorted(v) for k, v in ends.items()}


def graph_index(g: Graph) -> _Index:
    idx = g._index
    if idx is None:
        idx = g._index = _Index(g)
    return idx


class _Plan:
    """Per-rule matching plan: for each LHS node, its label and edge constraints.

    A constraint (k, outgoing, label) says: an edge must exist between the
    images of this node and of earlier LHS node k (k <= this node), from this
    node to k when ``outgoing``, and with that label unless it is empty.
    """

    __slots__ = ("labels", "constraints", "forward", "deleted", "common_lhs")

    def __init__(self, rule: Rule):
        lhs = rule.lhs
        self.labels = [n.attrs.require_label for n in lhs.nodes]
        self.constraints: list[list[tuple[int, bool, str]]] = [[] for _ in lhs.nodes]
        # edges to later LHS nodes: (this node is the tail, label); used to prune candidates
        self.forward: list[list[tuple[bool, str]]] = [[] for _ in lhs.nodes]
        for e in lhs.edges:
            later = max(e.tail, e.head)
            other = e.head if later == e.tail else e.tail
            self.constraints[later].append((other, later == e.tail, e.attrs.require_label))
            if other != later:
                self.forward[other].append((other == e.tail, e.attrs.require_label))
        common = {l for l, _ in rule.common_nodes}
        self.common_lhs = common
        self.deleted = [i for i in range(len(lhs.nodes)) if i not in common]


_plans: dict[int, tuple[Rule, _Plan]] = {}


def _plan(rule: Rule) -> _Plan:
    entry = _plans.get(id(rule))
    if entry is None or entry[0] is not rule:
        entry = (rule, _Plan(rule))
        _plans[id(rule)] = entry
    return entry[1]


def _edge_ok(g: Graph, idx: _Index, tail: int, head: int, label: str) -> bool:
    ks = idx.between.get((tail, head))
    if not ks:
        return False
    if not label:
        return True
    edges = g.edges
    return any(edges[k].attrs.label == label for k in ks)


def find_matches(rule: Rule, g: Graph) -> Iterator[tuple[int, ...]]:
    """All matches of the rule's LHS in g, as tuples of target node indices, in
    lexicographic order (spec §3.1). Dangling edges are not checked here."""
    plan = _plan(rule)
    idx = graph_index(g)
    nodes = g.nodes
    n_lhs = len(plan.labels)
    assign: list[int] = [0] * n_lhs
    used: set[int] = set()

    def candidates(i: int):
        cons = plan.constraints[i]
        for k, outgoing, _ in cons:
            if k < i:
                img = assign[k]
                if outgoing:  # edge from node i to node k: i's image is a tail into img
                    return sorted({g.edges[e].tail for e in idx.in_edges[img]})
                return sorted({g.edges[e].head for e in idx.out_edges[img]})
        label = plan.labels[i]
        if label:
            return idx.by_label.get(label, ())
        fwd = plan.forward[i]
        if fwd:  # only nodes that have the edges this LHS node needs can match
            lists = [idx.ends_by_label.get(key, ()) for key in fwd]
            if len(lists) == 1:
                return lists[0]
            common = set(lists[0]).intersection(*lists[1:])
            return sorted(common)
        return range(len(nodes))

    def search(i: int):
        label = plan.labels[i]
        cons = plan.constraints[i]
        for j in candidates(i):
            if j in used:
                continue
            if label and nodes[j].attrs.label != label:
                continue
            ok = True
            for k, outgoing, elabel in cons:
                img = j if k == i else assign[k]
                if outgoing:
                    ok = _edge_ok(g, idx, j, img, elabel)
                else:
                    ok = _edge_ok(g, idx, img, j, elabel)
                if not ok:
                    break
            if not ok:
                continue
            assign[i] = j
            if i + 1 == n_lhs:
                yield tuple(assign)
            else:
                used.add(j)
                yield from search(i + 1)
                used.discard(j)

    return search(0)


def match_edges(rule: Rule, g: Graph, match: tuple[int, ...]) -> list[list[int]]:
    """For each LHS edge, every target edge between the images that satisfies its
    require_label, in target edge order (parallel edges are all captured)."""
    idx = graph_index(g)
    out = []
    for e in rule.lhs.edges:
        ks = idx.between.get((match[e.tail], match[e.head]), ())
        label = e.attrs.require_label
        out.append([k for k in ks if not label or g.edges[k].attrs.label == label])
    return out


def is_applicable(rule: Rule, g: Graph, match: tuple[int, ...],
                  edge_lists: list[list[int]] | None = None) -> bool:
    """The dangling-edge condition: deleting the match's non-common nodes must not
    leave an unmatched edge without an endpoint (spec §3.2)."""
    plan = _plan(rule)
    if not plan.deleted:
        return True
    if edge_lists is None:
        edge_lists = match_edges(rule, g, match)
    matched = {k for ks in edge_lists for k in ks}
    idx = graph_index(g)
    for i in plan.deleted:
        t = match[i]
        for k in idx.out_edges[t]:
            if k not in matched:
                return False
        for k in idx.in_edges[t]:
            if k not in matched:
                return False
    return True


def applicable_matches(rule: Rule, g: Graph) -> Iterator[tuple[int, ...]]:
    for m in find_matches(rule, g):
        if is_applicable(rule, g, m):
            yield m


def first_applicable_match(rule: Rule, g: Graph) -> tuple[int, ...] | None:
    return next(applicable_matches(rule, g), None)


def _update_common(target: NodeAttrs, rule_attrs: NodeAttrs) -> NodeAttrs:
    """Copy the rule node's non-default attributes onto the target, then apply the
    require_label → label rule (spec §3.4 step 2)."""
    changes = {}
    for f in _NODE_UPDATE_FIELDS:
        v = getattr(rule_attrs, f)
        if v != getattr(DEFAULT_NODE_ATTRS, f):
            changes[f] = v
    if rule_attrs.require_label:
        changes["label"] = rule_attrs.label
    changes["require_label"] = ""
    if all(getattr(target, f) == v for f, v in changes.items()):
        return target
    return target.replace(**changes)


def apply_rule(rule: Rule, g: Graph, match: tuple[int, ...]) -> Graph:
    """Rewrite g at an applicable match, with RoboGrammar's exact output order."""
    edge_lists = match_edges(rule, g, match)
    matched_nodes = set(match)
    new_index: dict[int, int] = {}
    nodes: list[Node] = []
    for j, node in enumerate(g.nodes):
        if j not in matched_nodes:
            new_index[j] = len(nodes)
            nodes.append(node)
    rhs_result: dict[int, int] = {}
    rhs = rule.rhs
    for l, r in rule.common_nodes:
        target = g.nodes[match[l]]
        attrs = _update_common(target.attrs, rhs.nodes[r].attrs)
        rhs_result[r] = len(nodes)
        new_index[match[l]] = len(nodes)
        nodes.append(target if attrs is target.attrs else Node(target.name, attrs))
    for r, node in enumerate(rhs.nodes):
        if r not in rhs_result:
            rhs_result[r] = len(nodes)
            nodes.append(node)

    in_match = {k for ks in edge_lists for k in ks}
    edges: list[Edge] = []
    for k, e in enumerate(g.edges):
        if k not in in_match:
            edges.append(Edge(new_index[e.tail], new_index[e.head], e.attrs))
    common_rhs = set()
    for l, r in rule.common_edges:
        re_ = rhs.edges[r]
        common_rhs.add(r)
        t, h = rhs_result[re_.tail], rhs_result[re_.head]
        for k in edge_lists[l]:
            edges.append(Edge(t, h, g.edges[k].attrs))
    for r, re_ in enumerate(rhs.edges):
        if r not in common_rhs:
            edges.append(Edge(rhs_result[re_.tail], rhs_result[re_.head], re_.attrs))
    return Graph(nodes, edges)
