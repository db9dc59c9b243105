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
from .types import DEFAULT_NODE_ATTRS, Edge, EdgeAttrs, Graph, Node, NodeAttrs

_NODE_UPDATE_FIELDS = tuple(f for f in NodeAttrs.FIELDS)
_MEMO_LIMIT = 4096  # updated nodes remembered per rule; derivations need a few dozen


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


def lhs_signature(rule: Rule) -> tuple:
    """Everything matching and the dangling check depend on: the LHS node labels,
    its edges (ends and labels) and which LHS nodes are common. Rules with one
    signature (such as the ten joint rules) have the same matches in every graph."""
    lhs = rule.lhs
    common = {l for l, _ in rule.common_nodes}
    return (tuple(n.attrs.require_label for n in lhs.nodes),
            tuple((e.tail, e.head, e.attrs.require_label) for e in lhs.edges),
            tuple(i in common for i in range(len(lhs.nodes))))


class _Plan:
    """Matching plan of one LHS signature: for each LHS node, its label and edge constraints.

    A constraint (k, outgoing, label) says: an edge must exist between the
    images of this node and of earlier LHS node k (k <= this node), from this
    node to k when ``outgoing``, and with that label unless it is empty.
    Plans are shared by all rules of one signature, and a graph memoises its
    first applicable match per plan (``Graph._matches``).
    """

    __slots__ = ("labels", "constraints", "forward", "deleted", "lhs_edges")

    def __init__(self, signature: tuple):
        labels, lhs_edges, is_common = signature
        self.labels = list(labels)
        self.lhs_edges = lhs_edges  # (tail, head, require_label) per LHS edge
        self.constraints: list[list[tuple[int, bool, str]]] = [[] for _ in labels]
        # edges to later LHS nodes: (this node is the tail, label); used to prune candidates
        self.forward: list[list[tuple[bool, str]]] = [[] for _ in labels]
        for tail, head, label in lhs_edges:
            later = max(tail, head)
            other = head if later == tail else tail
            self.constraints[later].append((other, later == tail, label))
            if other != later:
                self.forward[other].append((other == tail, label))
        self.deleted = [i for i, common in enumerate(is_common) if not common]


class _Rewrite:
    """What :func:`apply_rule` needs of one rule, precomputed once.

    Output positions of RHS nodes are offsets from the number of untouched
    nodes: common nodes first (in ``rule.common_nodes`` order), then new ones.
    """

    __slots__ = ("common", "new_nodes", "common_edges", "new_edges", "_updated")

    def __init__(self, rule: Rule):
        rhs = rule.rhs
        offset: dict[int, int] = {}
        # (LHS node, attribute changes the rule makes to the target node's attributes)
        self.common: list[tuple[int, tuple]] = []
        for l, r in rule.common_nodes:
            offset[r] = len(offset)
            self.common.append((l, tuple(_common_changes(rhs.nodes[r].attrs).items())))
        self.new_nodes: list[Node] = []
        for r, node in enumerate(rhs.nodes):
            if r not in offset:
                offset[r] = len(offset)
                self.new_nodes.append(node)
        # (LHS edge, tail offset, head offset): the target edges matched by an LHS edge
        # are re-emitted with their own attributes between the RHS edge's ends
        self.common_edges: list[tuple[int, int, int]] = []
        common_rhs = set()
        for l, r in rule.common_edges:
            re_ = rhs.edges[r]
            common_rhs.add(r)
            self.common_edges.append((l, offset[re_.tail], offset[re_.head]))
        self.new_edges: list[tuple[int, int, EdgeAttrs]] = [
            (offset[re_.tail], offset[re_.head], re_.attrs)
            for r, re_ in enumerate(rhs.edges) if r not in common_rhs]
        # (common entry, id of target node) -> (target node, updated node)
        self._updated: dict[tuple[int, int], tuple[Node, Node]] = {}

    def updated_node(self, k: int, target: Node) -> Node:
        """The target node of common entry k after the rewrite, memoised per target.

        Derivations rewrite the same few node objects over and over (a rule's RHS
        nodes, earlier results of this function); reusing the result shares its
        attribute record, and with it the record's design-key hash, which is
        costly to compute. Nodes are immutable, so sharing is exact.
        """
        memo = self._updated
        entry = memo.get((k, id(target)))
        if entry is not None and entry[0] is target:
            return entry[1]
        attrs = _update_common(target.attrs, self.common[k][1])
        node = target if attrs is target.attrs else Node(target.name, attrs)
        if len(memo) >= _MEMO_LIMIT:
            memo.clear()
        memo[(k, id(target))] = (target, node)
        return node


