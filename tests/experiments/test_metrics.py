"""Front metrics (spec search.md §6.2–§6.3, §9 item 6): exact hand cases, an independent
hypervolume oracle, numpy and pymoo cross-checks."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from moghs.experiments.metrics import (
    front_metrics,
    gd,
    hypervolume,
    hypervolume_min_ref,
    igd,
    igd_plus,
    reference_front,
)
from moghs.search.pareto import non_dominated

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


# ---------------------------------------------------------------- independent oracles

def grid_hypervolume(points, ref):
    """Exact HV (maximisation) by cell decomposition on the grid of all coordinates."""
    p = np.maximum(np.asarray(points, dtype=float).reshape(-1, len(ref)), ref)
    if len(p) == 0:
        return 0.0
    axes = [np.unique(np.concatenate([[ref[d]], p[:, d]])) for d in range(len(ref))]
    total = 0.0
    for cell in itertools.product(*[range(len(a) - 1) for a in axes]):
        upper = np.array([axes[d][c + 1] for d, c in enumerate(cell)])
        if (p >= upper).all(axis=1).any():
            total += float(np.prod([axes[d][c + 1] - axes[d][c] for d, c in enumerate(cell)]))
    return total


def np_dists(a, b):
    return np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2))


def np_gd(p, r):
    return float(np_dists(p, r).min(axis=1).mean())


def np_igd(p, r):
    return float(np_dists(r, p).min(axis=1).mean())


def np_igd_plus(p, r):
    d = np.maximum(r[:, None, :] - p[None, :, :], 0.0)  # maximisation: how much r beats p
    return float(np.sqrt((d ** 2).sum(axis=2)).min(axis=1).mean())


@st.composite
def fronts(draw, m=None, max_n=8, lo=-3, hi=6):
    m = draw(st.integers(2, 3)) if m is None else m
    n = draw(st.integers(1, max_n))
    pts = draw(st.lists(st.tuples(*[st.integers(lo, hi)] * m), min_size=n, max_size=n))
    return np.array(pts, dtype=float)


# ---------------------------------------------------------------- hypervolume, hand cases

def test_hypervolume_2d_hand_cases():
    assert hypervolume([[1, 3], [2, 2], [3, 1]]) == 6.0
    assert hypervolume([[2, 2]]) == 4.0
    assert hypervolume([[1, 3], [2, 2], [3, 1], [1, 1], [2, 2]]) == 6.0  # dominated and duplicate
    assert hypervolume(np.empty((0, 2))) == 0.0
    assert hypervolume([]) == 0.0
    # clipping at the origin: (-1, 5) -> (0, 5), a box of zero volume
    assert hypervolume([[-1, 5]]) == 0.0
    assert hypervolume([[-1, 5], [2, 2]]) == 4.0
    assert hypervolume([[-2, -2], [0, 7], [7, 0]]) == 0.0
    assert hypervolume([[3, -1], [1, 2]]) == 2.0
    # another reference point
    assert hypervolume([[1, 3], [2, 2], [3, 1]], ref=[1, 1]) == 1.0  # only (2, 2) has width
    assert hypervolume([[-1, 5], [2, 2]], ref=[-2, -2]) == 1 * 7 + 3 * 4


def test_hypervolume_3d_and_other_dims_hand_cases():
    assert hypervolume([[1, 1, 1]]) == 1.0
    assert hypervolume([[2, 1, 1], [1, 2, 1]]) == 3.0
    assert hypervolume([[2, 1, 1], [1, 2, 1], [1, 1, 2]]) == 4.0
    assert hypervolume([[2, 3, 4], [-1, 9, 9]]) == 24.0
    assert hypervolume([[3.0]]) == 3.0  # 1-D: a length
    assert hypervolume([[-3.0]]) == 0.0
    assert hypervolume([[1, 2, 3, 4]]) == 24.0


def test_hypervolume_min_ref():
    r = np.array([[1, 4], [2, 3], [3, 2], [4, 1]], dtype=float)  # reference point (1, 1)
    assert hypervolume_min_ref([[2, 3], [3, 2]], r) == 2 + 2 - 1
    assert hypervolume_min_ref(r, r) == 3.0  # the extremes (1, 4), (4, 1) add nothing
    assert hypervolume_min_ref([[2, 2], [0, 9]], r) == 1.0  # (0, 9) clips to (1, 9): zero width
    with pytest.raises(ValueError):
        hypervolume_min_ref([[1, 1]], np.empty((0, 2)))


# ---------------------------------------------------------------- distances, hand cases

def test_gd_igd_igd_plus_2d_hand_cases():
    r = np.array([[0, 2], [2, 0]], dtype=float)
    p = np.array([[1, 1]], dtype=float)
    assert gd(p, r) == pytest.approx(math.sqrt(2))
    assert igd(p, r) == pytest.approx(math.sqrt(2))
    assert igd_plus(p, r) == pytest.approx(1.0)  # max(r - p, 0) = (0, 1) and (1, 0)
    p = np.array([[0, 2]], dtype=float)  # one point of R
    assert gd(p, r) == 0.0
    assert igd(p, r) == pytest.approx(math.sqrt(8) / 2)
    assert igd_plus(p, r) == pytest.approx(1.0)  # (0,0) for r=(0,2); (2,0) for r=(2,0)
    p = np.array([[0, 2], [2, 0], [1, 1]], dtype=float)
    assert gd(p, r) == pytest.approx(math.sqrt(2) / 3)
    assert igd(p, r) == 0.0 and igd_plus(p, r) == 0.0
    # P beyond R: IGD+ is 0 (nothing of R beats P), IGD and GD are not
    p = np.array([[3, 3]], dtype=float)
    assert igd_plus(p, r) == 0.0
    assert gd(p, r) == pytest.approx(math.sqrt(1 + 9))
    assert igd(p, r) == pytest.approx(math.sqrt(1 + 9))


def test_gd_igd_igd_plus_3d_hand_case():
    r = 3.0 * np.eye(3)
    p = np.array([[1, 1, 1]], dtype=float)
    assert gd(p, r) == pytest.approx(math.sqrt(6))
    assert igd(p, r) == pytest.approx(math.sqrt(6))
    assert igd_plus(p, r) == pytest.approx(2.0)  # max((2,-1,-1), 0) = (2,0,0)
    p = np.array([[1, 1, 1], [3, 0, 0]], dtype=float)
    assert gd(p, r) == pytest.approx(math.sqrt(6) / 2)
    assert igd(p, r) == pytest.approx(2 * math.sqrt(6) / 3)
    assert igd_plus(p, r) == pytest.approx(4 / 3)


def test_igd_plus_ishibuchi_example_under_maximisation():
    # Example 4 of Ishibuchi et al. (2015), minimisation, negated here
    ref = -np.array([10, 0, 6, 1, 2, 2, 1, 6, 0, 10], dtype=float).reshape(-1, 2)
    a = -np.array([4, 2, 3, 3, 2, 4], dtype=float).reshape(-1, 2)
    b = -np.array([8, 2, 4, 4, 2, 8], dtype=float).reshape(-1, 2)
    assert igd_plus(a, ref) == pytest.approx(1.482842712474619)
    assert igd_plus(b, ref) == pytest.approx(2.260112615949154)
    assert igd(a, ref) > igd(b, ref)  # IGD is not Pareto-compliant, IGD+ is


def test_empty_inputs():
    r = np.array([[1.0, 2.0]])
    empty = np.empty((0, 2))
    assert gd(empty, r) == math.inf
    assert igd(empty, r) == math.inf
    assert igd_plus(empty, r) == math.inf
    assert hypervolume(empty) == 0.0 and hypervolume_min_ref(empty, r) == 0.0
    for f in (gd, igd, igd_plus):
        with pytest.raises(ValueError):
            f(r, empty)
    with pytest.raises(ValueError):
        gd([[1.0, 2.0, 3.0]], r)  # objective count mismatch
    with pytest.raises(ValueError):
        hypervolume([[1.0, math.nan]])


# ---------------------------------------------------------------- reference front

def test_reference_front():
    a = np.array([[1, 3], [2, 2], [0, 0]], dtype=float)
    b = np.array([[3, 1], [2, 2], [1, 1], [1, 3]], dtype=float)
    got = reference_front([a, b, np.empty((0, 2))])
    assert got.tolist() == [[1, 3], [2, 2], [3, 1]]
    assert reference_front([]).shape[0] == 0
    assert reference_front([np.empty((0, 3))]).shape == (0, 3)
    with pytest.raises(ValueError):
        reference_front([a, np.ones((1, 3))])


@SETTINGS
@given(st.lists(fronts(m=2, max_n=10), min_size=1, max_size=4))
def test_reference_front_is_nd_of_union(sets):
    union = np.concatenate(sets)
    assert np.array_equal(reference_front(sets), union[non_dominated(union)])


# ---------------------------------------------------------------- properties

@SETTINGS
@given(st.integers(2, 4).flatmap(lambda m: fronts(m=m, max_n=6)))
def test_hypervolume_matches_grid_oracle(p):
    m = p.shape[1]
    assert hypervolume(p) == pytest.approx(grid_hypervolume(p, np.zeros(m)), abs=1e-9)
    z = np.full(m, -2.0)
    assert hypervolume(p, ref=z) == pytest.approx(grid_hypervolume(p, z), abs=1e-9)


@SETTINGS
@given(fronts(max_n=8), st.data())
def test_adding_a_point_never_decreases_hv(p, data):
    m = p.shape[1]
    q = np.array(data.draw(st.tuples(*[st.integers(-3, 7)] * m)), dtype=float)
    bigger = np.vstack([p, q])
    assert hypervolume(bigger) >= hypervolume(p)
    if not (p >= q).all(axis=1).any() and (q > 0).all():
        # a point that nothing weakly dominates and that lies inside the orthant adds volume
        assert hypervolume(bigger) > hypervolume(p)


@SETTINGS
@given(st.integers(2, 4).flatmap(lambda m: st.tuples(fronts(m=m), fronts(m=m))))
def test_distances_match_numpy(pr):
    p, r = pr
    assert gd(p, r) == pytest.approx(np_gd(p, r), abs=1e-12)
    assert igd(p, r) == pytest.approx(np_igd(p, r), abs=1e-12)
    assert igd_plus(p, r) == pytest.approx(np_igd_plus(p, r), abs=1e-12)
    assert igd_plus(p, r) <= igd(p, r) + 1e-12
    m = front_metrics(p, r)
    assert set(m) == {"hv", "hv_min_ref", "gd", "igd", "igd_plus"}


# ---------------------------------------------------------------- pymoo cross-check (§9 item 6)

def random_fronts(seed, m, n_p, n_r):
    rng = np.random.default_rng(seed)
    p = rng.normal(1.0, 1.5, size=(n_p, m))
    r_raw = np.vstack([p, rng.normal(1.5, 1.5, size=(n_r, m))])
    r = r_raw[non_dominated(r_raw)]
    return p[non_dominated(p)], r


@pytest.mark.parametrize("seed,m", [(s, m) for s in range(8) for m in (2, 3)])
def test_metrics_agree_with_pymoo(seed, m):
    pytest.importorskip("pymoo")
    from pymoo.indicators.gd import GD
    from pymoo.indicators.hv import HV
    from pymoo.indicators.igd import IGD
    from pymoo.indicators.igd_plus import IGDPlus

    p, r = random_fronts(seed, m, 30, 60)
    neg_p, neg_r = -p, -r
    # pymoo minimises: negate, reference point -origin (pymoo 0.6.2 drops points
    # that do not strictly beat the reference point, which equals clipping).
    assert hypervolume(p) == pytest.approx(HV(ref_point=np.zeros(m))(neg_p), rel=1e-12, abs=1e-12)
    zmin = r.min(axis=0)
    assert hypervolume_min_ref(p, r) == pytest.approx(HV(ref_point=-zmin)(neg_p), rel=1e-12)
    # the pymoo HV calls moocore; check against the independent grid oracle too
    if m == 2:
        assert hypervolume(p) == pytest.approx(grid_hypervolume(p, np.zeros(m)), rel=1e-12)
    assert gd(p, r) == pytest.approx(GD(neg_r)(neg_p), rel=1e-12)
    assert igd(p, r) == pytest.approx(IGD(neg_r)(neg_p), rel=1e-12)
    assert igd_plus(p, r) == pytest.approx(IGDPlus(neg_r)(neg_p), rel=1e-12)
    # pymoo 0.6.2's IGD/IGD+ also call moocore; norm_by_dist with a unit range
    # forces pymoo's own numpy distance code instead.
    unit = {"norm_by_dist": True, "ideal": np.zeros(m), "nadir": np.ones(m)}
    assert igd(p, r) == pytest.approx(IGD(neg_r, **unit)(neg_p), rel=1e-12)
    assert igd_plus(p, r) == pytest.approx(IGDPlus(neg_r, **unit)(neg_p), rel=1e-12)
