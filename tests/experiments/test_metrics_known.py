"""Front metrics on hand-computed cases that complement test_metrics.py: negative coordinates
(clipping at the origin reference point, the -2.0 failure sentinel), 3-D fronts, and all of
``front_metrics`` at once. Every expected value is worked out in the comment beside it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from moghs.experiments.metrics import (
    front_metrics,
    gd,
    hypervolume,
    hypervolume_min_ref,
    igd,
    igd_plus,
    reference_front,
)

S2, S5, S29 = (math.sqrt(x) for x in (2, 5, 29))


# ---------------------------------------------------------------- hypervolume, 2-D

@pytest.mark.parametrize("points, expected", [
    # [0,2]x[0,1] ∪ [0,1]x[0,2] = 2 + 2 - 1 (overlap [0,1]^2)
    ([[2, 1], [1, 2]], 3.0),
    # (0.5, 4): 2; (2, 1.5): 3; overlap [0,0.5]x[0,1.5] = 0.75
    ([[0.5, 4], [2, 1.5]], 4.25),
    # (-1, 5) clips to (0, 5) and (3, -4) to (3, 0): zero-width boxes; only (2, 2) counts
    ([[-1, 5], [2, 2], [3, -4]], 4.0),
    # (4,1) ∪ (1,3) = 4 + 3 - 1; (-2,10) and (2,-5) add nothing
    ([[4, 1], [1, 3], [-2, 10], [2, -5]], 6.0),
    # a coordinate exactly on the reference point also adds nothing
    ([[0, 9], [9, 0], [1, 1]], 1.0),
    # every point outside the positive orthant: zero
    ([[-2, -2]], 0.0),
    ([[0.5, -0.1], [-0.1, 0.5]], 0.0),
    # the -2.0 failure sentinel in one objective of a real design: nothing
    ([[-2.0, 7.5], [3.0, -2.0]], 0.0),
    # a weakly dominated copy and a sentinel point leave the value unchanged: 2*1.5
    ([[2, 1.5], [2, 1.5], [2, 1], [-2, -2]], 3.0),
])
def test_hypervolume_2d_with_negative_coordinates(points, expected):
    assert hypervolume(points) == pytest.approx(expected, abs=1e-12)


def test_hypervolume_2d_negative_points_count_with_a_negative_reference_point():
    # ref (-1,-1): (-0.5, 2) spans [-1,-0.5]x[-1,2] = 0.5 * 3
    assert hypervolume([[-0.5, 2]], ref=[-1, -1]) == pytest.approx(1.5)
    # ref (-3,-3): (-2,-2) spans 1*1; (1,-1) spans 4*2; overlap [-3,-2]x[-3,-2] = 1 -> 1 + 8 - 1
    assert hypervolume([[-2, -2], [1, -1]], ref=[-3, -3]) == pytest.approx(8.0)
    # a scalar reference is broadcast: ref -1 == (-1, -1)
    assert hypervolume([[-0.5, 2]], ref=-1) == pytest.approx(1.5)


def test_hypervolume_is_that_of_the_points_clipped_at_zero():
    rng = np.random.default_rng(7)
    for m in (2, 3):
        p = rng.normal(0.5, 1.5, size=(15, m))
        assert hypervolume(p) == pytest.approx(hypervolume(np.maximum(p, 0.0)), abs=1e-12)


# ---------------------------------------------------------------- hypervolume, 3-D

@pytest.mark.parametrize("points, expected", [
    # inclusion-exclusion: 3 boxes of 3, every pair and the triple overlap in [0,1]^3: 9 - 3 + 1
    ([[3, 1, 1], [1, 3, 1], [1, 1, 3]], 7.0),
    # 4 + 3 - overlap [0,1]x[0,1]x[0,1]
    ([[2, 2, 1], [1, 1, 3]], 6.0),
    # 24 + 24 - overlap (2,3,2) = 12
    ([[2, 3, 4], [4, 3, 2]], 36.0),
    # 2 + 2 - overlap (0.5, 0.5, 2) = 0.5
    ([[0.5, 2, 2], [2, 0.5, 2]], 3.5),
    # one negative coordinate: a flat box
    ([[2, 2, -1]], 0.0),
    ([[-1, -1, -1]], 0.0),
    # (3,1,-1) clips to (3,1,0): adds nothing to the cube of side 2
    ([[2, 2, 2], [3, 1, -1]], 8.0),
    # the 36 of above plus three points each with one coordinate <= 0
    ([[2, 3, 4], [4, 3, 2], [-1, 10, 10], [5, -1, 5], [9, 9, 0]], 36.0),
    # sentinel-scored designs next to a valid one: 1*2*3
    ([[1, 2, 3], [-2, -2, -2], [-2, 5, 5]], 6.0),
])
def test_hypervolume_3d(points, expected):
    assert hypervolume(points) == pytest.approx(expected, abs=1e-12)


def test_hypervolume_3d_with_a_negative_reference_point():
    # ref (-1,-1,-1): the origin spans a unit cube
    assert hypervolume([[0, 0, 0]], ref=[-1, -1, -1]) == pytest.approx(1.0)
    # (1,-0.5,0) spans 2 * 0.5 * 1
    assert hypervolume([[1, -0.5, 0]], ref=[-1, -1, -1]) == pytest.approx(1.0)
    # both: 1 + 1 - overlap [-1,0]x[-1,-0.5]x[-1,0] = 0.5
    assert hypervolume([[0, 0, 0], [1, -0.5, 0]], ref=[-1, -1, -1]) == pytest.approx(1.5)


def test_hypervolume_min_ref_with_negative_reference_set():
    r = np.array([[-2, 3], [1, -1]], dtype=float)  # component-wise minimum (-2, -1)
    # (0,0) spans [-2,0]x[-1,0] = 2
    assert hypervolume_min_ref([[0, 0]], r) == pytest.approx(2.0)
    # R itself: each extreme point sits on the reference point in one coordinate -> 0
    assert hypervolume_min_ref(r, r) == 0.0
    # (0,0): 2; (-1,2): [-2,-1]x[-1,2] = 3; overlap [-2,-1]x[-1,0] = 1 -> 4
    assert hypervolume_min_ref([[0, 0], [-1, 2]], r) == pytest.approx(4.0)
    # a point below the minimum in one coordinate is clipped to it: (-5, 9) -> (-2, 9), no width
    assert hypervolume_min_ref([[-5, 9]], r) == 0.0
    # 3-D: R min = (-1,-1,-1); (0,0,0) spans the unit cube
    r3 = np.array([[-1, 2, 0], [2, -1, -1], [0, 0, 3]], dtype=float)
    assert hypervolume_min_ref([[0, 0, 0]], r3) == pytest.approx(1.0)


# ---------------------------------------------------------------- GD / IGD / IGD+, 2-D negatives

def test_distances_2d_negative_coordinates():
    r = np.array([[-1, 2], [2, -1]], dtype=float)
    p = np.array([[0, 0]], dtype=float)
    # |(0,0)-(-1,2)| = |(0,0)-(2,-1)| = sqrt(5)
    assert gd(p, r) == pytest.approx(S5)
    assert igd(p, r) == pytest.approx(S5)
    # r - p = (-1,2) -> (0,2): 2 ; (2,-1) -> (2,0): 2  => mean 2
    assert igd_plus(p, r) == pytest.approx(2.0)

    p = np.array([[-1, 2], [0, 0]], dtype=float)
    # GD: (-1,2) is in R (0), (0,0) is sqrt5 away -> sqrt5 / 2
    assert gd(p, r) == pytest.approx(S5 / 2)
    # IGD: r1 -> 0; r2=(2,-1) -> min(|(3,-3)|=sqrt18, sqrt5) = sqrt5 -> sqrt5 / 2
    assert igd(p, r) == pytest.approx(S5 / 2)
    # IGD+: r1 -> 0; r2 vs (-1,2): max((3,-3),0) = (3,0) -> 3, vs (0,0): (2,0) -> 2; min 2 -> 1
    assert igd_plus(p, r) == pytest.approx(1.0)

    p = np.array([[-3, -3]], dtype=float)
    # dominated by all of R: |(2,5)| = |(5,2)| = sqrt29 for every distance, and IGD+ = IGD
    assert gd(p, r) == pytest.approx(S29)
    assert igd(p, r) == pytest.approx(S29)
    assert igd_plus(p, r) == pytest.approx(S29)


def test_distances_of_the_failure_sentinel():
    # a run whose only "design" scored the -2.0 sentinel in both objectives, R = {(1,1)}
    r = np.array([[1.0, 1.0]])
    p = np.array([[-2.0, -2.0]])
    assert gd(p, r) == pytest.approx(3 * S2)  # |(3,3)|
    assert igd(p, r) == pytest.approx(3 * S2)
    assert igd_plus(p, r) == pytest.approx(3 * S2)
    assert hypervolume(p) == 0.0
    # the sentinel in one objective only: (-2, 1) vs (1, 1) -> 3 in every distance
    p = np.array([[-2.0, 1.0]])
    assert gd(p, r) == pytest.approx(3.0)
    assert igd(p, r) == pytest.approx(3.0)
    assert igd_plus(p, r) == pytest.approx(3.0)


def test_distances_2d_point_beyond_r_in_one_objective_only():
    r = np.array([[1, 1]], dtype=float)
    p = np.array([[3, -1]], dtype=float)
    # |(2,-2)| = 2 sqrt2 for GD and IGD; IGD+: max((-2,2),0) = (0,2) -> 2
    assert gd(p, r) == pytest.approx(2 * S2)
    assert igd(p, r) == pytest.approx(2 * S2)
    assert igd_plus(p, r) == pytest.approx(2.0)


# ---------------------------------------------------------------- GD / IGD / IGD+, 3-D

def test_distances_3d_negative_coordinates():
    r = np.array([[1, 0, -1], [-1, 1, 0]], dtype=float)
    p = np.array([[0, 0, 0]], dtype=float)
    # both points of R are sqrt2 from the origin
    assert gd(p, r) == pytest.approx(S2)
    assert igd(p, r) == pytest.approx(S2)
    # max((1,0,-1),0) = (1,0,0) -> 1; max((-1,1,0),0) = (0,1,0) -> 1
    assert igd_plus(p, r) == pytest.approx(1.0)

    p = np.array([[0, 0, 0], [1, 0, -1]], dtype=float)
    # GD: sqrt2 and 0 -> sqrt2 / 2
    assert gd(p, r) == pytest.approx(S2 / 2)
    # IGD: r1 -> 0; r2 -> min(sqrt2, |(-2,1,1)| = sqrt6) = sqrt2 -> sqrt2 / 2
    assert igd(p, r) == pytest.approx(S2 / 2)
    # IGD+: r1 -> 0; r2 vs (0,0,0) -> 1, vs (1,0,-1): max((-2,1,1),0) -> sqrt2; min 1 -> 1/2
    assert igd_plus(p, r) == pytest.approx(0.5)


def test_distances_3d_gd_averages_over_p():
    r = np.array([[0, 0, 2]], dtype=float)
    p = np.array([[0, 0, -2], [0, -1, 2], [3, 4, 2]], dtype=float)
    # distances to the one point of R: 4, 1, 5 -> GD = 10/3, IGD = the nearest = 1
    assert gd(p, r) == pytest.approx(10 / 3)
    assert igd(p, r) == pytest.approx(1.0)
    # r - p: (0,0,4) -> 4, (0,1,0) -> 1, (-3,-4,0) -> 0 (p dominates r) -> IGD+ = 0
    assert igd_plus(p, r) == 0.0


def test_distances_3d_sentinel_vs_unit_simplex():
    r = np.eye(3)
    p = np.array([[-2.0, -2.0, -2.0]])
    # |e_i - (-2,-2,-2)| = |(3,2,2)| = sqrt17 for every i; dominated, so IGD+ = IGD
    assert gd(p, r) == pytest.approx(math.sqrt(17))
    assert igd(p, r) == pytest.approx(math.sqrt(17))
    assert igd_plus(p, r) == pytest.approx(math.sqrt(17))


# ---------------------------------------------------------------- front_metrics, all at once

def test_front_metrics_2d_hand_case_with_a_negative_point():
    r = np.array([[0, 2], [2, 0]], dtype=float)
    p = np.array([[2, -1], [1, 1]], dtype=float)
    got = front_metrics(p, r)
    assert got == pytest.approx({
        "hv": 1.0,  # (2,-1) clips to a flat box; (1,1) spans 1
        "hv_min_ref": 1.0,  # min of R = (0,0): the same reference point
        # GD: (2,-1) -> (2,0): 1; (1,1) -> sqrt2 -> (1 + sqrt2) / 2
        "gd": (1 + S2) / 2,
        # IGD: (0,2) -> min(sqrt13, sqrt2) = sqrt2; (2,0) -> min(1, sqrt2) = 1
        "igd": (S2 + 1) / 2,
        # IGD+: (0,2) -> min(|(0,3)|, |(0,1)|) = 1; (2,0) -> min(|(0,1)|, |(1,0)|) = 1
        "igd_plus": 1.0,
    })


def test_front_metrics_3d_hand_case():
    r = np.array([[2, 0, 0], [0, 2, 0], [0, 0, 2]], dtype=float)
    p = np.array([[1, 1, 1]], dtype=float)
    got = front_metrics(p, r)
    assert got == pytest.approx({
        "hv": 1.0,  # the unit cube
        "hv_min_ref": 1.0,  # min of R = origin
        "gd": math.sqrt(3),  # |(1,-1,-1)|
        "igd": math.sqrt(3),
        "igd_plus": 1.0,  # max((1,-1,-1),0) = (1,0,0)
    })


# ---------------------------------------------------------------- reference front with negatives

def test_reference_front_with_negative_points():
    a = np.array([[-1, 5], [2, 2]], dtype=float)
    b = np.array([[3, -4], [2, 2], [-1, 4], [-2, -2]], dtype=float)
    # (-1,4) is dominated by (-1,5), (-2,-2) by everything; the second (2,2) is a copy
    assert reference_front([a, b]).tolist() == [[-1, 5], [2, 2], [3, -4]]
    # a set of nothing but sentinels is its own front (and has no volume)
    only = reference_front([np.array([[-2.0, -2.0]]), np.array([[-2.0, -2.0]])])
    assert only.tolist() == [[-2.0, -2.0]]
    assert hypervolume(only) == 0.0


def test_reference_front_3d_with_negative_points():
    a = np.array([[1, 1, -1], [0, 0, 5]], dtype=float)
    b = np.array([[1, 1, 0], [-1, -1, 5], [-2, -2, -2]], dtype=float)
    # (1,1,0) dominates (1,1,-1); (0,0,5) dominates (-1,-1,5); the sentinel is dominated
    assert reference_front([a, b]).tolist() == [[0, 0, 5], [1, 1, 0]]


# ---------------------------------------------------------------- up to six objectives
#
# Known answers that hold in every dimension m, for m = 2..6. moocore switches algorithm with
# the dimension (2-D/3-D sweeps, HV4D+ for 4, inclusion-exclusion up to 12 points from 5 on,
# then a recursion), so each m is checked with small and with large (> 12 point) fronts.

DIMS = (2, 3, 4, 5, 6)


def lattice_front(m: int, s: int) -> np.ndarray:
    """Every positive integer point with coordinates summing to s: C(s-1, m-1) points.

    They are mutually non-dominated (equal sums), and the union of their boxes [0, p] is the
    union of the unit cells [q-1, q] of every positive integer point q with sum <= s, so
    HV = #{q in Z^m, q >= 1, sum q <= s} = C(s, m) (stars and bars).
    """
    def points(k, total):
        if k == 1:
            yield (total,)
            return
        for first in range(1, total - k + 2):
            for rest in points(k - 1, total - first):
                yield (first, *rest)
    return np.array(list(points(m, s)), dtype=float)


def inclusion_exclusion_hv(points: np.ndarray) -> float:
    """HV with the origin as reference point, by inclusion-exclusion over all subsets (small n)."""
    import itertools
    p = np.maximum(np.asarray(points, dtype=float), 0.0)
    total = 0.0
    for k in range(1, len(p) + 1):
        for subset in itertools.combinations(range(len(p)), k):
            total += (-1) ** (k + 1) * float(np.prod(p[list(subset)].min(axis=0)))
    return total


@pytest.mark.parametrize("m", DIMS)
def test_lattice_front_hypervolume_is_a_binomial(m):
    big = 16 if m == 2 else 10  # more than 12 points
    for s in (m + 1, m + 4, big):
        front = lattice_front(m, s)
        assert len(front) == math.comb(s - 1, m - 1)
        assert hypervolume(front) == pytest.approx(math.comb(s, m), rel=1e-12)
        # scaling every objective by c scales the volume by c^m
        assert hypervolume(0.5 * front) == pytest.approx(0.5 ** m * math.comb(s, m), rel=1e-12)
        # R's minimum is (1, ..., 1): the cells with every q_i >= 2, C(s - m, m) of them
        assert hypervolume_min_ref(front, front) == pytest.approx(math.comb(s - m, m), abs=1e-12)
    assert len(lattice_front(m, big)) > 12  # past moocore's inclusion-exclusion limit


@pytest.mark.parametrize("m", DIMS)
def test_lattice_front_distances_one_level_down(m):
    # P one level below R (coordinates summing to s - 1): every p reaches R by adding a unit
    # vector, and every r (s >= m + 1 gives it a coordinate >= 2) reaches P by removing one.
    # An integer vector summing to 1 has norm at least 1, and so has its positive part.
    s = m + 4
    r, p = lattice_front(m, s), lattice_front(m, s - 1)
    assert gd(p, r) == pytest.approx(1.0)
    assert igd(p, r) == pytest.approx(1.0)
    assert igd_plus(p, r) == pytest.approx(1.0)
    # R one level *below* P: P dominates-or-beats each r, so IGD+ is 0 while IGD stays 1
    assert igd(r, p) == pytest.approx(1.0)
    assert igd_plus(lattice_front(m, s + 1), r) == 0.0
    # a front against itself
    assert gd(r, r) == igd(r, r) == igd_plus(r, r) == 0.0


@pytest.mark.parametrize("m", DIMS)
def test_boxes_along_each_axis(m):
    # point i is a*1 with coordinate i raised to b: m boxes, every pair overlapping in [0, a]^m,
    # so HV = m a^(m-1) b - (m-1) a^m (m = 3, a = 1, b = 3: the 7 of test_hypervolume_3d)
    a, b = 1.5, 4.0
    pts = np.full((m, m), a) + (b - a) * np.eye(m)
    assert hypervolume(pts) == pytest.approx(m * a ** (m - 1) * b - (m - 1) * a ** m, rel=1e-12)
    assert hypervolume(pts) == pytest.approx(inclusion_exclusion_hv(pts), rel=1e-12)
    # R = b e_i: p_i is a sqrt(m-1) from r_i (every other coordinate differs by a) and further
    # from every other r_j; p_i beats r_i everywhere, so IGD+ is 0
    r = b * np.eye(m)
    assert gd(pts, r) == pytest.approx(a * math.sqrt(m - 1))
    assert igd(pts, r) == pytest.approx(a * math.sqrt(m - 1))
    assert igd_plus(pts, r) == 0.0
    # one point with a coordinate at 0 or below adds nothing: a flat box
    assert hypervolume(np.vstack([pts, np.r_[-1.0, np.full(m - 1, 9.0)]])) == pytest.approx(
        hypervolume(pts), rel=1e-12)


@pytest.mark.parametrize("m", DIMS)
def test_centroid_and_sentinel_against_the_unit_vectors(m):
    r = np.eye(m)
    c = np.full((1, m), 1.0 / m)
    # |e_i - c|^2 = (1 - 1/m)^2 + (m - 1)/m^2 = (m - 1)/m; max(e_i - c, 0) = (1 - 1/m) e_i
    assert gd(c, r) == pytest.approx(math.sqrt((m - 1) / m))
    assert igd(c, r) == pytest.approx(math.sqrt((m - 1) / m))
    assert igd_plus(c, r) == pytest.approx(1 - 1 / m)
    assert hypervolume(c) == pytest.approx(m ** -m)
    # the -2.0 failure sentinel: e_i - (-2, ..., -2) = 3 in one coordinate, 2 in the others
    sentinel = np.full((1, m), -2.0)
    for f in (gd, igd, igd_plus):
        assert f(sentinel, r) == pytest.approx(math.sqrt(4 * m + 5))
    assert hypervolume(sentinel) == 0.0 and hypervolume(r) == 0.0  # flat boxes only


@pytest.mark.parametrize("m", DIMS)
def test_small_fronts_match_inclusion_exclusion(m):
    rng = np.random.default_rng(100 + m)
    for n in (1, 2, 5, 9):
        pts = rng.normal(1.0, 1.0, size=(n, m))
        assert hypervolume(pts) == pytest.approx(inclusion_exclusion_hv(pts), rel=1e-12, abs=1e-12)


def interior_directions(m: int, partitions: int) -> np.ndarray:
    """Das-Dennis directions (summing to 1) pulled off the boundary: a direction with a zero
    coordinate spans no volume, and in 5-6 objectives almost every one of them has one."""
    from pymoo.util.ref_dirs import get_reference_directions
    return 0.8 * get_reference_directions("das-dennis", m, n_partitions=partitions) + 0.2 / m


def known_fronts(m: int) -> dict[str, np.ndarray]:
    """R: the integer lattice, and the linear (DTLZ1, sum 0.5) and spherical (DTLZ2, unit norm)
    Pareto fronts; each is non-dominated under maximisation as well as minimisation."""
    dirs = interior_directions(m, {2: 12, 3: 8, 4: 6, 5: 5, 6: 4}[m])
    return {"lattice": lattice_front(m, m + 4), "linear": 0.5 * dirs,
            "sphere": dirs / np.linalg.norm(dirs, axis=1, keepdims=True)}


def approximation(r: np.ndarray, seed: int) -> np.ndarray:
    """A front short of R: a subset of R pulled towards the origin with noise, non-dominated."""
    from moghs.search.pareto import non_dominated
    rng = np.random.default_rng(seed)
    pick = r[rng.random(len(r)) < 0.6]
    p = pick * rng.uniform(0.7, 1.0, size=(len(pick), 1)) + rng.normal(0, 0.02, size=pick.shape)
    return p[non_dominated(p)]


def pymoo_values(p: np.ndarray, r: np.ndarray) -> dict[str, float]:
    """The same metrics by pymoo (which minimises: negate), distances by pymoo's own numpy code."""
    from pymoo.indicators.gd import GD
    from pymoo.indicators.hv import HV
    from pymoo.indicators.igd import IGD
    from pymoo.indicators.igd_plus import IGDPlus
    m = r.shape[1]
    # pymoo 0.6.2 calls moocore for HV (and for IGD/IGD+ by default); norm_by_dist with a
    # unit range makes IGD and IGD+ use pymoo's own distance code instead (GD always does)
    unit = {"norm_by_dist": True, "ideal": np.zeros(m), "nadir": np.ones(m)}
    return {"hv": HV(ref_point=np.zeros(m))(-p), "hv_min_ref": HV(ref_point=-r.min(axis=0))(-p),
            "gd": GD(-r, **unit)(-p), "igd": IGD(-r, **unit)(-p),
            "igd_plus": IGDPlus(-r, **unit)(-p)}


