"""MPPI input sampler (RoboGrammar's DefaultInputSampler) against spec evaluation.md §6.2, §12 item 4.

- with plan U = 0 and history Hs = 0, odd samples have per-entry std 0.25·‖c‖₂ ≈ 0.151 and
  even samples 0.05·‖c‖₂ ≈ 0.030 (‖c‖₂ of the 5-tap FIR ≈ 0.6046);
- even sample k blends the plan into a periodic repetition of the last ℓ history columns,
  ℓ = ((k/2) mod (H/2)) + H/2 + 1, i.e. ℓ cycles 9…16 for H = 16 and 17…32 for H = 32:
  X[:, j] = t_j·P[:, j mod ℓ] + (1 − t_j)·U[:, j], t_j = (j + 1)/H;
- odd samples are the plan plus noise (exactly the plan with zero noise std);
- the noise is the FIR-filtered white noise along time: its lag correlations are those of c.
"""

from __future__ import annotations

import numpy as np
import pytest

from moghs.control import Sampler
from moghs.control.mppi import NOISE_FILTER

C = np.array([0.10422766377112629, 0.3239870556899027, 0.3658903830367387,
              0.3239870556899027, 0.10422766377112629])
HISTORY_STD, WARM_START_STD = 0.05, 0.25


def expected_blend(plan, history, k):
    """Independent transcription of §6.2 step 1 for sample k (even)."""
    dof, H = plan.shape
    period = ((k // 2) % (H // 2)) + H // 2 + 1
    P = history[:, H - period:]  # the last ℓ columns, oldest first
    x = np.zeros_like(plan)
    for j in range(H):
        t = (j + 1) / H
        x[:, j] = t * P[:, j % period] + (1 - t) * plan[:, j]
    return x, period


def test_filter_constants():
    np.testing.assert_array_equal(NOISE_FILTER, C)
    assert C.sum() == pytest.approx(1.2223, abs=1e-4)
    assert np.linalg.norm(C) == pytest.approx(0.6046, abs=1e-4)


def test_noise_std_of_odd_and_even_samples():
    dof, H, n = 3, 16, 4000
    sampler = Sampler(dof, H, HISTORY_STD, WARM_START_STD)
    x = sampler.sample(np.zeros((dof, H)), np.zeros((dof, H)), n, np.random.default_rng(123))
    assert x.shape == (n, dof, H)
    odd, even = x[1::2], x[0::2]
    # zero plan and history: the means are 0, the std per entry is σ·‖c‖₂
    assert odd.std() == pytest.approx(WARM_START_STD * np.linalg.norm(C), rel=0.05)
    assert even.std() == pytest.approx(HISTORY_STD * np.linalg.norm(C), rel=0.05)
    assert odd.std() == pytest.approx(0.151, rel=0.05)
    assert even.std() == pytest.approx(0.030, rel=0.05)
    # every entry (dof, time) has the same spread: check per entry with a looser bound
    per_entry_odd = odd.std(axis=0)
    per_entry_even = even.std(axis=0)
    assert np.all(np.abs(per_entry_odd / 0.1512 - 1) < 0.12), per_entry_odd
    assert np.all(np.abs(per_entry_even / 0.0302 - 1) < 0.12), per_entry_even
    assert abs(odd.mean()) < 0.005 and abs(even.mean()) < 0.001


def test_noise_is_low_pass_along_time_and_independent_across_dofs():
    dof, H, n = 2, 16, 6000
    sampler = Sampler(dof, H, HISTORY_STD, WARM_START_STD)
    x = sampler.sample(np.zeros((dof, H)), np.zeros((dof, H)), n, np.random.default_rng(7))[1::2]
    x = x / (WARM_START_STD * np.linalg.norm(C))
    energy = C @ C
    for lag in (1, 2, 3, 4, 5):
        expected = (C[:-lag] @ C[lag:] / energy) if lag < len(C) else 0.0
        got = np.mean(x[:, :, :-lag] * x[:, :, lag:])
        assert got == pytest.approx(expected, abs=0.02), (lag, got, expected)
    cross = np.mean(x[:, 0, :] * x[:, 1, :])
    assert abs(cross) < 0.02


@pytest.mark.parametrize("H", [16, 32])
def test_even_sample_periods_cycle(H):
    dof, n = 2, 3 * H  # several full cycles of ℓ
    sampler = Sampler(dof, H, 0.0, 0.0)  # zero noise: samples are the deterministic means
    # history column c holds (c + 1) in dof 0 and 100 + (c + 1) in dof 1: every value names its column
    history = np.stack([np.arange(1, H + 1), 100 + np.arange(1, H + 1)]).astype(float)
    plan = np.zeros((dof, H))
    x = sampler.sample(plan, history, n, np.random.default_rng(0))
    periods = []
    for k in range(0, n, 2):
        expected, period = expected_blend(plan, history, k)
        np.testing.assert_allclose(x[k], expected, rtol=0, atol=1e-15, err_msg=f"sample {k}")
        periods.append(period)
        # with plan 0: X[:, j] = t_j·P[:, j mod ℓ], and P[:, 0] is history column H − ℓ
        t = (np.arange(H) + 1) / H
        cols = H - period + np.arange(H) % period
        np.testing.assert_allclose(x[k, 0], t * (cols + 1), atol=1e-15)
    cycle = list(range(H // 2 + 1, H + 1))
    assert periods[:len(cycle)] == cycle  # 9…16 for H = 16, 17…32 for H = 32
    assert periods == (cycle * 3)[:len(periods)]


def test_even_samples_blend_plan_into_history():
    dof, H = 3, 16
    rng = np.random.default_rng(1)
    plan, history = rng.normal(size=(dof, H)), rng.normal(size=(dof, H))
    x = Sampler(dof, H, 0.0, 0.0).sample(plan, history, 20, np.random.default_rng(0))
    for k in range(0, 20, 2):
        np.testing.assert_allclose(x[k], expected_blend(plan, history, k)[0], atol=1e-14)
        # the last column is pure history (t = 1), and the first mostly plan (t = 1/H)
        np.testing.assert_allclose(x[k][:, -1], expected_blend(plan, history, k)[0][:, -1])


def test_odd_samples_with_zero_std_equal_the_plan():
    dof, H = 3, 16
    rng = np.random.default_rng(2)
    plan, history = rng.normal(size=(dof, H)), rng.normal(size=(dof, H))
    x = Sampler(dof, H, 0.05, 0.0).sample(plan, history, 9, np.random.default_rng(0))
    for k in range(1, 9, 2):
        np.testing.assert_array_equal(x[k], plan)


def test_odd_noise_is_added_to_the_plan_unclipped():
    dof, H = 2, 16
    plan = np.full((dof, H), 5.0)  # far outside any "joint range": no clipping (§6.2 step 4)
    x = Sampler(dof, H, HISTORY_STD, WARM_START_STD).sample(plan, np.zeros((dof, H)), 2000,
                                                            np.random.default_rng(3))
    odd = x[1::2]
    assert odd.mean() == pytest.approx(5.0, abs=0.01)
    assert odd.std() == pytest.approx(0.1512, rel=0.05)
    assert odd.max() > 5.4 and odd.min() < 4.6


def test_sampling_is_reproducible_from_the_generator():
    dof, H = 4, 16
    s = Sampler(dof, H, HISTORY_STD, WARM_START_STD)
    plan, hist = np.zeros((dof, H)), np.ones((dof, H))
    a = s.sample(plan, hist, 64, np.random.default_rng([5, 0]))
    b = s.sample(plan, hist, 64, np.random.default_rng([5, 0]))
    c = s.sample(plan, hist, 64, np.random.default_rng([5, 1]))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # the inputs are not modified
    assert np.all(plan == 0) and np.all(hist == 1)
