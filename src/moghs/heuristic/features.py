"""GNN input of a (partial or complete) design: node features and adjacency.

This is RoboGrammar's ``Preprocessor.preprocess`` (spec search.md §3.1–§3.2,
grammar.md §6). Graph nodes of the network are the *links* of the kinematic
tree built from the design graph by ``build_normalized_robot`` (nonterminal
nodes become links of shape NONE with default attributes), in breadth-first
link order. Per link, 34 + |labels| values:

====== ==============================================================
0–3    joint type one-hot [NONE, FREE, HINGE, FIXED]
4      joint position on the parent (0 = start, 1 = end)
5–8    joint rotation relative to the parent (w, x, y, z), already mirrored
9–11   joint axis in the joint (child) frame
12–14  shape one-hot [NONE, CAPSULE, CYLINDER]
15–21  length, radius, density (mass-normalised), friction, kp, kd, torque
22–23  control mode one-hot [POSITION, VELOCITY]
24–26  world position of the link's start point (pivot)
27–30  world rotation (w, x, y, z)
31–33  joint axis in the world frame
34–    label one-hot over the grammar's label vocabulary
====== ==============================================================

The forward kinematics is the Preprocessor's, not Bullet's: the root sits at
the origin with identity rotation; a child's start point is
``parent_pos + R_parent·(L_parent·joint_pos, 0, 0)`` and its rotation is
``R_parent ⊗ conj(joint_rot)``. There is no feature scaling.

The adjacency is symmetric and binary, without self-loops:
``A[parent, child] = A[child, parent] = 1``.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import Callable, Sequence

import numpy as np
import torch

from moghs.grammar import Grammar, design_key
from moghs.grammar.types import Graph, JointControlMode, JointType, LinkShape
from moghs.robot.links import Robot, build_normalized_robot

NUM_BASE_FEATURES = 34  # everything before the label one-hot

# Column offsets (see the module docstring).
COL_JOINT_TYPE = 0
COL_JOINT_POS = 4
COL_JOINT_ROT = 5
COL_JOINT_AXIS = 9
COL_SHAPE = 12
COL_LENGTH = 15
COL_RADIUS = 16
COL_DENSITY = 17
COL_FRICTION = 18
COL_KP = 19
COL_KD = 20
COL_TORQUE = 21
COL_CONTROL_MODE = 22
COL_WORLD_POS = 24
COL_WORLD_ROT = 27
COL_WORLD_AXIS = 31
COL_LABEL = 34

DEFAULT_CACHE_SIZE = 200_000

Encoding = tuple[np.ndarray, np.ndarray]


def _one_hots(size: int) -> tuple[tuple[float, ...], ...]:
    """Row k is the one-hot of k among ``size`` values (indexed by the enums' values)."""
    return tuple(tuple(1.0 if i == k else 0.0 for i in range(size)) for k in range(size))


_JOINT_ONE_HOT = _one_hots(len(JointType))
_SHAPE_ONE_HOT = _one_hots(len(LinkShape))
_MODE_ONE_HOT = _one_hots(len(JointControlMode))
_ORIGIN = (0.0, 0.0, 0.0)
_IDENTITY = (1.0, 0.0, 0.0, 0.0)


def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def _unit(q):
    """q normalised, or None for the zero quaternion (which rotates nothing)."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0:
        return None
    return (w / n, x / n, y / n, z / n)


def _rotate_unit(u, v):
    """Rotate v by the unit quaternion u (None: leave v as it is)."""
    if u is None:
        return (float(v[0]), float(v[1]), float(v[2]))
    w, x, y, z = u
    vx, vy, vz = v
    # t = 2 u × v ; v' = v + w t + u × t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty),
            vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx))


def _rotate(q, v):
    """Rotate v by q, normalised first (numpy-quaternion's ``rotate_vectors``)."""
    return _rotate_unit(_unit(q), v)


class FeatureEncoder:
    """Encodes designs of one grammar as ``(X [N, F], A [N, N])`` float32 arrays.

    Encodings are cached per design key in a bounded LRU (``cache_size``
    entries; 0 disables the cache). Cached arrays are returned as-is and are
    read-only: copy before modifying.
    """

    def __init__(self, grammar: Grammar | Sequence[str], cache_size: int = DEFAULT_CACHE_SIZE):
        labels = grammar.label_vocabulary if isinstance(grammar, Grammar) else grammar
        self.labels: list[str] = list(labels)
        self._label_index = {label: i for i, label in enumerate(self.labels)}
        one_hots = _one_hots(len(self.labels))
        self._label_one_hot = {label: one_hots[i] for label, i in self._label_index.items()}
        self._no_label = (0.0,) * len(self.labels)
        self.num_features: int = NUM_BASE_FEATURES + len(self.labels)
        self.cache_size = int(cache_size)
        self._cache: OrderedDict[str, Encoding] = OrderedDict()
        self.hits = 0
        self.misses = 0

    def __repr__(self) -> str:
        return (f"FeatureEncoder(F={self.num_features}, labels={self.labels}, "
                f"cached={len(self._cache)})")

    # -- cache ---------------------------------------------------------------
    def clear_cache(self) -> None:
        self._cache.clear()

    def __len__(self) -> int:
        return len(self._cache)

    def encode(self, graph: Graph, key: str | None = None) -> Encoding:
        """``(X, A)`` of a design graph, cached by ``design_key(graph)``."""
        if self.cache_size <= 0:
            return self.encode_uncached(graph)
        if key is None:
            key = design_key(graph)
        enc = self._hit(key)
        return enc if enc is not None else self._add(key, graph)

    def encode_key(self, key: str, graph: Callable[[str], Graph]) -> Encoding:
        """``(X, A)`` of the design ``key``; ``graph(key)`` is called only on a cache miss.

        A search knows its states by key and may have to rebuild a state's graph from
        its derivation (its graph cache is bounded), so a cached encoding must not
        cost that rebuild.
        """
        if self.cache_size <= 0:
            return self.encode_uncached(graph(key))
        enc = self._hit(key)
        return enc if enc is not None else self._add(key, graph(key))

    def _hit(self, key: str) -> Encoding | None:
        enc = self._cache.get(key)
        if enc is not None:
            self._cache.move_to_end(key)
            self.hits += 1
        return enc

    def _add(self, key: str, graph: Graph) -> Encoding:
        self.misses += 1
        enc = self._cache[key] = self.encode_uncached(graph)
        if len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return enc

    def encode_many(self, graphs: Sequence[Graph]) -> list[Encoding]:
        return [self.encode(g) for g in graphs]

    # -- featurisation -------------------------------------------------------
    def encode_uncached(self, graph: Graph) -> Encoding:
        return self.encode_robot(build_normalized_robot(graph))

    def encode_robot(self, robot: Robot) -> Encoding:
        """Features of an already built (and mass-normalised) link tree.

        Rows are collected as one flat list of Python floats (one-hots are
        shared constant tuples) and converted once; the search encodes every
        child it scores, so per-link allocations matter.
        """
        links = robot.links
        n = len(links)
        adj = np.zeros((n, n), dtype=np.float32)
        pos: list[tuple] = [None] * n  # type: ignore[list-item]
        rot: list[tuple] = [None] * n  # type: ignore[list-item]
        # each world rotation is normalised once, for its own axis and its children's offsets
        unit: list[tuple | None] = [None] * n
        label_one_hot, no_label = self._label_one_hot, self._no_label
        flat: list[float] = []
        extend = flat.extend
        for i, link in enumerate(links):
            p = link.parent
            q = link.joint_rot
            if p < 0:
                pos_i = _ORIGIN
                rot_i = _IDENTITY
            else:
                adj[p, i] = 1.0
                adj[i, p] = 1.0
                off = _rotate_unit(unit[p], (links[p].length * link.joint_pos, 0.0, 0.0))
                pp = pos[p]
                pos_i = (pp[0] + off[0], pp[1] + off[1], pp[2] + off[2])
                rot_i = _qmul(rot[p], (q[0], -q[1], -q[2], -q[3]))
            pos[i] = pos_i
            rot[i] = rot_i
            unit[i] = unit_i = _unit(rot_i)
            axis = link.joint_axis
            # unknown labels get an all-zero one-hot
            extend((*_JOINT_ONE_HOT[link.joint_type], link.joint_pos, *q, *axis,
                    *_SHAPE_ONE_HOT[link.shape], link.length, link.radius, link.density,
                    link.friction, link.joint_kp, link.joint_kd, link.joint_torque,
                    *_MODE_ONE_HOT[link.control_mode], *pos_i, *rot_i, *_rotate_unit(unit_i, axis),
                    *label_one_hot.get(link.label, no_label)))
        x = np.fromiter(flat, dtype=np.float32, count=len(flat)).reshape(n, self.num_features)
        x.setflags(write=False)
        adj.setflags(write=False)
        return x, adj


def pad_batch(encodings: Sequence[Encoding], weights: np.ndarray | torch.Tensor | None = None
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Zero-pad a list of encodings to the largest graph of the batch.

    Returns ``x [B, Nmax, F(+m)]`` float32, ``adj [B, Nmax, Nmax]`` float32 and
    ``mask [B, Nmax]`` bool (True on real nodes). With ``weights [B, m]`` (or
    ``[m]``, shared by the whole batch), w is appended to every *real* node
    row; padding rows stay all-zero.
    """
    b = len(encodings)
    if b == 0:
        raise ValueError("pad_batch needs at least one encoding")
    f = encodings[0][0].shape[1]
    sizes = [enc[0].shape[0] for enc in encodings]
    nmax = max(sizes)
    w = None
    m = 0
    if weights is not None:
        if isinstance(weights, torch.Tensor):
            weights = weights.detach().cpu().numpy()
        w = np.asarray(weights)
        w = w.astype(np.float32, copy=False)
        if w.ndim == 1:
            w = np.broadcast_to(w, (b, w.shape[0]))
        if w.shape[0] != b:
            raise ValueError(f"weights have {w.shape[0]} rows for {b} encodings")
        m = w.shape[1]
    x = np.zeros((b, nmax, f + m), dtype=np.float32)
    adj = np.zeros((b, nmax, nmax), dtype=np.float32)
    mask = np.zeros((b, nmax), dtype=np.bool_)
    for i, ((xi, ai), n) in enumerate(zip(encodings, sizes)):
        x[i, :n, :f] = xi
        adj[i, :n, :n] = ai
        mask[i, :n] = True
        if m:
            x[i, :n, f:] = w[i]
    return torch.from_numpy(x), torch.from_numpy(adj), torch.from_numpy(mask)


def size_groups(sizes: Sequence[int], rows_per_design: int = 1, max_groups: int = 4,
                overhead: int = 300) -> list[np.ndarray]:
    """Designs grouped by graph size so that each group is padded only to its own largest.

    A batch padded to its largest graph spends level 1 of the network on padding rows:
    in a learning batch of the pool, graphs of 5 to 31 links are all padded to 31. The
    groups are contiguous runs of the sizes in increasing order (ties in input order),
    chosen to minimise the padded node rows, ``rows_per_design`` per design, plus
    ``overhead`` rows per group (the fixed cost of running level 1 once more, about
    1 ms on a laptop core). Returns the design indices of each group, smallest graphs
    first; one group holding every design when splitting does not pay.
    """
    n = len(sizes)
    if n == 0:
        return []
    order = np.argsort(np.asarray(sizes), kind="stable")
    distinct, counts = np.unique(np.asarray(sizes), return_counts=True)
    u = len(distinct)
    before = np.concatenate([[0], np.cumsum(counts)])  # designs below each distinct size
    inf = float("inf")
    # best[g][j]: cheapest split of the j smallest distinct sizes into g groups
    best = [[inf] * (u + 1) for _ in range(max_groups + 1)]
    cut = [[0] * (u + 1) for _ in range(max_groups + 1)]
    best[0][0] = 0.0
    for g in range(1, max_groups + 1):
        for j in range(1, u + 1):
            for i in range(g - 1, j):
                cost = (best[g - 1][i] + overhead
                        + (before[j] - before[i]) * rows_per_design * int(distinct[j - 1]))
                if cost < best[g][j]:
                    best[g][j], cut[g][j] = cost, i
    g = min(range(1, max_groups + 1), key=lambda k: (best[k][u], k))
    groups, j = [], u
    while g > 0:
        i = cut[g][j]
        groups.append(order[before[i]:before[j]])
        j, g = i, g - 1
    return groups[::-1]