@pytest.mark.parametrize("m", DIMS)
def test_metrics_agree_with_pymoo_on_known_fronts(m):
    pytest.importorskip("pymoo")
    from moghs.search.pareto import non_dominated
    for name, r in known_fronts(m).items():
        assert len(non_dominated(r)) == len(r), name
        for seed in range(3):
            p = approximation(r, seed)
            assert len(p) > 0
            ours = front_metrics(p, r)
            theirs = pymoo_values(p, r)
            for k, v in theirs.items():
                assert ours[k] == pytest.approx(v, rel=1e-12, abs=1e-12), (name, seed, k)
            # a front short of R: HV below R's, every distance positive, IGD+ <= IGD
            assert 0 < ours["hv"] < hypervolume(r)
            assert ours["gd"] > 0 and 0 < ours["igd_plus"] <= ours["igd"]
        # R itself: distance 0, and the HV of the lattice is known exactly
        assert pymoo_values(r, r)["igd"] == igd(r, r) == 0.0
    assert hypervolume(known_fronts(m)["lattice"]) == pytest.approx(math.comb(m + 4, m), rel=1e-12)


@pytest.mark.parametrize("m", DIMS)
def test_sphere_front_hypervolume_approaches_the_ball(m):
    # a spherical front dominates part of the unit ball's positive orthant,
    # pi^(m/2) / Gamma(m/2 + 1) / 2^m, and more of it the denser it is
    ball = math.pi ** (m / 2) / math.gamma(m / 2 + 1) / 2 ** m
    values = []
    for partitions in (2, 3, 4):
        d = interior_directions(m, partitions)
        values.append(hypervolume(d / np.linalg.norm(d, axis=1, keepdims=True)))
    assert 0 < values[0] < values[1] < values[2] < ball, (values, ball)
