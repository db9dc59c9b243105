"""Front quality metrics for the experiment protocol (spec search.md §6.2–§6.3).

Convention: every objective is **maximised**; distances are Euclidean in the
raw objective space, without normalisation. The computations are moocore's
(exact hypervolume, IGD, IGD+); this module fixes the conventions around them.

Hypervolume reference point
    ``HV(P) = λ( ∪_{p ∈ P} [z, max(p, z)] )`` with the reference point
    ``z = 0`` (the origin): the volume between the axes of the first orthant
    and the front. Rewards can be negative (the −2.0 failure sentinel,
    backwards motion, pitch penalties), so every point is first clipped at the
    reference point, ``max(p, z)`` component-wise: a coordinate ``≤ z_i``
    contributes nothing in dimension ``i``, hence a point with any coordinate
    ``≤ z_i`` adds zero volume (e.g. ``(−1, 5)`` clips to ``(0, 5)``, a box
    of zero volume). The clipped points are negated and passed to
    ``moocore.hypervolume`` (minimisation) with reference point ``−z``.
    :func:`hypervolume_min_ref` is the robustness variant of §6.3: the same
    computation with ``z`` = the component-wise minimum of the reference set R.

GD / IGD / IGD+ (``P`` = a run's front, ``R`` = the reference front)
    * ``GD(P, R)  = (1/|P|) Σ_{p∈P} min_{r∈R} ‖p − r‖`` (p = 1: mean nearest
      distance from P to R; pymoo's ``GD``).
    * ``IGD(P, R) = (1/|R|) Σ_{r∈R} min_{p∈P} ‖r − p‖``.
    * ``IGD+(P, R) = (1/|R|) Σ_{r∈R} min_{p∈P} ‖max(r − p, 0)‖`` (maximisation:
      only the amount by which r beats p counts).

    moocore 0.3.2 computes IGD and IGD+ with the power-mean exponent fixed at
    p = 1, i.e. exactly the plain means above. Its GD_p/IGD_p (Schütze et
    al.'s ``((1/n) Σ d^p)^{1/p}``) and the spec's Van Veldhuizen form
    ``(1/n)(Σ d^p)^{1/p}`` differ only for p ≠ 1. moocore 0.3.2 has no
    public GD (``avg_hausdorff_dist`` is ``max(GD_p, IGD_p)``, not GD); since
    GD(P, R) is IGD with the two sets swapped and the Euclidean distance is
    symmetric, :func:`gd` is ``moocore.igd(R, ref=P)``.

Number of objectives
    Nothing here depends on m. moocore picks the exact hypervolume algorithm by
    dimension (sweeps for 2 and 3, HV4D+ for 4, inclusion-exclusion for at
    most 12 points from 5 on, a recursion over 4-D contributions beyond), so
    each of those paths is checked on fronts with known answers and against
    pymoo for m = 2..6 (tests/experiments/test_metrics_known.py), the range
    experiments use. The exact hypervolume's cost grows as O(n^(m-2)) for
    large fronts in m >= 5; the distances stay O(|P| |R| m).

Empty inputs
    * an empty front ``P``: ``HV = 0``; ``GD``, ``IGD`` and ``IGD+`` are
      ``inf`` (moocore itself would return 0 for IGD, which would rank an
      empty front best);
    * an empty reference set ``R`` raises ``ValueError`` (the distances and
      the min-of-R reference point are undefined).

The metric functions treat their inputs as given: GD averages over the rows
of P, so pass a front without duplicates (``non_dominated``/
:func:`reference_front` output, or ``ParetoArchive.points(unique=True)``).
Per spec §8 row 15, the vectors of re-evaluated designs are the
component-wise max of their evaluations, which changes the metric values; say
so wherever the numbers are reported.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import moocore
import numpy as np

from moghs.search.pareto import as_points

__all__ = [
    "hypervolume",
    "hypervolume_min_ref",
    "gd",
    "igd",
    "igd_plus",
    "reference_front",
    "front_metrics",
]


def _matrix(points: Any, name: str, m: int | None = None) -> np.ndarray:
    arr = as_points(points, m, name)
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: points must be finite")
    return arr


def _pair(points: Any, reference_set: Any) -> tuple[np.ndarray, np.ndarray]:
    r = _matrix(reference_set, "reference_set")
    if len(r) == 0:
        raise ValueError("reference_set is empty")
    p = _matrix(points, "points", r.shape[1])
    return p, r


def hypervolume(points: Any, ref: Any = None) -> float:
    """Hypervolume of ``points`` [n, m] (maximisation) w.r.t. ``ref`` (default: the origin).

    Points are clipped at the reference point, ``max(p, ref)``, so a
    coordinate at or below the reference adds nothing in that dimension. An
    empty set has hypervolume 0.
    """
    p = _matrix(points, "points")
    m = p.shape[1]
    if ref is None:
        z = np.zeros(m)
    else:
        z = np.asarray(ref, dtype=np.float64).reshape(-1)
        if z.size == 1 and m > 1:
            z = np.full(m, float(z[0]))
        if len(p) and z.shape != (m,):
            raise ValueError(f"ref: expected {m} coordinates, got {z.size}")
        if not np.isfinite(z).all():
            raise ValueError("ref must be finite")
    if len(p) == 0:
        return 0.0
    clipped = np.maximum(p, z)
    return float(moocore.hypervolume(-clipped, ref=-z))


def hypervolume_min_ref(points: Any, reference_set: Any) -> float:
    """Hypervolume with the reference point at the component-wise minimum of ``reference_set`` (§6.3)."""
    p, r = _pair(points, reference_set)
    return hypervolume(p, ref=r.min(axis=0))


def gd(points: Any, reference_set: Any) -> float:
    """Generational distance: mean over P of the Euclidean distance to the nearest point of R (inf if P is empty)."""
    p, r = _pair(points, reference_set)
    if len(p) == 0:
        return float("inf")
    # moocore.igd(A, ref=B) = mean over B of min over A; swapping the sets gives GD.
    return float(moocore.igd(r, ref=p))


def igd(points: Any, reference_set: Any) -> float:
    """Inverted generational distance: mean over R of the Euclidean distance to the nearest point of P (inf if P is empty)."""
    p, r = _pair(points, reference_set)
    if len(p) == 0:
        return float("inf")
    return float(moocore.igd(p, ref=r))


def igd_plus(points: Any, reference_set: Any) -> float:
    """IGD+ for maximisation: mean over r ∈ R of min over p ∈ P of ‖max(r − p, 0)‖ (inf if P is empty)."""
    p, r = _pair(points, reference_set)
    if len(p) == 0:
        return float("inf")
    return float(moocore.igd_plus(p, ref=r, maximise=True))


def reference_front(point_arrays: Iterable[Any]) -> np.ndarray:
    """ND of the union of several point sets (§6.2's reference set R), first copy of duplicates kept.

    Returns a float64 array [n, m] in the order of the concatenated inputs;
    empty inputs are skipped.
    """
    mats = [_matrix(a, "points") for a in point_arrays]
    dims = {a.shape[1] for a in mats if a.size or a.shape[1]}
    if len(dims) > 1:
        raise ValueError(f"point sets with different numbers of objectives: {sorted(dims)}")
    m = dims.pop() if dims else 0
    nonempty = [a for a in mats if len(a)]
    if not nonempty:
        return np.empty((0, m), dtype=np.float64)
    union = np.concatenate(nonempty, axis=0)
    keep = moocore.is_nondominated(union, maximise=True, keep_weakly=False)
    return union[keep]


def front_metrics(points: Any, reference_set: Any) -> dict[str, float]:
    """All §6.3 metrics of one front against a reference set: ``hv, hv_min_ref, gd, igd, igd_plus``."""
    p, r = _pair(points, reference_set)
    return {
        "hv": hypervolume(p),
        "hv_min_ref": hypervolume_min_ref(p, r),
        "gd": gd(p, r),
        "igd": igd(p, r),
        "igd_plus": igd_plus(p, r),
    }
