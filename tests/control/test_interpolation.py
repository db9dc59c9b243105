"""Splines through knots (moghs.control.interpolation), against independent evaluations.

- every interpolation passes through its knots at the knot times, for integer and
  fractional knot spacings, and holds the end values before the first and past the last knot;
- zero-order hold is piecewise constant (the last knot at or before t);
- linear is linear between knots (equal to numpy's ``interp``);
- cubic is mujoco_mpc's Hermite spline with finite-difference slopes (checked against a
  scalar transcription), C1 at the knots, cubic on each segment, exact on straight lines,
  and not the linear interpolation (the check is not vacuous);
- the shifted knots are the spline re-sampled one control step later, end held.
"""

from __future__ import annotations

import numpy as np
import pytest

from moghs.control.interpolation import KINDS, KnotSpline, basis, knot_times

CASES = [(2, 4), (3, 4), (4, 10), (4, 6), (5, 16), (16, 16)]  # (knots, horizon)


def values(kind, times, knots, query):
    return knots @ basis(kind, times, query).T


def zero_reference(times, y, t):
    t = min(max(t, times[0]), times[-1])
    return y[max(i for i in range(len(times)) if times[i] <= t + 1e-9)]


def cubic_reference(times, y, t):
    """mujoco_mpc's CubicInterpolation for one value, written out per case."""
    n = len(times)
    t = min(max(t, times[0]), times[-1])
    i = min(max(i for i in range(n) if times[i] <= t), n - 2)

    def slope(k):
        if k == 0:
            return (y[1] - y[0]) / (times[1] - times[0])
        if k == n - 1:
            return (y[-1] - y[-2]) / (times[-1] - times[-2])
        return 0.5 * ((y[k + 1] - y[k]) / (times[k + 1] - times[k])
                      + (y[k] - y[k - 1]) / (times[k] - times[k - 1]))
    h = times[i + 1] - times[i]
    s = (t - times[i]) / h
    return ((2 * s**3 - 3 * s**2 + 1) * y[i] + (s**3 - 2 * s**2 + s) * h * slope(i)
            + (-2 * s**3 + 3 * s**2) * y[i + 1] + (s**3 - s**2) * h * slope(i + 1))


def test_knot_times_are_even_over_the_horizon():
    np.testing.assert_allclose(knot_times(4, 10), [0, 3, 6, 9])
    np.testing.assert_allclose(knot_times(3, 4), [0, 1.5, 3])
    np.testing.assert_allclose(knot_times(16, 16), np.arange(16))
    with pytest.raises(ValueError):
        knot_times(1, 4)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("n, horizon", CASES)
def test_every_interpolation_passes_through_its_knots(kind, n, horizon):
    times = knot_times(n, horizon)
    y = np.random.default_rng(n * horizon).normal(size=(3, n))
    np.testing.assert_allclose(values(kind, times, y, times), y, rtol=0, atol=1e-12)


@pytest.mark.parametrize("kind", KINDS)
def test_values_outside_the_knots_hold_the_end_values(kind):
    times = knot_times(4, 8)
    y = np.array([[1.0, -2.0, 3.0, 0.5]])
    np.testing.assert_allclose(values(kind, times, y, [-3.0, -0.5, 0.0]), [[1.0] * 3], atol=1e-12)
    np.testing.assert_allclose(values(kind, times, y, [7.0, 7.5, 20.0]), [[0.5] * 3], atol=1e-12)


@pytest.mark.parametrize("n, horizon", CASES)
def test_zero_order_hold_is_piecewise_constant(n, horizon):
    times = knot_times(n, horizon)
    y = np.random.default_rng(1).normal(size=n)
    query = np.linspace(-1, horizon + 1, 301)
    got = values("zero", times, y[None], query)[0]
    np.testing.assert_array_equal(got, [zero_reference(times, y, t) for t in query])
    assert len(np.unique(got)) <= n  # only knot values occur


@pytest.mark.parametrize("n, horizon", CASES)
def test_linear_is_linear_between_knots(n, horizon):
    times = knot_times(n, horizon)
    y = np.random.default_rng(2).normal(size=n)
    query = np.linspace(-1, horizon + 1, 301)
    np.testing.assert_allclose(values("linear", times, y[None], query)[0],
                               np.interp(query, times, y), rtol=0, atol=1e-12)
    # inside each segment the second differences vanish
    for a, b in zip(times[:-1], times[1:]):
        q = np.linspace(a, b, 7)
        assert np.abs(np.diff(values("linear", times, y[None], q)[0], 2)).max() < 1e-12