_plans: dict[int, tuple[Rule, _Plan, _Rewrite]] = {}
_plans_by_signature: dict[tuple, _Plan] = {}


def _prepared(rule: Rule) -> tuple[Rule, _Plan, _Rewrite]:
    entry = _plans.get(id(rule))
    if entry is None or entry[0] is not rule:
        sig = lhs_signature(rule)
        plan = _plans_by_signature.get(sig)
        if plan is None:
            plan = _plans_by_signature[sig] = _Plan(sig)
        entry = _plans[id(rule)] = (rule, plan, _Rewrite(rule))
    return entry


def _plan(rule: Rule) -> _Plan:
    return _prepared(rule)[1]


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
    between = graph_index(g).between
    edges = g.edges
    out = []
    for tail, head, label in _plan(rule).lhs_edges:
        ks = between.get((match[tail], match[head]), ())
        out.append([k for k in ks if edges[k].attrs.label == label] if label else list(ks))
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


_UNKNOWN = object()


def first_applicable_match(rule: Rule, g: Graph) -> tuple[int, ...] | None:
    """The first applicable match, memoised on the graph per matching plan: the
    search asks for it in ``applicable`` and again in ``try_apply``, and rules of
    one signature share it (graphs are immutable, so the memo is exact)."""
    plan = _plan(rule)
    memo = g._matches
    if memo is None:
        memo = g._matches = {}
    m = memo.get(plan, _UNKNOWN)
    if m is _UNKNOWN:
        m = memo[plan] = next(applicable_matches(rule, g), None)
    return m


def _common_changes(rule_attrs: NodeAttrs) -> dict:
    """What a common node takes from the rule's RHS node: its non-default
    attributes, then the require_label → label rule (spec §3.4 step 2)."""
    changes = {}
    for f in _NODE_UPDATE_FIELDS:
        v = getattr(rule_attrs, f)
        if v != getattr(DEFAULT_NODE_ATTRS, f):
            changes[f] = v
    if rule_attrs.require_label:
        changes["label"] = rule_attrs.label
    changes["require_label"] = ""
    return changes


def _update_common(target: NodeAttrs, changes: tuple) -> NodeAttrs:
    """The target's attributes with the changes applied (the record itself when
    nothing changes, so unchanged nodes stay shared)."""
    for f, v in changes:
        if getattr(target, f) != v:
            return target.replace(**dict(changes))
    return target


def apply_rule(rule: Rule, g: Graph, match: tuple[int, ...]) -> Graph:
    """Rewrite g at an applicable match, with RoboGrammar's exact output order."""
    rewrite = _prepared(rule)[2]
    edge_lists = match_edges(rule, g, match)
    g_nodes = g.nodes
    matched_nodes = set(match)
    new_index: dict[int, int] = {}
    nodes: list[Node] = []
    for j, node in enumerate(g_nodes):
        if j not in matched_nodes:
            new_index[j] = len(nodes)
            nodes.append(node)
    base = len(nodes)  # RHS offsets start here
    for k, (l, _) in enumerate(rewrite.common):
        new_index[match[l]] = len(nodes)
        nodes.append(rewrite.updated_node(k, g_nodes[match[l]]))
    nodes.extend(rewrite.new_nodes)

    g_edges = g.edges
    in_match = {k for ks in edge_lists for k in ks}
    edges: list[Edge] = []
    for k, e in enumerate(g_edges):
        if k not in in_match:
            tail, head = new_index[e.tail], new_index[e.head]
            # edges are immutable: one whose ends keep their positions is shared
            edges.append(e if tail == e.tail and head == e.head else Edge(tail, head, e.attrs))
    for l, tail, head in rewrite.common_edges:
        for k in edge_lists[l]:
            edges.append(Edge(base + tail, base + head, g_edges[k].attrs))
    for tail, head, attrs in rewrite.new_edges:
        edges.append(Edge(base + tail, base + head, attrs))
    return Graph(nodes, edges)
