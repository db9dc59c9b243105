"""Pareto dominance, non-dominated filtering, front merging and the Pareto archive.

Every objective is **maximised** (spec search.md §4). For reward vectors a, b:

* ``a`` *dominates* ``b`` when ``a >= b`` in every component and ``a > b`` in
  at least one;
* ``a`` *weakly dominates* ``b`` when ``a >= b`` in every component (so every
  vector weakly dominates itself).

Fronts in the search are tiny (≲ 50 points) but the functions here run on
every DAG transition (§4.5), so they are plain numpy with pairwise
broadcasting and no Python loop over points for small inputs. Vectors are
handled as ``float64``; NaN is rejected where a vector enters long-lived
state (:class:`ParetoArchive`), because it would make every comparison false.

Duplicate vectors: a set of vectors keeps one copy of each distinct vector,
the **first occurrence** (:func:`non_dominated`, :func:`merge_front`). The
archive is keyed by design, not by vector: two *different* designs with equal
vectors are both non-dominated and both kept (§4.8 rejects only dominated
vectors); :meth:`ParetoArchive.points` with ``unique=True`` gives the set.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Sequence
from typing import Any

import numpy as np

__all__ = [
    "dominates",
    "weakly_dominates",
    "non_dominated",
    "merge_front",
    "ParetoArchive",
]

# Above this many points non_dominated switches from the O(n^2 m)-memory
# all-pairs test to a sort-and-sweep that only compares against the kept set.
_PAIRWISE_MAX = 256


def as_points(points: Any, m: int | None = None, name: str = "points") -> np.ndarray:
    """``points`` as a float64 array [n, m]; a flat vector is one point, empty gives [0, m]."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.size == 0:
        if m is None:
            m = arr.shape[-1] if arr.ndim == 2 else 0
        return np.empty((0, m), dtype=np.float64)
    if arr.ndim == 1:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2:
        raise ValueError(f"{name}: expected an array of points [n, m], got shape {arr.shape}")
    if m is not None and arr.shape[1] != m:
        raise ValueError(f"{name}: expected {m} objectives, got {arr.shape[1]}")
    return arr



