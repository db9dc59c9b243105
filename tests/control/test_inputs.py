"""Plan parameterisations (moghs.control.inputs).

- one input per control step (knots 0): the samples are RoboGrammar's DefaultInputSampler's
  (spec evaluation.md §6.2), unchanged; with ``keep_nominal`` only sample 0 becomes the plan;
- knots: sample 0 is the nominal knots, the others the nominal plus white Gaussian noise of
  std ``warm_start_std`` per knot entry (no FIR filter: neighbouring knots uncorrelated);
- knots: the inputs are the spline at the H control steps; ``advance`` hands out the first
  input (the first knot) and re-samples the spline one step later, so a plan advanced past
  its horizon holds its last value (where one input per step falls back to 0, §6.4).
"""

from __future__ import annotations

import numpy as np
import pytest

from moghs.control.config import PlannerConfig
from moghs.control.inputs import KnotInputs, Sampler, StepInputs, make_inputs
from moghs.control.interpolation import KnotSpline


def test_step_inputs_sample_as_robogrammar():
    dof, H = 3, 8
    inputs = StepInputs(dof, H, 0.05, 0.25)
    rng = np.random.default_rng(0)
    inputs.nominal, inputs.history = rng.normal(size=(dof, H)), rng.normal(size=(dof, H))
    got = inputs.sample(10, np.random.default_rng([3, 1]), keep_nominal=False)
    want = Sampler(dof, H, 0.05, 0.25).sample(inputs.nominal, inputs.history, 10,
                                              np.random.default_rng([3, 1]))
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(inputs.inputs(got), got)
    kept = inputs.sample(10, np.random.default_rng([3, 1]), keep_nominal=True)
    np.testing.assert_array_equal(kept[0], inputs.nominal)
    np.testing.assert_array_equal(kept[1:], want[1:])
    assert not np.array_equal(want[0], inputs.nominal)


def test_step_inputs_advance_appends_a_zero_input():
    inputs = StepInputs(2, 4, 0.05, 0.25)
    plan = np.arange(8, dtype=float).reshape(2, 4) + 1
    inputs.nominal = plan.copy()
    u = inputs.advance()
    np.testing.assert_array_equal(u, plan[:, 0])
    np.testing.assert_array_equal(inputs.nominal, np.concatenate([plan[:, 1:], np.zeros((2, 1))], 1))
    np.testing.assert_array_equal(inputs.history[:, -1], plan[:, 0])


def test_knot_samples_are_the_nominal_plus_white_noise():
    dof, n_knots, std = 2, 5, 0.3
    inputs = KnotInputs(dof, 8, n_knots, "linear", std)
    inputs.nominal = np.array([[0.5, -0.5, 1.0, 0.0, 2.0], [1.0, 1.0, 1.0, 1.0, 1.0]])
    for keep in (True, False):  # sample 0 is the nominal for every rule in knot mode
        x = inputs.sample(6000, np.random.default_rng(1), keep_nominal=keep)
        assert x.shape == (6000, dof, n_knots)
        np.testing.assert_array_equal(x[0], inputs.nominal)
    noise = (x[1:] - inputs.nominal) / std
    assert noise.std() == pytest.approx(1.0, rel=0.03)
    np.testing.assert_allclose(noise.std(axis=0), 1.0, rtol=0.06)
    np.testing.assert_allclose(noise.mean(axis=0), 0.0, atol=0.05)
    lag1 = np.mean(noise[:, :, :-1] * noise[:, :, 1:])  # white along the knots
    assert abs(lag1) < 0.02
    quiet = KnotInputs(dof, 8, n_knots, "linear", 0.0)
    quiet.nominal = inputs.nominal
    np.testing.assert_array_equal(quiet.sample(4, np.random.default_rng(2), False),
                                  np.broadcast_to(inputs.nominal, (4, dof, n_knots)))


@pytest.mark.parametrize("kind", ["zero", "linear", "cubic"])
def test_knot_inputs_are_the_spline_at_the_control_steps(kind):
    inputs = KnotInputs(2, 7, 3, kind, 0.2)
    x = inputs.sample(5, np.random.default_rng(3), keep_nominal=True)
    got = inputs.inputs(x)
    assert got.shape == (5, 2, 7)
    spline = KnotSpline(kind, 3, 7)
    for k in range(5):
        np.testing.assert_allclose(got[k], spline.inputs(x[k]), rtol=0, atol=1e-14)
    np.testing.assert_allclose(got[:, :, 0], x[:, :, 0], atol=1e-14)  # knot 0 at step 0
    np.testing.assert_allclose(got[:, :, -1], x[:, :, -1], atol=1e-14)  # last knot at step H−1


