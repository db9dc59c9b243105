"""Update rules (moghs.control.updates) on hand-made samples and returns.

- mppi: the softmax-weighted mean with weights exp(κ(R − max R)) (spec evaluation.md §6.3);
- ps: the sample with the highest return; on a tie the lowest index (the nominal);
- cem: the mean of the ``elites`` best samples; elites 1 is the ps choice; blown-up
  samples (return −inf) are never elites;
- every rule keeps the plan (returns None) when every sample blew up.
"""

from __future__ import annotations

import numpy as np
import pytest

from moghs.control.config import PlannerConfig
from moghs.control.updates import (CrossEntropy, MPPIUpdate, PredictiveSampling,
                                   make_update_rule)

RNG = np.random.default_rng(0)
PARAMS = RNG.normal(size=(7, 2, 4))
RETURNS = np.array([1.0, 3.5, -2.0, 3.0, 0.5, 3.4, -np.inf])


def test_mppi_is_the_softmax_weighted_mean():
    w = np.exp(0.7 * (RETURNS - RETURNS.max()))
    np.testing.assert_allclose(MPPIUpdate(0.7).choose(PARAMS, RETURNS),
                               (w[:, None, None] * PARAMS).sum(0) / w.sum(), rtol=1e-13)
    assert not MPPIUpdate.keeps_nominal


def test_ps_takes_the_best_sample_and_keeps_the_nominal_on_a_tie():
    rule = PredictiveSampling()
    assert rule.keeps_nominal
    np.testing.assert_array_equal(rule.choose(PARAMS, RETURNS), PARAMS[1])
    tie = np.array([2.0, 1.0, 2.0, -np.inf])
    np.testing.assert_array_equal(rule.choose(PARAMS[:4], tie), PARAMS[0])
    chosen = rule.choose(PARAMS, RETURNS)
    chosen += 1.0  # a copy, not a view into the samples
    assert not np.array_equal(chosen, PARAMS[1])


@pytest.mark.parametrize("elites", [1, 2, 3, 6])
def test_cem_is_the_mean_of_the_elites(elites):
    order = [1, 5, 3, 0, 4, 2]  # by return, best first; sample 6 blew up
    got = CrossEntropy(elites).choose(PARAMS, RETURNS)
    np.testing.assert_allclose(got, PARAMS[order[:elites]].mean(axis=0), rtol=1e-14)
    assert not CrossEntropy.keeps_nominal


def test_cem_with_one_elite_is_the_ps_choice():
    for seed in range(5):
        rng = np.random.default_rng(seed)
        params, returns = rng.normal(size=(9, 3, 5)), rng.normal(size=9)
        np.testing.assert_array_equal(CrossEntropy(1).choose(params, returns),
                                      PredictiveSampling().choose(params, returns))


def test_cem_never_averages_blown_up_samples():
    returns = np.array([-np.inf, 2.0, -np.inf, 1.0, -np.inf, -np.inf, -np.inf])
    np.testing.assert_allclose(CrossEntropy(5).choose(PARAMS, returns), PARAMS[[1, 3]].mean(0))


@pytest.mark.parametrize("rule", [MPPIUpdate(1.0), PredictiveSampling(), CrossEntropy(3)])
def test_every_rule_keeps_the_plan_when_every_sample_blew_up(rule):
    assert rule.choose(PARAMS, np.full(7, -np.inf)) is None


def test_make_update_rule_follows_sampler():
    assert isinstance(make_update_rule(PlannerConfig()), MPPIUpdate)
    assert make_update_rule(PlannerConfig(kappa=2.0)).kappa == 2.0
    assert isinstance(make_update_rule(PlannerConfig(sampler="ps")), PredictiveSampling)
    rule = make_update_rule(PlannerConfig(sampler="cem", elites=4))
    assert isinstance(rule, CrossEntropy) and rule.elites == 4
