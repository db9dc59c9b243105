"""The design DAG of MOGHS: per-state Pareto fronts and invalid marking (spec search.md §4.5–§4.6).

Identical graphs reached by different rule orders share a key, so states form
a DAG. Each state keeps the non-dominated reward vectors of the evaluated
designs below it; a new vector climbs to the parents only while it is not
weakly dominated there, which is exact (a vector dominated at a node is
dominated at every ancestor, whose front contains that node's front).

Every mutation is appended to an operation log; replaying the log rebuilds
the same DAG (same pool order too), which is how a killed run resumes
without pickling a large structure every episode.
"""

from __future__ import annotations

import numpy as np

from .pareto import merge_front


class DagNode:
    __slots__ = ("parents", "listed_by", "children", "invalid", "min_depth", "front", "r_eval")

    def __init__(self, depth: int):
        self.parents: dict[str, None] = {}  # rollout transitions into this node (ordered set)
        self.listed_by: dict[str, None] = {}  # expanded states that have this node as a child
        self.children: tuple[str, ...] | None = None  # all children, once expanded
        self.invalid: str | None = None  # the reason, once invalid
        self.min_depth = depth
        self.front: np.ndarray | None = None  # [k, m]
        self.r_eval: np.ndarray | None = None


class DesignDAG:
    def __init__(self, m: int, root: str):
        self.m = m
        self.root = root
        self.nodes: dict[str, DagNode] = {root: DagNode(0)}
        self.pool: list[str] = []  # nodes with a non-empty front, in order of first front
        self.log: list[tuple] = []

    # -- queries ---------------------------------------------------------
    def node(self, key: str, depth: int = 0) -> DagNode:
        n = self.nodes.get(key)
        if n is None:
            n = self.nodes[key] = DagNode(depth)
        return n

    def is_invalid(self, key: str) -> bool:
        n = self.nodes.get(key)
        return n is not None and n.invalid is not None

    def front(self, key: str) -> np.ndarray | None:
        n = self.nodes.get(key)
        return None if n is None else n.front

    @property
    def exhausted(self) -> bool:
        """The initial state is invalid: no valid design is left anywhere."""
        return self.nodes[self.root].invalid is not None

    # -- mutations (each logged) -------------------------------------------
    def expand(self, key: str, children: tuple[str, ...]) -> None:
        """Record all children of a state (they decide the upward invalid rule)."""
        n = self.node(key)
        if n.children is not None:
            return
        self.log.append(("x", key, list(children)))
        n.children = tuple(children)
        for c in children:
            self.node(c, n.min_depth + 1).listed_by[key] = None
        if children and all(self.is_invalid(c) for c in children):
            self._invalidate(key, "every child is invalid")

    def add_edge(self, parent: str, child: str, depth: int, derivation=None) -> None:
        """A transition observed in a rollout; merges the child's front into the parent.

        ``derivation`` (the rules that first reached the child) is logged with
        the child's first transition, so that a resumed run can rebuild the
        graph of any state that may later need features.
        """
        self.node(parent, depth - 1)
        c = self.node(child, depth)
        new_edge = parent not in c.parents
        if not new_edge and depth >= c.min_depth:
            return
        first = not c.parents
        self.log.append(("e", parent, child, depth, list(derivation) if first and derivation is not None else None))
        if depth < c.min_depth:
            c.min_depth = depth
        if new_edge:
            c.parents[parent] = None
            if c.front is not None:
                self.propagate(parent, c.front)

    def evaluated(self, key: str, vector) -> None:
        """An evaluation of design ``key``: keep the component-wise max, propagate it."""
        v = np.asarray(vector, dtype=float)
        self.log.append(("v", key, v.tolist()))
        n = self.node(key)
        n.r_eval = v if n.r_eval is None else np.maximum(n.r_eval, v)
        self.propagate(key, n.r_eval[None, :])

    def mark_invalid(self, key: str, reason: str) -> None:
        if self.is_invalid(key):
            return
        self.log.append(("i", key, reason))
        self._invalidate(key, reason)

    def propagate(self, key: str, vectors: np.ndarray) -> None:
        work = [(key, np.asarray(vectors, dtype=float))]
        while work:
            k, vs = work.pop()
            n = self.nodes[k]
            had_front = n.front is not None
            front, added = merge_front(n.front if had_front else np.zeros((0, self.m)), vs)
            if len(added) == 0:
                continue
            n.front = front
            if not had_front and n.invalid is None:
                self.pool.append(k)
            for p in n.parents:
                work.append((p, added))

    def _invalidate(self, key: str, reason: str) -> None:
        work = [(key, reason)]
        while work:
            k, why = work.pop()
            n = self.nodes[k]
            if n.invalid is not None:
                continue
            n.invalid = why
            if n.front is not None and k in self.pool:  # never train on invalid states
                self.pool.remove(k)
            for p in dict.fromkeys([*n.parents, *n.listed_by]):
                pn = self.nodes[p]
                if pn.invalid is None and pn.children is not None and \
                        all(self.is_invalid(c) for c in pn.children):
                    work.append((p, "every child is invalid"))

    # -- persistence ---------------------------------------------------------
    def take_log(self) -> list[tuple]:
        log, self.log = self.log, []
        return log

    def replay(self, log, on_derivation=None, keep_log: bool = False) -> None:
        """Apply logged operations (from :meth:`take_log`) in order.

        ``keep_log``: log the operations that changed something, as if they had been made
        here (a forked design worker's operations merged into the driver's DAG); otherwise
        the log is left empty (a resumed run, whose records already hold them).
        """
        for op in log:
            kind = op[0]
            if kind == "x":
                self.expand(op[1], tuple(op[2]))
            elif kind == "e":
                if op[4] is not None and on_derivation is not None:
                    on_derivation(op[2], op[4])
                self.add_edge(op[1], op[2], op[3], op[4])
            elif kind == "v":
                self.evaluated(op[1], op[2])
            elif kind == "i":
                self.mark_invalid(op[1], op[2])
            else:
                raise ValueError(f"unknown DAG operation {kind!r}")
        if not keep_log:
            self.log = []

    # -- learning targets (spec §4.7) -----------------------------------------
    def targets(self, keys: list[str], weights: np.ndarray) -> np.ndarray:
        """For each state and weight, the front vector that maximises w·r: [len(keys), n_w, m]."""
        fronts = [self.nodes[k].front for k in keys]
        fmax = max(len(f) for f in fronts)
        padded = np.zeros((len(keys), fmax, self.m))
        mask = np.zeros((len(keys), fmax), dtype=bool)
        for i, f in enumerate(fronts):
            padded[i, :len(f)] = f
            mask[i, :len(f)] = True
        scores = np.einsum("bfm,wm->bwf", padded, weights)
        scores[~np.broadcast_to(mask[:, None, :], scores.shape)] = -np.inf
        best = scores.argmax(axis=2)  # first index wins ties
        return np.take_along_axis(padded[:, None, :, :], best[:, :, None, None], axis=2)[:, :, 0, :]