@pytest.mark.parametrize("kind", ["zero", "linear", "cubic"])
def test_knot_plans_run_their_spline_and_resample_it_for_the_next_update(kind):
    inputs = KnotInputs(2, 7, 4, kind, 0.2)
    knots = np.array([[1.0, -1.0, 2.0, 0.5], [0.0, 0.3, 0.6, -0.9]])
    inputs.nominal = knots.copy()
    planned = inputs.inputs(knots)  # [2, 7]: what the update's rollout of this plan applied
    u = inputs.advance()
    np.testing.assert_array_equal(u, knots[:, 0])  # the first knot sits at control step 0
    # after one step the nominal is the spline re-sampled one step later
    np.testing.assert_allclose(inputs.nominal, inputs.spline.shifted(knots, 1), atol=1e-14)
    if kind != "zero":  # a hold re-sampled inside its own step is unchanged
        assert not np.allclose(inputs.nominal, knots)
    # without an update the plan runs on as planned, also past where its knots would stall
    applied = [u] + [inputs.advance() for _ in range(6)]
    np.testing.assert_allclose(np.array(applied).T, planned, rtol=0, atol=1e-14)
    np.testing.assert_allclose(inputs.nominal, inputs.spline.shifted(knots, 7), atol=1e-14)
    for _ in range(3):  # past the horizon: the plan holds its last value
        u = inputs.advance()
    np.testing.assert_allclose(u, knots[:, -1], atol=1e-12)
    np.testing.assert_allclose(inputs.nominal, np.repeat(knots[:, -1:], 4, axis=1), atol=1e-12)
    inputs.nominal = knots  # an update sets new knots: the run starts again from them
    np.testing.assert_array_equal(inputs.nominal, knots)
    np.testing.assert_array_equal(inputs.advance(), knots[:, 0])


def test_a_zero_order_hold_plan_moves_on_between_updates():
    """Knots 2 steps apart: re-sampling one step at a time would keep the first knot
    forever (1 step later is still inside its hold); the plan must reach knot 1."""
    inputs = KnotInputs(1, 7, 4, "zero", 0.2)
    inputs.nominal = np.array([[1.0, 2.0, 3.0, 4.0]])
    applied = [inputs.advance()[0] for _ in range(7)]
    assert applied == [1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.0]


def test_make_inputs_follows_knots():
    step = make_inputs(PlannerConfig(), 3, 16)
    assert isinstance(step, StepInputs) and step.nominal.shape == (3, 16)
    assert (step.sampler.history_std, step.sampler.warm_start_std) == (0.05, 0.25)
    knots = make_inputs(PlannerConfig(knots=5, interpolation="cubic", warm_start_std=0.4), 3, 16)
    assert isinstance(knots, KnotInputs) and knots.nominal.shape == (3, 5)
    assert knots.spline.kind == "cubic" and knots.std == 0.4


def test_a_warm_start_spread_scales_each_warm_start_sample_s_noise():
    """Spread s: the warm-start (odd) samples' noise stds run log-uniformly from std / s to
    std · s; the history-replay samples and the random draws are those of spread 1."""
    from moghs.control.inputs import spread_stds
    np.testing.assert_allclose(spread_stds(1.0, 2.0, 3), [0.5, 1.0, 2.0])
    np.testing.assert_array_equal(spread_stds(0.3, 1.0, 4), [0.3] * 4)
    np.testing.assert_array_equal(spread_stds(0.3, 4.0, 1), [0.3])
    dof, H, n = 2, 8, 10
    plan, history = np.zeros((dof, H)), np.zeros((dof, H))
    plain = Sampler(dof, H, 0.05, 1.0).sample(plan, history, n, np.random.default_rng(5))
    spread = Sampler(dof, H, 0.05, 1.0, 2.0).sample(plan, history, n, np.random.default_rng(5))
    np.testing.assert_array_equal(spread[0::2], plain[0::2])  # history samples unchanged
    # zero plan and history: a sample is its filtered noise, linear in the std
    np.testing.assert_allclose(spread[1::2], plain[1::2] * spread_stds(1.0, 2.0, 5)[:, None, None])
    knots = KnotInputs(dof, H, 4, "linear", 1.0, 2.0)
    flat = KnotInputs(dof, H, 4, "linear", 1.0)
    a = knots.sample(5, np.random.default_rng(2), False)
    b = flat.sample(5, np.random.default_rng(2), False)
    np.testing.assert_array_equal(a[0], 0.0)
    np.testing.assert_allclose(a[1:], b[1:] * spread_stds(1.0, 2.0, 4)[:, None, None])
    cfg = PlannerConfig(warm_start_std=1.0, warm_start_spread=2.0)
    assert make_inputs(cfg, dof, H).sampler.warm_start_spread == 2.0
    assert make_inputs(PlannerConfig(knots=4, interpolation="zero", warm_start_spread=3.0),
                       dof, H).spread == 3.0
