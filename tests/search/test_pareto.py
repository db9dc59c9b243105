"""Dominance, non-dominated filtering, front merging and the Pareto archive (spec search.md §4.4, §4.5, §4.8)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from moghs.search.pareto import (
    ParetoArchive,
    _nd_pairwise,
    _nd_sweep,
    dominates,
    merge_front,
    non_dominated,
    weakly_dominates,
)

SETTINGS = settings(max_examples=200, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


# ---------------------------------------------------------------- brute force

def bf_dominates(a, b):
    return all(x >= y for x, y in zip(a, b)) and any(x > y for x, y in zip(a, b))


def bf_weak(a, b):
    return all(x >= y for x, y in zip(a, b))


def bf_non_dominated(points):
    """O(n^2): i is kept iff no point dominates it and no earlier point equals it."""
    pts = [tuple(map(float, p)) for p in points]
    keep = []
    for i, p in enumerate(pts):
        if any(bf_dominates(q, p) for q in pts):
            continue
        if any(pts[j] == p for j in range(i)):
            continue
        keep.append(i)
    return keep


@st.composite
def point_sets(draw, max_n=40, lo=-2, hi=4):
    m = draw(st.integers(1, 4))
    n = draw(st.integers(0, max_n))
    pts = draw(st.lists(st.tuples(*[st.integers(lo, hi)] * m), min_size=n, max_size=n))
    return m, pts


def as_array(pts, m):
    return np.array(pts, dtype=float).reshape(-1, m)


# ---------------------------------------------------------------- dominance

def test_dominance_basics():
    assert dominates((2, 1), (1, 1))
    assert dominates([2.0, 2.0, 0.0], [1.0, 2.0, -1.0])
    assert not dominates((1, 1), (1, 1))  # a vector never dominates itself
    assert not dominates((2, 0), (1, 1))  # incomparable
    assert not dominates((1, 1), (2, 1))
    assert weakly_dominates((1, 1), (1, 1))
    assert weakly_dominates((2, 1), (1, 1))
    assert not weakly_dominates((2, 0), (1, 1))
    assert dominates(np.array([-1.0]), np.array([-2.0]))  # maximisation, negatives
    with pytest.raises(ValueError):
        dominates((1, 2), (1, 2, 3))


@SETTINGS
@given(st.tuples(st.integers(-2, 2), st.integers(-2, 2), st.integers(-2, 2)),
       st.tuples(st.integers(-2, 2), st.integers(-2, 2), st.integers(-2, 2)))
def test_dominance_matches_brute_force(a, b):
    assert dominates(a, b) == bf_dominates(a, b)
    assert weakly_dominates(a, b) == bf_weak(a, b)
    assert weakly_dominates(a, b) == (dominates(a, b) or tuple(a) == tuple(b))


# ---------------------------------------------------------------- non_dominated

def test_non_dominated_small_cases():
    pts = np.array([[1, 3], [2, 2], [1, 3], [3, 1], [0, 0], [2, 2], [1, 1]], dtype=float)
    assert non_dominated(pts).tolist() == [0, 1, 3]
    assert non_dominated(np.empty((0, 2))).tolist() == []
    assert non_dominated([[5.0, 5.0]]).tolist() == [0]
    assert non_dominated([[1, 1], [1, 1], [1, 1]]).tolist() == [0]
    # one objective: only the first maximum survives
    assert non_dominated([[1], [3], [2], [3]]).tolist() == [1]


@SETTINGS
@given(point_sets())
def test_non_dominated_matches_brute_force(data):
    m, pts = data
    p = as_array(pts, m)
    expected = bf_non_dominated(pts)
    got = non_dominated(p)
    assert got.tolist() == expected
    if len(p):
        assert _nd_pairwise(p).tolist() == expected
        assert _nd_sweep(p).tolist() == expected


def test_non_dominated_large_input_uses_sweep():
    rng = np.random.default_rng(0)
    p = rng.integers(0, 30, size=(600, 3)).astype(float)
    p[::7] = p[1::7][: len(p[::7])]  # plenty of duplicates
    got = non_dominated(p)  # n > 256: sort-and-sweep path
    assert got.tolist() == _nd_pairwise(p).tolist()
    assert got.tolist() == bf_non_dominated(p.tolist())


# ---------------------------------------------------------------- merge_front

def bf_added(front, new):
    """new vectors not weakly dominated by the front, not dominated within new, first copy only."""
    out = []
    for i, v in enumerate(new):
        v = tuple(map(float, v))
        if any(bf_weak(f, v) for f in front):
            continue
        if any(bf_dominates(w, v) for w in new):
            continue
        if any(tuple(map(float, new[j])) == v for j in range(i)):
            continue
        out.append(v)
    return out


def as_set(arr):
    return sorted(tuple(map(float, r)) for r in np.asarray(arr, dtype=float).tolist())


@SETTINGS
@given(point_sets(max_n=25), st.data())
def test_merge_front_equals_full_recomputation(data, draw):
    m, pts = data
    front_pts = [pts[i] for i in bf_non_dominated(pts)]
    new = draw.draw(st.lists(st.tuples(*[st.integers(-2, 4)] * m), max_size=12))
    front_in = [tuple(map(float, f)) for f in front_pts]  # list-of-tuples form
    f2, added = merge_front(front_in, as_array(new, m))
    f2_arr, added_arr = merge_front(as_array(front_pts, m), as_array(new, m))  # array form
    assert np.array_equal(f2, f2_arr) and np.array_equal(added, added_arr)

    union = front_pts + new
    expected_front = as_set(np.array([union[i] for i in bf_non_dominated(union)], dtype=float).reshape(-1, m))
    assert as_set(f2) == expected_front
    assert len(f2) == len(expected_front)  # no duplicates
    assert [tuple(r) for r in added.tolist()] == bf_added(front_pts, new)
    assert added.shape[1:] == (m,) and f2.shape[1:] == (m,)
    # added is exactly what is new in the front; the old survivors come first, in order
    n_old = len(f2) - len(added)
    assert np.array_equal(f2[n_old:], added)
    survivors = [tuple(map(float, f)) for f in front_pts
                 if not any(bf_dominates(a, f) for a in added.tolist())]
    assert [tuple(r) for r in f2[:n_old].tolist()] == survivors


@SETTINGS
@given(point_sets(max_n=30), st.integers(1, 5))
def test_incremental_merges_equal_nd_of_everything(data, chunk):
    m, pts = data
    front = []
    for s in range(0, len(pts), chunk):
        front, _ = merge_front(front, as_array(pts[s:s + chunk], m))
    expected = as_set(as_array([pts[i] for i in bf_non_dominated(pts)], m))
    assert as_set(front) == expected


def test_merge_front_edge_cases():
    f, a = merge_front([], np.array([[1.0, 2.0]]))
    assert f.tolist() == [[1.0, 2.0]] and a.tolist() == [[1.0, 2.0]]
    f, a = merge_front([(1.0, 2.0)], np.array([1.0, 2.0]))  # duplicate, flat vector
    assert f.tolist() == [[1.0, 2.0]] and a.shape == (0, 2)
    f, a = merge_front([(1.0, 2.0)], np.empty((0, 2)))
    assert f.tolist() == [[1.0, 2.0]] and a.shape == (0, 2)
    f, a = merge_front([(1.0, 2.0), (2.0, 1.0)], [[3.0, 3.0], [0.0, 0.0]])
    assert f.tolist() == [[3.0, 3.0]] and a.tolist() == [[3.0, 3.0]]
    f, a = merge_front([(1.0, 2.0)], [[0.5, 3.0], [0.5, 3.0], [0.4, 3.0]])
    assert f.tolist() == [[1.0, 2.0], [0.5, 3.0]] and a.tolist() == [[0.5, 3.0]]
    with pytest.raises(ValueError):
        merge_front([(1.0, 2.0)], [[1.0, 2.0, 3.0]])


# ---------------------------------------------------------------- archive

def test_archive_insert_reject_remove():
    arc = ParetoArchive(2)
    assert arc.insert("a", [0, 1], (1.0, 3.0))
    assert arc.insert("b", [0, 2], (3.0, 1.0))
    assert not arc.insert("c", [0, 3], (1.0, 1.0))  # dominated: rejected
    assert arc.keys() == ["a", "b"]
    assert arc.insert("d", [0, 4], (1.0, 3.0))  # equal vector, other design: a tie, kept
    assert arc.keys() == ["a", "b", "d"]
    assert arc.points(unique=True).tolist() == [[1.0, 3.0], [3.0, 1.0]]
    assert arc.insert("e", [5], (2.0, 3.0))  # dominates a and d
    assert arc.keys() == ["b", "e"]
    assert arc.points().tolist() == [[3.0, 1.0], [2.0, 3.0]]
    assert arc.insert("f", [6], (4.0, 4.0))  # dominates everything
    assert arc.members() == [("f", (6,), (4.0, 4.0))]
    with pytest.raises(ValueError):
        arc.insert("g", [1], (1.0, 2.0, 3.0))
    with pytest.raises(ValueError):
        arc.insert("g", [1], (1.0, float("nan")))


def test_archive_reinsert_takes_componentwise_max():
    arc = ParetoArchive(2)
    assert arc.insert("a", [1, 2], (1.0, 5.0))
    assert arc.insert("b", [3], (4.0, 2.0))
    assert not arc.insert("a", [9, 9], (0.5, 4.0))  # max is unchanged
    assert arc.members()[0] == ("a", (1, 2), (1.0, 5.0))
    assert arc.insert("a", [9, 9], (5.0, 0.0))  # max (5, 5) dominates b
    assert arc.members() == [("a", (1, 2), (5.0, 5.0))]  # first rule sequence kept
    assert arc.best_vector("a") == (5.0, 5.0)


def test_archive_reinsert_lifts_a_rejected_design():
    arc = ParetoArchive(2)
    assert arc.insert("a", [1], (2.0, 2.0))
    assert not arc.insert("b", [2], (1.0, 1.0))  # dominated, rejected
    assert "b" not in arc
    assert not arc.insert("b", [2], (2.0, 0.0))  # max (2, 1): still dominated
    assert arc.best_vector("b") == (2.0, 1.0)
    assert arc.insert("b", [2], (0.0, 3.0))  # max (2, 3) dominates a
    assert arc.members() == [("b", (2,), (2.0, 3.0))]


@SETTINGS
@given(st.integers(1, 3).flatmap(lambda m: st.tuples(
    st.just(m),
    st.lists(st.tuples(st.integers(0, 7), st.tuples(*[st.integers(-2, 4)] * m)), max_size=40))))
def test_archive_matches_brute_force(data):
    m, inserts = data
    arc = ParetoArchive(m)
    best: dict[str, tuple] = {}
    first_rules: dict[str, tuple] = {}
    for k, v in inserts:
        key = f"{k:016x}"
        v = tuple(map(float, v))
        before = arc.members()
        changed = arc.insert(key, [k, len(v)], v)
        first_rules.setdefault(key, (k, len(v)))
        best[key] = tuple(max(a, b) for a, b in zip(best[key], v)) if key in best else v
        assert changed == (arc.members() != before)
        expected = {kk for kk, vv in best.items()
                    if not any(bf_dominates(ww, vv) for ww in best.values())}
        assert set(arc.keys()) == expected
        assert all(vec == best[kk] and rules == first_rules[kk] for kk, rules, vec in arc.members())
        pts = arc.points()
        assert pts.shape == (len(expected), m)
        assert [tuple(r) for r in pts.tolist()] == [vec for _, _, vec in arc.members()]


def test_archive_state_round_trip_and_rows():
    arc = ParetoArchive(3)
    arc.insert("00aa", [0, 1, 2], (1.0, -2.0, 0.5))
    arc.insert("00bb", [0, 3], (0.0, 1.0, 0.5))
    arc.insert("00cc", [0, 4], (-1.0, -2.0, 0.0))  # dominated, but remembered
    state = arc.state_dict()
    restored = ParetoArchive.from_state(json.loads(json.dumps(state)))
    assert restored == arc
    assert restored.members() == arc.members()
    assert np.array_equal(restored.points(), arc.points())
    assert restored.best_vector("00cc") == (-1.0, -2.0, 0.0)
    # the restored archive keeps behaving the same
    assert restored.insert("00cc", [0, 4], (5.0, 5.0, 5.0)) == arc.insert("00cc", [0, 4], (5.0, 5.0, 5.0))
    assert restored == arc and restored.keys() == ["00cc"]
    rows = arc.to_rows()
    assert rows == [{"key": "00cc", "rule_seq": "0 4", "reward_1": 5.0, "reward_2": 5.0, "reward_3": 5.0}]
    empty = ParetoArchive(2)
    assert empty.points().shape == (0, 2) and empty.to_rows() == [] and len(empty) == 0
    assert ParetoArchive.from_state(json.loads(json.dumps(empty.state_dict()))) == empty
