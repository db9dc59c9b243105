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