def dominates(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> bool:
    """True when ``a >= b`` everywhere and ``a > b`` somewhere (maximisation)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"vectors of different shapes: {a.shape} vs {b.shape}")
    return bool(np.all(a >= b) and np.any(a > b))


def weakly_dominates(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> bool:
    """True when ``a >= b`` everywhere (maximisation); every vector weakly dominates itself."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"vectors of different shapes: {a.shape} vs {b.shape}")
    return bool(np.all(a >= b))


def _ge(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[len(a), len(b)] bool: a[i] >= b[j] in every component (a[i] weakly dominates b[j]).

    One broadcast comparison per objective: for m ≲ 4 this is several times
    faster than comparing [n, n, m] blocks and reducing over the last axis.
    """
    if a.shape[1] == 0:
        return np.ones((len(a), len(b)), dtype=bool)
    ge = a[:, None, 0] >= b[None, :, 0]
    for c in range(1, a.shape[1]):
        ge &= a[:, None, c] >= b[None, :, c]
    return ge


_UPPER = np.triu(np.ones((_PAIRWISE_MAX, _PAIRWISE_MAX), dtype=bool), k=1)
_UPPER.setflags(write=False)


def _nd_pairwise(p: np.ndarray) -> np.ndarray:
    n = len(p)
    ge = _ge(p, p)  # ge[j, i]: p[j] weakly dominates p[i]
    ge_t = ge.T
    strict = ge & ~ge_t  # p[j] dominates p[i]
    upper = _UPPER[:n, :n] if n <= _PAIRWISE_MAX else np.triu(np.ones((n, n), dtype=bool), k=1)
    equal_earlier = ge & ge_t & upper  # p[j] == p[i] with j < i
    removed = (strict | equal_earlier).any(axis=0)
    return np.flatnonzero(~removed)


def _nd_sweep(p: np.ndarray) -> np.ndarray:
    # Lexicographically descending, stable: a dominator of p[i], and an earlier
    # duplicate of it, always come before i. A point is removed iff some kept
    # point weakly dominates it (transitivity makes the kept set sufficient).
    order = np.lexsort(tuple(-p[:, c] for c in range(p.shape[1] - 1, -1, -1)))
    kept = np.empty_like(p)
    kept_idx = np.empty(len(p), dtype=np.intp)
    n_kept = 0
    for i in order:
        row = p[i]
        if n_kept and (kept[:n_kept] >= row).all(axis=1).any():
            continue
        kept[n_kept] = row
        kept_idx[n_kept] = i
        n_kept += 1
    return np.sort(kept_idx[:n_kept])


def non_dominated(points: Any) -> np.ndarray:
    """Indices (ascending) of the non-dominated points of ``points`` [n, m].

    A point is kept when no other point dominates it; of several equal points
    only the first occurrence is kept. ``points[non_dominated(points)]`` is the
    Pareto front as a set, in input order.
    """
    p = as_points(points)
    n = len(p)
    if n <= 1:
        return np.arange(n, dtype=np.intp)
    if n <= _PAIRWISE_MAX:
        return _nd_pairwise(p)
    return _nd_sweep(p)


def merge_front(front: Any, new: Any) -> tuple[np.ndarray, np.ndarray]:
    """Merge the reward vectors ``new`` [k, m] into the non-dominated ``front``.

    ``front`` is a list of vectors (tuples) or an array [f, m] and must already
    be non-dominated without duplicates (as every front this function returns
    is). Returns ``(front', added)`` as float64 arrays:

    * ``added`` [a, m]: the vectors of ``new`` that enter the front, in the
      order of ``new``: those not weakly dominated by any vector of ``front``,
      not dominated by another vector of ``new`` and not equal to an earlier
      vector of ``new``. These are what §4.5's propagation pushes to the
      parents; when it is empty the front is unchanged and propagation stops.
    * ``front'`` = ND(front ∪ new): the old members that no added vector
      dominates (in their old order), followed by ``added``.

    Dropping a vector of ``new`` that another vector of ``new`` dominates
    keeps propagation exact: the dominating one is pushed to every ancestor
    as well, so the dropped one would be dominated there too.

    No copies are made where none is needed: ``front'`` is ``front`` itself
    (as a float64 array) when nothing is added, and ``added`` may be ``new``
    or a view of it. Treat the results as read-only.
    """
    new_arr = np.asarray(new, dtype=np.float64)
    f_arr = np.asarray(front, dtype=np.float64)
    m = None
    if new_arr.size:
        m = new_arr.shape[-1]
    elif f_arr.size:
        m = f_arr.shape[-1]
    elif new_arr.ndim == 2:
        m = new_arr.shape[1]
    elif f_arr.ndim == 2:
        m = f_arr.shape[1]
    f = as_points(f_arr, m)
    n = as_points(new_arr, m)
    if len(n) == 0:
        return f, n
    if len(f):
        # Drop new vectors that some front member weakly dominates.
        covered = _ge(f, n).any(axis=0)
        if covered.all():
            return f, n[:0]
        if covered.any():
            n = n[~covered]
    if len(n) > 1:
        n = n[non_dominated(n)]
    if len(f) == 0:
        return n.copy(), n
    # No added vector equals a front member, so ">= everywhere" is domination.
    beaten = _ge(n, f).any(axis=0)
    kept = f[~beaten] if beaten.any() else f
    return np.concatenate([kept, n], axis=0), n


class ParetoArchive:
    """Non-dominated set of evaluated designs, keyed by design key (§4.8).

    Each member is ``(key, rule_sequence, vector)``. A design that is inserted
    again (re-evaluation, §4.4) gets the component-wise max of all its
    vectors so far; the archive remembers that best vector for every key ever
    inserted, members or not, so a re-evaluation can lift a previously
    rejected design onto the front. The first rule sequence seen for a key is
    kept. Members keep their insertion order; a member whose vector improves
    moves to the end.
    """

    def __init__(self, m: int) -> None:
        if int(m) < 1:
            raise ValueError(f"number of objectives must be >= 1, got {m}")
        self.m = int(m)
        # key -> (rules, best vector so far), for every inserted key.
        self._best: dict[Hashable, tuple[tuple[int, ...], tuple[float, ...]]] = {}
        # Member keys in order; the values live in _best.
        self._members: dict[Hashable, None] = {}
        self._points: np.ndarray | None = None  # cache of member vectors

    def __len__(self) -> int:
        return len(self._members)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._members

    def best_vector(self, key: Hashable) -> tuple[float, ...] | None:
        """The component-wise max of every vector inserted for ``key`` (None if never inserted)."""
        entry = self._best.get(key)
        return None if entry is None else entry[1]

    def _check_vector(self, vector: Any) -> np.ndarray:
        v = np.asarray(vector, dtype=np.float64).reshape(-1)
        if v.shape != (self.m,):
            raise ValueError(f"expected a vector of {self.m} objectives, got shape {np.shape(vector)}")
        if np.isnan(v).any():
            raise ValueError(f"reward vector contains NaN: {v.tolist()}")
        return v

    def insert(self, key: Hashable, rules: Iterable[int], vector: Any) -> bool:
        """Insert an evaluation of design ``key``; True when the archive (members or their vectors) changed."""
        v = self._check_vector(vector)
        prev = self._best.get(key)
        if prev is not None:
            rule_seq = prev[0]
            old = np.asarray(prev[1], dtype=np.float64)
            v = np.maximum(v, old)
            if np.array_equal(v, old):
                return False  # nothing new for this design
        else:
            rule_seq = tuple(int(r) for r in rules)
        vec = tuple(float(x) for x in v)
        self._best[key] = (rule_seq, vec)
        # The design's own older vector is superseded (the new one dominates it).
        was_member = key in self._members
        if was_member:
            del self._members[key]
            self._points = None
        pts = self.points()
        keys = list(self._members)
        if len(keys):
            ge = (pts >= v).all(axis=1)
            le = (pts <= v).all(axis=1)
            if (ge & ~le).any():  # some member dominates v
                if was_member:  # cannot happen: v dominates the design's old member vector
                    raise AssertionError("improved member vector became dominated")
                return False
            beaten = le & ~ge  # members v dominates
            for i in np.flatnonzero(beaten):
                del self._members[keys[i]]
        self._members[key] = None
        self._points = None
        return True

    def members(self) -> list[tuple[Hashable, tuple[int, ...], tuple[float, ...]]]:
        """The members as ``(key, rule_sequence, vector)`` in archive order."""
        return [(k, *self._best[k]) for k in self._members]

    def keys(self) -> list[Hashable]:
        return list(self._members)

    def points(self, unique: bool = False) -> np.ndarray:
        """Member vectors as a float64 array [n, m], aligned with :meth:`members`.

        With ``unique=True`` equal vectors of different designs appear once
        (first member), which is the front as a set, e.g. for the metrics.
        """
        if self._points is None:
            if self._members:
                self._points = np.array([self._best[k][1] for k in self._members], dtype=np.float64)
            else:
                self._points = np.empty((0, self.m), dtype=np.float64)
            self._points.setflags(write=False)
        if unique and len(self._points) > 1:
            _, first = np.unique(self._points, axis=0, return_index=True)
            return self._points[np.sort(first)]
        return self._points

    def to_rows(self) -> list[dict[str, Any]]:
        """One dict per member for ``pareto.csv``: ``key, rule_seq, reward_1..reward_m``.

        ``rule_seq`` is the rule indices separated by spaces (readable by
        ``moghs.grammar.parse_rule_sequence``).
        """
        rows = []
        for key, rules, vec in self.members():
            row: dict[str, Any] = {"key": key, "rule_seq": " ".join(str(r) for r in rules)}
            for i, x in enumerate(vec, start=1):
                row[f"reward_{i}"] = x
            rows.append(row)
        return rows

    def state_dict(self) -> dict[str, Any]:
        """Plain JSON-able state (keys must be JSON-able themselves, e.g. the hex design keys)."""
        return {
            "m": self.m,
            "entries": [[k, list(r), list(v)] for k, (r, v) in self._best.items()],
            "members": list(self._members),
        }

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> ParetoArchive:
        """Rebuild an archive from :meth:`state_dict` output (also after a JSON round-trip)."""
        arc = cls(int(state["m"]))
        for k, r, v in state["entries"]:
            vec = tuple(float(x) for x in v)
            if len(vec) != arc.m:
                raise ValueError(f"entry {k!r}: expected {arc.m} objectives, got {len(vec)}")
            arc._best[k] = (tuple(int(x) for x in r), vec)
        for k in state["members"]:
            if k not in arc._best:
                raise ValueError(f"member {k!r} has no entry")
            arc._members[k] = None
        return arc

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ParetoArchive):
            return NotImplemented
        return (self.m == other.m and self._best == other._best
                and list(self._members) == list(other._members))

    def __repr__(self) -> str:
        return f"ParetoArchive(m={self.m}, members={len(self._members)}, designs={len(self._best)})"
