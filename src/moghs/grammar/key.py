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


MAX_REFINEMENTS = 64


def design_key(g: Graph) -> str:
    """The design key of g as 16 hex digits (cached on the graph).

    Node signatures are refined Weisfeiler-Lehman style until the partition
    of nodes stops splitting: a node's signature absorbs its neighbours'
    signatures through every incoming and outgoing edge. RoboGrammar's own
    hash stops after one hop, which gives, for example, legs on the first and
    on the second of two identical body segments the same hash; the search
    would then merge different designs.
    """
    key = g._key
    if key is not None:
        return key
    nodes, edges = g.nodes, g.edges
    n = len(nodes)
    labels = [node_hash(node) for node in nodes]
    edge_h = [attrs_hash(e.attrs) for e in edges]
    ends = [(e.tail, e.head) for e in edges]
    classes = len(set(labels))
    for _ in range(min(n, MAX_REFINEMENTS)):
        in_acc = [0] * n
        out_acc = [0] * n
        for (t, h), ah in zip(ends, edge_h):
            in_acc[h] += _fmix(labels[t] ^ ah)
            out_acc[t] += _fmix((labels[h] + _GOLDEN) ^ ah)
        refined = [_combine(_combine(labels[i], in_acc[i] & MASK), out_acc[i] & MASK) for i in range(n)]
        new_classes = len(set(refined))
        labels = refined
        if new_classes == classes:
            break
        classes = new_classes
    node_total = sum(_fmix(x) for x in labels) & MASK
    edge_total = sum(_combine(_combine(labels[h], labels[t]), ah) for (t, h), ah in zip(ends, edge_h)) & MASK
    value = _combine(_combine(_combine(0, _name_hash(g.name)), node_total), edge_total)
    key = g._key = f"{value:016x}"
    return key