@pytest.mark.parametrize("n, horizon", CASES)
def test_cubic_is_mujoco_mpc_s_finite_difference_hermite_spline(n, horizon):
    times = knot_times(n, horizon)
    y = np.random.default_rng(3).normal(size=n)
    query = np.linspace(-1, horizon + 1, 201)
    np.testing.assert_allclose(values("cubic", times, y[None], query)[0],
                               [cubic_reference(times, y, t) for t in query], rtol=0, atol=1e-12)


def test_cubic_is_smooth_and_cubic_per_segment():
    times = knot_times(5, 13)
    y = np.array([0.0, 2.0, -1.0, 1.5, 0.2])
    f = lambda q: values("cubic", times, y[None], np.atleast_1d(q))[0]  # noqa: E731
    eps = 1e-6
    for k in range(1, 4):  # interior knots: left and right derivatives agree (C1)
        left = (f(times[k]) - f(times[k] - eps)) / eps
        right = (f(times[k] + eps) - f(times[k])) / eps
        assert left == pytest.approx(right, abs=1e-4), k
        # and equal the mean of the neighbouring chord slopes
        chords = np.diff(y)[k - 1:k + 1] / np.diff(times)[k - 1:k + 1]
        assert right == pytest.approx(chords.mean(), abs=1e-4)
    for a, b in zip(times[:-1], times[1:]):  # a cubic: fourth differences vanish
        q = np.linspace(a, b, 9)
        assert np.abs(np.diff(f(q), 4)).max() < 1e-10
    # not the linear interpolation: between knots the two differ for curved data
    q = np.linspace(times[0], times[-1], 97)
    assert np.abs(f(q) - np.interp(q, times, y)).max() > 0.1


@pytest.mark.parametrize("kind", ["linear", "cubic"])
def test_straight_lines_are_reproduced(kind):
    times = knot_times(6, 11)
    y = 0.3 * times - 1.0
    q = np.linspace(0, 10, 41)
    np.testing.assert_allclose(values(kind, times, y[None], q)[0], 0.3 * q - 1.0, atol=1e-12)


def test_unknown_kind_is_refused():
    with pytest.raises(ValueError, match="unknown interpolation"):
        basis("quadratic", knot_times(3, 4), [0.0])


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("n, horizon", [(3, 4), (4, 10), (4, 6), (5, 16)])
@pytest.mark.parametrize("steps", [1, 2, 5])
def test_shift_resamples_the_spline_steps_later(kind, n, horizon, steps):
    spline = KnotSpline(kind, n, horizon)
    y = np.random.default_rng(4).normal(size=(2, n))
    ref = {"zero": zero_reference, "cubic": cubic_reference,
           "linear": lambda tt, yy, t: np.interp(t, tt, yy)}[kind]
    expected = [[ref(spline.times, row, t + steps) for t in spline.times] for row in y]
    np.testing.assert_allclose(spline.shifted(y, steps), expected, rtol=0, atol=1e-12)
    # the last knot holds the last value; values and inputs are the spline at steps 0…H−1
    np.testing.assert_allclose(spline.shifted(y, steps)[:, -1], y[:, -1], atol=1e-12)
    np.testing.assert_allclose(spline.value(y, steps), [ref(spline.times, row, steps) for row in y],
                               rtol=0, atol=1e-12)
    expected_inputs = [[ref(spline.times, row, t) for t in range(horizon)] for row in y]
    np.testing.assert_allclose(spline.inputs(y), expected_inputs, rtol=0, atol=1e-12)
    np.testing.assert_allclose(spline.shifted(y), spline.shifted(y, 1))


@pytest.mark.parametrize("kind", ["zero", "linear"])
def test_one_knot_per_step_shifts_like_a_plan_with_its_end_held(kind):
    spline = KnotSpline(kind, 6, 6)
    y = np.arange(12, dtype=float).reshape(2, 6)
    np.testing.assert_allclose(spline.shifted(y), np.concatenate([y[:, 1:], y[:, -1:]], 1),
                               atol=1e-12)
    np.testing.assert_allclose(spline.shifted(y, 4), np.concatenate([y[:, 4:]] + [y[:, -1:]] * 4, 1),
                               atol=1e-12)
