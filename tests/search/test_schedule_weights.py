"""Exploration schedules and preference weights (spec search.md §2.2, §4.1, §5.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from moghs.search.schedule import epsilon
from moghs.search.weights import (default_steps, lattice_size, sample_weights, split_budget,
                                  weight_grid)

# spec §2.2: N = 2000, start 1.0, end 0.1, decay 0.3, exp-decay
EPS_TABLE = {0: 1.000, 200: 0.745, 500: 0.491, 1000: 0.270, 1500: 0.174, 1999: 0.132}


@pytest.mark.parametrize("j,expected", sorted(EPS_TABLE.items()))
def test_exp_decay_table(j, expected):
    eps = epsilon(j, 2000, 1.0, 0.1, 0.3, "exp")
    assert round(eps, 3) == pytest.approx(expected, abs=1e-12)
    assert abs(eps - expected) <= 0.0005


def test_exp_decay_is_the_default_and_monotone():
    values = [epsilon(j, 2000, 1.0, 0.1, 0.3) for j in range(2000)]
    assert values[0] == 1.0
    assert all(a > b for a, b in zip(values, values[1:]))
    assert all(0.1 < v <= 1.0 for v in values)
    assert values == [epsilon(j, 2000, 1.0, 0.1, 0.3, "exp") for j in range(2000)]


def test_shorter_run_decays_proportionally_faster():
    # a discrete-weights sub-run of 182 episodes ends where a 2000-episode run ends
    end_short = epsilon(181, 182, 1.0, 0.1, 0.3)
    end_long = epsilon(1999, 2000, 1.0, 0.1, 0.3)
    assert end_short == pytest.approx(0.1 + 0.9 * math.exp(-181 / (182 * 0.3)))
    assert abs(end_short - end_long) < 0.005
    for frac in (0.1, 0.25, 0.5, 0.9):
        assert epsilon(frac * 182, 182, 1.0, 0.1, 0.3) == pytest.approx(
            epsilon(frac * 2000, 2000, 1.0, 0.1, 0.3))


@pytest.mark.parametrize("j,expected", [(0, 1.0), (500, 0.775), (1000, 0.55), (1500, 0.325),
                                        (1999, 1.0 + 1999 / 2000 * (0.1 - 1.0)), (2000, 0.1)])
def test_linear_schedule(j, expected):
    assert epsilon(j, 2000, 1.0, 0.1, 0.3, "linear") == pytest.approx(expected, abs=1e-12)


def test_linear_schedule_ignores_decay():
    assert epsilon(700, 2000, 1.0, 0.1, 0.3, "linear") == epsilon(700, 2000, 1.0, 0.1, 0.9, "linear")


def test_unknown_schedule():
    with pytest.raises(ValueError, match="unknown epsilon schedule"):
        epsilon(0, 10, 1.0, 0.1, 0.3, "cosine")


# ------------------------------------------------------------------ weights

@pytest.mark.parametrize("m", [1, 2, 3, 5])
def test_l1_weights_on_simplex(m):
    rng = np.random.default_rng(0)
    w = sample_weights(rng, m, 2000, "l1")
    assert w.shape == (2000, m)
    assert (w >= 0).all()
    np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    one = sample_weights(rng, m)
    assert one.shape == (m,)
    assert (one >= 0).all() and one.sum() == pytest.approx(1.0)


@pytest.mark.parametrize("m", [1, 2, 3, 5])
def test_l2_weights_unit_norm(m):
    rng = np.random.default_rng(1)
    w = sample_weights(rng, m, 2000, "l2")
    assert w.shape == (2000, m)
    assert (w >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1.0, rtol=0, atol=1e-12)
    one = sample_weights(rng, m, norm="l2")
    assert one.shape == (m,) and np.linalg.norm(one) == pytest.approx(1.0)


def _ks_uniform(samples: np.ndarray) -> float:
    """Kolmogorov-Smirnov distance of samples in [0, 1] from U(0, 1)."""
    x = np.sort(samples)
    n = len(x)
    upper = np.arange(1, n + 1) / n - x
    lower = x - np.arange(n) / n
    return float(max(upper.max(), lower.max()))


def test_l1_dirichlet_uniform_in_2d():
    """In 2-D, w = (t, 1 - t) with t ~ U(0, 1)."""
    rng = np.random.default_rng(123)
    n = 20_000
    w = sample_weights(rng, 2, n, "l1")
    t = w[:, 0]
    np.testing.assert_allclose(w[:, 1], 1.0 - t, atol=1e-12)
    assert abs(t.mean() - 0.5) < 0.01
    assert abs(t.var() - 1.0 / 12.0) < 0.004
    # 99.9 % critical value of the KS statistic: 1.95 / sqrt(n)
    assert _ks_uniform(t) < 1.95 / math.sqrt(n)
    # deciles hold about a tenth each
    counts = np.histogram(t, bins=10, range=(0, 1))[0]
    assert (abs(counts / n - 0.1) < 0.015).all()


def test_l1_dirichlet_3d_marginals():
    """Dirichlet(1, 1, 1): each component has mean 1/3 and density 2(1 - x)."""
    rng = np.random.default_rng(7)
    n = 20_000
    w = sample_weights(rng, 3, n, "l1")
    np.testing.assert_allclose(w.mean(axis=0), 1 / 3, atol=0.01)
    # P(w_i <= x) = 1 - (1 - x)^2; the KS transform 1 - (1 - w)^2 is U(0, 1)
    for i in range(3):
        assert _ks_uniform(1.0 - (1.0 - w[:, i]) ** 2) < 1.95 / math.sqrt(n)


def test_l2_directions_uniform_in_2d():
    """L2 option: a uniform direction on the positive quadrant (angle ~ U(0, pi/2))."""
    rng = np.random.default_rng(5)
    n = 20_000
    w = sample_weights(rng, 2, n, "l2")
    angle = np.arctan2(w[:, 1], w[:, 0]) / (math.pi / 2)
    assert _ks_uniform(angle) < 1.95 / math.sqrt(n)


def test_weights_reproducible_and_unknown_norm():
    a = sample_weights(np.random.default_rng(3), 2, 5)
    b = sample_weights(np.random.default_rng(3), 2, 5)
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="unknown weight norm"):
        sample_weights(np.random.default_rng(0), 2, 5, "l3")


def test_weight_grid_eleven_weights():
    grid = weight_grid(2)
    assert grid.shape == (11, 2)
    expected = np.array([[i / 10, 1 - i / 10] for i in range(11)])
    np.testing.assert_allclose(grid, expected, atol=1e-15)
    np.testing.assert_allclose(grid.sum(axis=1), 1.0, atol=1e-15)
    assert (grid >= 0).all()
    assert len({tuple(r) for r in grid.tolist()}) == 11
    assert weight_grid(2, 4).shape == (5, 2)


@pytest.mark.parametrize("m,steps", [(3, 5), (4, 3), (5, 2), (6, 2), (3, 1), (1, 4)])
def test_weight_grid_is_the_simplex_lattice(m, steps):
    grid = weight_grid(m, steps)
    assert grid.shape == (lattice_size(m, steps), m)
    assert np.all(grid >= 0) and np.allclose(grid.sum(axis=1), 1.0)
    # every point is on the lattice, and no point twice
    k = np.rint(grid * steps)
    assert np.allclose(grid, k / steps)
    assert len({tuple(r) for r in k}) == len(k)


def test_default_lattice_sizes():
    assert [default_steps(m) for m in range(2, 7)] == [10, 5, 3, 2, 2]
    assert [lattice_size(m, default_steps(m)) for m in range(2, 7)] == [11, 21, 20, 15, 21]


def test_split_budget_paper():
    parts = split_budget(2000, 11)
    assert parts == [182] * 9 + [181] * 2
    assert sum(parts) == 2000


@pytest.mark.parametrize("episodes,parts", [(11, 11), (12, 11), (5, 11), (1, 3), (100, 7), (2001, 11)])
def test_split_budget_general(episodes, parts):
    out = split_budget(episodes, parts)
    assert len(out) == parts
    assert sum(out) == episodes
    assert max(out) - min(out) <= 1
    assert out == sorted(out, reverse=True)
