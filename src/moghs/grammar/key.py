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
    return _fmix((seed ^ (h + _GOLDEN + ((seed << 6) & MASK) + (seed >> 2))) & MASK)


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
    n = len(g.nodes)
    children: list[list[tuple[int, int]]] = [[] for _ in range(n)]
    indegree = [0] * n
    for e in g.edges:
        children[e.tail].append((attrs_hash(e.attrs), e.head))
        indegree[e.head] += 1
    order = _topological(children, indegree)
    if order is None:
        value = _refined(g)
    else:
        h = [0] * n
        for v in reversed(order):
            acc = _combine(node_hash(g.nodes[v]), indegree[v])
            for x in sorted(_combine(ah, h[c]) for ah, c in children[v]):
                acc = _combine(acc, x)
            h[v] = acc
        roots = sorted(h[v] for v in range(n) if indegree[v] == 0)
        value = _combine(0, _name_hash(g.name))
        for r in roots:
            value = _combine(value, r)
    key = g._key = f"{value:016x}"
    return key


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
