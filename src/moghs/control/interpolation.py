"""Splines through a plan's knots, as linear maps from knot values to inputs.

A knot-parameterised plan (``PlannerConfig.knots`` ≥ 2) holds N knot values per
joint at N times spread evenly over the horizon's control steps; the main
simulation applies one input per control step, so the spline is evaluated at
the H control-step times. All three interpolations are linear in the knot
values, so each is a matrix ``B`` [query times, N] with ``inputs = knots @ B.T``:
one matrix product turns a whole batch of sampled knots into inputs, and the
MPPI and CEM averages of knots are averages of the inputs they give.

Times before the first knot or past the last hold the end value, as mujoco_mpc's
policies do (``FindInterval`` clamps); shifting a plan by k control steps
evaluates the spline at the knot times + k, so its last knots hold the last value.

- ``zero``: zero-order hold, the value of the last knot at or before t;
- ``linear``: linear between neighbouring knots;
- ``cubic``: the cubic Hermite spline of mujoco_mpc's cubic policy, with
  finite-difference slopes: the mean of the two neighbouring chord slopes inside
  (Catmull-Rom on evenly spaced knots), the one-sided chord slope at the ends.
  It passes through the knots with a continuous first derivative (C1), is local
  (a knot moves at most the two segments on each side), reproduces straight lines
  exactly and needs no linear solve. It is neither C2 nor monotone: it can
  overshoot between knots, as any interpolating cubic of noisy knots does.
  (mujoco_mpc uses slope 0 at both ends when there are only two knots; here the
  one-sided slope is used for every N, so two knots give the straight line.)
"""

from __future__ import annotations

import numpy as np

KINDS = ("zero", "linear", "cubic")
# knot times are multiples of (H − 1)/(N − 1), computed in floating point: a query time
# that equals a knot time up to rounding counts as that knot's time
_TIME_TOL = 1e-9


def knot_times(knots: int, horizon: int) -> np.ndarray:
    """N knot times, in control steps from now: 0, …, H − 1, evenly spaced."""
    if knots < 2 or horizon < 1:
        raise ValueError(f"need at least 2 knots and 1 control step, got {knots} and {horizon}")
    return np.linspace(0.0, horizon - 1.0, knots)


def basis(kind: str, times: np.ndarray, query: np.ndarray) -> np.ndarray:
    """The matrix B [len(query), len(times)]: spline values at ``query`` = knots @ B.T."""
    times, query = np.asarray(times, dtype=float), np.asarray(query, dtype=float)
    n = len(times)
    if n < 2 or np.any(np.diff(times) <= 0):
        raise ValueError("knot times must be at least 2 and increasing")
    t = np.clip(query, times[0], times[-1])  # hold the end values outside the knots
    tol = _TIME_TOL * (times[-1] - times[0])
    seg = np.clip(np.searchsorted(times, t + tol, side="right") - 1, 0, n - 1)
    out = np.zeros((len(t), n))
    rows = np.arange(len(t))
    if kind == "zero":
        out[rows, seg] = 1.0
        return out
    seg = np.minimum(seg, n - 2)  # segment [times[i], times[i+1]]
    h = times[seg + 1] - times[seg]
    s = np.clip((t - times[seg]) / h, 0.0, 1.0)
    if kind == "linear":
        out[rows, seg] = 1.0 - s
        out[rows, seg + 1] += s
        return out
    if kind == "cubic":
        h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
        h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
        slopes = _slope_matrix(times)  # slopes = knots @ slopes.T
        out[rows, seg] += h00
        out[rows, seg + 1] += h01
        out += (h10 * h)[:, None] * slopes[seg] + (h11 * h)[:, None] * slopes[seg + 1]
        return out
    raise ValueError(f"unknown interpolation {kind!r}; known: {', '.join(KINDS)}")


def _slope_matrix(times: np.ndarray) -> np.ndarray:
    """D [N, N] with the finite-difference slope at knot i = Σ_k D[i, k]·knot_k."""
    n = len(times)
    chord = np.zeros((n - 1, n))  # chord slope of segment i
    h = np.diff(times)
    chord[np.arange(n - 1), np.arange(n - 1)] = -1.0 / h
    chord[np.arange(n - 1), np.arange(1, n)] = 1.0 / h
    d = np.zeros((n, n))
    d[0], d[-1] = chord[0], chord[-1]
    d[1:-1] = 0.5 * (chord[:-1] + chord[1:])
    return d


class KnotSpline:
    """The maps a knot plan needs: knots -> inputs at the control steps of the horizon,
    knots -> the spline's value k steps on, knots -> knots of the spline k steps on."""

    def __init__(self, kind: str, knots: int, horizon: int):
        self.kind, self.knots, self.horizon = kind, knots, horizon
        self.times = knot_times(knots, horizon)
        self.to_inputs = basis(kind, self.times, np.arange(horizon, dtype=float))  # [H, N]
        self._later: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _maps(self, steps: int) -> tuple[np.ndarray, np.ndarray]:
        if steps not in self._later:  # a handful of step counts per episode: keep them
            self._later[steps] = (basis(self.kind, self.times, [float(steps)]),
                                  basis(self.kind, self.times, self.times + float(steps)))
        return self._later[steps]

    def inputs(self, knots: np.ndarray) -> np.ndarray:
        """[..., dof, N] knot values -> [..., dof, H] inputs, one per control step."""
        return knots @ self.to_inputs.T

    def value(self, knots: np.ndarray, steps: int) -> np.ndarray:
        """[..., dof, N] -> [..., dof]: the spline ``steps`` control steps after its first knot."""
        return (knots @ self._maps(steps)[0].T)[..., 0]

    def shifted(self, knots: np.ndarray, steps: int = 1) -> np.ndarray:
        """The knots of the same spline ``steps`` control steps later: re-sampled at the
        knot times + steps, the last value held past the end."""
        return knots @ self._maps(steps)[1].T
