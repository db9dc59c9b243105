"""How a batch's learning rate follows B (``GHSConfig.batch_lr``, search/config.py): the
linear rule runs Adam at lr x B, the fixed one at lr, and B = 1 learns at lr under both."""

from __future__ import annotations

import pytest

from moghs.config import ConfigError, with_overrides
from moghs.search import SearchSettings, build
from moghs.search.config import DWeightsConfig, GHSConfig, MOGHSConfig

NET = dict(num_samples=4, opt_iter=2, batch_size=8, depth=15, torch_threads=1)


def optimiser_rate(learner) -> float:
    (group,) = learner.opt.param_groups
    return group["lr"]


def built(algo, tasks, batch, **overrides):
    settings = SearchSettings(algo=algo, tasks=tasks, episodes=12, evaluator="mock", workers=1,
                              batch=batch, algo_overrides=dict(NET, **overrides))
    algorithm, evaluator = build(settings)
    evaluator.close()
    return algorithm


@pytest.mark.parametrize("cls", [GHSConfig, MOGHSConfig, DWeightsConfig])
def test_the_rule(cls):
    assert cls().batch_lr == "linear"
    assert cls(batch=8).adam_lr == 1e-4 * 8
    assert cls(batch=8, batch_lr="fixed").adam_lr == 1e-4
    assert cls(batch=32, lr=3e-4).adam_lr == pytest.approx(9.6e-3)
    for rule in ("linear", "fixed"):  # one design per episode: lr itself, bit for bit
        assert cls(batch_lr=rule, lr=0.1).adam_lr == 0.1


def test_a_rule_that_does_not_exist_is_refused():
    with pytest.raises(ConfigError, match="batch_lr.*linear or fixed.*'sqrt'"):
        with_overrides(GHSConfig(), {"batch_lr": "sqrt"})
    assert with_overrides(GHSConfig(), {"batch_lr": "fixed"}).batch_lr == "fixed"


@pytest.mark.parametrize("algo,tasks", [("ghs", ["a"]), ("moghs", ["a", "b"])])
def test_the_optimiser_runs_at_the_rule_s_rate(algo, tasks):
    assert optimiser_rate(built(algo, tasks, 4).learner) == 4e-4
    assert optimiser_rate(built(algo, tasks, 4, batch_lr="fixed").learner) == 1e-4
    assert optimiser_rate(built(algo, tasks, 1).learner) == 1e-4


def test_a_discrete_weights_sub_run_learns_at_the_rule_s_rate():
    algo = built("dweights", ["a", "b"], 4)
    for i in (0, 5):
        assert optimiser_rate(algo._sub_run(i).learner) == 4e-4
    fixed = built("dweights", ["a", "b"], 4, batch_lr="fixed")
    assert optimiser_rate(fixed._sub_run(3).learner) == 1e-4


def test_linear_is_the_fixed_rule_at_lr_times_b():
    """How results/batch-quality-lr/b8 was run (--set lr=0.0008 before the linear rule):
    lr x B is the same double as the rate written out, so the evaluations are the same."""
    from conftest import run_fresh
    assert 1e-4 * 4 == 0.0004 and 1e-4 * 8 == 0.0008

    def evaluations(**overrides):
        settings = SearchSettings(algo="moghs", tasks=["a", "b"], episodes=4, evaluator="mock",
                                  workers=1, batch=4,
                                  algo_overrides=dict(NET, num_weights=3, **overrides))
        return [(e.episode, e.slot, e.key) for e in run_fresh(settings)[1].evaluations()]

    linear = evaluations()
    assert evaluations(batch_lr="fixed", lr=0.0004) == linear
    assert evaluations(batch_lr="fixed") != linear
