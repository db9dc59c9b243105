"""Design keys: an order-invariant identity for partial and complete designs.

The search stores keys in its run database and merges states reached by
different rule orders into one DAG node, so a key must be (a) invariant under
node and edge permutation, (b) sensitive to node names, every attribute and
edge direction, and (c) stable across processes and Python versions.

The structure follows RoboGrammar's ``std::hash<Graph>`` (spec grammar.md §5):
per node, the node's own hash combined with the sums of the hashes of its
incoming and outgoing edge attributes; per edge, the hashes of both endpoint
nodes and its attributes; the graph key combines the two sums. Primitive
hashes come from BLAKE2b over a canonical text form (floats as ``repr``),
never Python's salted ``hash()``. Like the original it is not an isomorphism
test; with 64-bit values a collision among a million designs has a
probability of about 3e-8.
"""

from __future__ import annotations

import hashlib

from .types import EdgeAttrs, Graph, Node, NodeAttrs

MASK = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15


def _blake(text: str) -> int:
    return int.from_bytes(hashlib.blake2b(text.encode("utf-8"), digest_size=8).digest(), "little")


def _fmix(h: int) -> int:
    """MurmurHash3's 64-bit finaliser: spreads every input bit over the output."""
    h ^= h >> 33
    h = (h * 0xFF51AFD7ED558CCD) & MASK
    h ^= h >> 33
    h = (h * 0xC4CEB93FE53B5CA9) & MASK
    h ^= h >> 33
    return h


def _combine(seed: int, h: int) -> int:
    """``_fmix`` of boost's hash_combine step. The finaliser is written out here
    rather than called: design keys make tens of millions of these calls."""
    h = (seed ^ (h + _GOLDEN + ((seed << 6) & MASK) + (seed >> 2))) & MASK
    h ^= h >> 33
    h = (h * 0xFF51AFD7ED558CCD) & MASK
    h ^= h >> 33
    h = (h * 0xC4CEB93FE53B5CA9) & MASK
    return h ^ (h >> 33)


def _canonical(values: tuple) -> str:
    parts = []
    for v in values:
        if isinstance(v, tuple):
            parts.append("(" + ",".join(repr(float(x)) for x in v) + ")")
        elif isinstance(v, bool):
            parts.append("T" if v else "F")
        elif isinstance(v, float):
            parts.append(repr(v + 0.0))  # -0.0 and 0.0 hash alike
        elif isinstance(v, int):
            parts.append(str(int(v)))
        else:
            parts.append(repr(v))
    return "|".join(parts)


def attrs_hash(attrs: NodeAttrs | EdgeAttrs) -> int:
    h = attrs._stable
    if h is None:
        tag = "N" if isinstance(attrs, NodeAttrs) else "E"
        h = attrs._stable = _blake(tag + _canonical(attrs.as_tuple()))
    return h


_name_cache: dict[str, int] = {}


def _name_hash(name: str) -> int:
    h = _name_cache.get(name)
    if h is None:
        h = _name_cache[name] = _blake("name|" + name)
    return h


def node_hash(node: Node) -> int:
    h = node._stable
    if h is None:
        h = node._stable = _combine(_combine(0, _name_hash(node.name)), attrs_hash(node.attrs))
    return h


def design_key(g: Graph) -> str:
    """The design key of g as 16 hex digits (cached on the graph).

    Design graphs are rooted DAGs (trees with parallel mirror edges), so each
    node is hashed bottom-up from its own attributes, its in-degree and the
    sorted multiset of (edge attributes, child hash) of its out-edges, and the
    key combines the hashes of the roots. That is order-invariant and, unlike
    RoboGrammar's one-hop hash, tells apart designs that differ anywhere in the
    tree: legs on the first or on the second of two identical body segments,
    say. A graph with a cycle (no grammar makes one) falls back to iterated
    neighbourhood refinement.
    """
    key = g._key
    if key is not None:
        return key
    nodes = g.nodes
    n = len(nodes)
    children: list[list[tuple[int, int]]] = [[] for _ in range(n)]
    indegree = [0] * n
    for e in g.edges:
        attrs = e.attrs
        ah = attrs._stable
        if ah is None:
            ah = attrs_hash(attrs)
        children[e.tail].append((ah, e.head))
        indegree[e.head] += 1
    order = _topological(children, indegree)
    value = _refined(g) if order is None else _tree_value(g, order, children, indegree)
    key = g._key = f"{value:016x}"
    return key


def _tree_value(g: Graph, order: list[int], children: list[list[tuple[int, int]]],
                indegree: list[int]) -> int:
    """The key value of an acyclic graph: subtree hashes bottom-up, then the roots."""
    combine = _combine
    nodes = g.nodes
    h = [0] * len(nodes)
    for v in reversed(order):
        node = nodes[v]
        nh = node._stable
        if nh is None:
            nh = node_hash(node)
        acc = combine(nh, indegree[v])
        kids = children[v]
        if kids:
            if len(kids) == 1:
                ah, c = kids[0]
                acc = combine(acc, combine(ah, h[c]))
            else:
                for x in sorted([combine(ah, h[c]) for ah, c in kids]):
                    acc = combine(acc, x)
        h[v] = acc
    value = _combine(0, _name_hash(g.name))
    for r in sorted([h[v] for v in range(len(nodes)) if indegree[v] == 0]):
        value = combine(value, r)
    return value


def _topological(children, indegree) -> list[int] | None:
    remaining = list(indegree)
    order = [v for v in range(len(indegree)) if remaining[v] == 0]
    i = 0
    while i < len(order):
        for _, c in children[order[i]]:
            remaining[c] -= 1
            if remaining[c] == 0:
                order.append(c)
        i += 1
    return order if len(order) == len(indegree) else None


def _refined(g: Graph) -> int:
    """Neighbourhood refinement until the node partition is stable (cyclic graphs)."""
    n = len(g.nodes)
    labels = [node_hash(node) for node in g.nodes]
    ends = [(e.tail, e.head, attrs_hash(e.attrs)) for e in g.edges]
    classes = len(set(labels))
    for _ in range(n):
        in_acc, out_acc = [0] * n, [0] * n
        for t, h, ah in ends:
            in_acc[h] += _fmix(labels[t] ^ ah)
            out_acc[t] += _fmix((labels[h] + _GOLDEN) ^ ah)
        labels = [_combine(_combine(labels[i], in_acc[i] & MASK), out_acc[i] & MASK) for i in range(n)]
        if len(set(labels)) == classes:
            break
        classes = len(set(labels))
    value = _combine(0, _name_hash(g.name))
    value = _combine(value, sum(_fmix(x) for x in labels) & MASK)
    return _combine(value, sum(_combine(_combine(labels[h], labels[t]), ah) for t, h, ah in ends) & MASK)
