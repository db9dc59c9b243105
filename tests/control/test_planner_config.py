"""PlannerConfig validates every field: ``kappa=nan`` once passed and made every design
invalid (NaN sample weights), which reads as "bad designs", not as a bad setting."""

from __future__ import annotations

import dataclasses
import os
import warnings

import pytest

from moghs.config import ConfigError, ParallelismWarning, with_overrides
from moghs.control.config import PRESETS, PlannerConfig, planner_preset


@pytest.mark.parametrize("field, value", [
    ("kappa", "nan"), ("kappa", "inf"), ("kappa", "-inf"), ("kappa", "0"), ("kappa", "-1"),
    ("gamma", "nan"), ("gamma", "inf"), ("gamma", "0"), ("gamma", "1.5"),
    ("history_std", "-1"), ("history_std", "nan"), ("history_std", "inf"),
    ("warm_start_std", "-0.1"), ("warm_start_std", "nan"), ("warm_start_std", "inf"),
    ("warm_start_spread", "0.5"), ("warm_start_spread", "nan"), ("warm_start_spread", "101"),
    ("first_samples", "0"), ("samples", "-3"), ("interval", "0"), ("episode_len", "0"),
    ("horizon", "1"), ("horizon", "nan"), ("threads", "-1"),
])
def test_bad_override_is_an_error_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=f"field '{field}'"):
        planner_preset("paper", {field: value})


@pytest.mark.parametrize("field, value", [
    ("kappa", "1"), ("samples", 2.0), ("samples", True), ("horizon", 4.0), ("gamma", None),
    ("threads", 1.0), ("history_std", "0.1"),
])
def test_wrong_types_in_python_are_errors_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=f"field '{field}'"):
        PlannerConfig(**{field: value})


def test_good_values_are_kept():
    cfg = planner_preset("tiny", {"kappa": "2.5", "history_std": "0", "warm_start_std": "0.5",
                                   "gamma": "1", "horizon": "none", "threads": "1"})
    assert (cfg.kappa, cfg.history_std, cfg.warm_start_std, cfg.gamma) == (2.5, 0.0, 0.5, 1.0)
    assert cfg.horizon is None and cfg.threads == 1
    for preset in PRESETS.values():  # the presets themselves pass their own checks
        assert dataclasses.replace(preset) == preset


def test_threads_above_the_cores_are_lowered_with_a_warning(monkeypatch):
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    with pytest.warns(ParallelismWarning, match="threads"):
        cfg = with_overrides(PRESETS["tiny"], {"threads": "100000"})
    assert cfg.threads == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert PlannerConfig(threads=0).threads == 0  # all cores, resolved where it runs


# --------------------------------------------------------------------------- planner options


def test_the_presets_are_the_original_planners():
    paper = PRESETS["paper"]
    assert paper == PlannerConfig(first_samples=512, samples=64, horizon=None, interval=16,
                                  episode_len=128, kappa=1.0, gamma=0.99, history_std=0.05,
                                  warm_start_std=0.25, threads=0, sampler="mppi", elites=None,
                                  knots=0, interpolation=None, replan=1, horizon_scale=1.0,
                                  plan_timestep=1, task_warm_start_std=())
    assert PRESETS["tiny"] == dataclasses.replace(paper, first_samples=16, samples=16,
                                                  horizon=4, episode_len=16)
    # fast and quick: the original's MPPI with fewer samples on a coarser planning model
    # (the frontier's choice); fast spins with its own noise
    assert PRESETS["fast"] == dataclasses.replace(paper, first_samples=32, samples=16,
                                                  plan_timestep=2, warm_start_std=0.5,
                                                  task_warm_start_std=(("spin", 1.5),))
    assert PRESETS["quick"] == dataclasses.replace(paper, first_samples=16, samples=8,
                                                   plan_timestep=4, horizon_scale=0.75,
                                                   warm_start_std=0.5,
                                                   task_warm_start_std=(("spin", 1.5),))
    assert set(PRESETS) == {"paper", "fast", "quick", "tiny"}


def test_fast_and_quick_fit_their_budgets():
    """fast: at most 1/8 of paper's physics steps on every task; quick: half of fast."""
    from moghs.control.config import physics_steps_per_evaluation
    def steps(preset, task_horizon):
        cfg = PRESETS[preset]
        return physics_steps_per_evaluation(cfg, cfg.horizon_for(task_horizon))

    for h in (16, 32):  # the flat-type tasks and the wall tasks
        paper = steps("paper", h)
        assert steps("fast", h) <= paper / 8
        assert steps("quick", h) <= paper / 16
    assert steps("fast", 16) == 268_288
    assert steps("quick", 16) == 51_968  # horizon 12 of the task's 16


def test_options_from_strings():
    cfg = planner_preset("tiny", {"sampler": "cem", "elites": "4", "knots": "3",
                                   "interpolation": "cubic", "replan": "2"})
    assert (cfg.sampler, cfg.elites, cfg.knots, cfg.interpolation, cfg.replan) == \
        ("cem", 4, 3, "cubic", 2)
    cfg = planner_preset("paper", {"sampler": "ps", "elites": "none", "interpolation": "None",
                                   "replan": "16"})
    assert (cfg.sampler, cfg.elites, cfg.interpolation, cfg.replan) == ("ps", None, None, 16)


@pytest.mark.parametrize("overrides, fields", [
    ({"sampler": "MPPI"}, ["sampler"]), ({"sampler": ""}, ["sampler"]),
    ({"sampler": "cem"}, ["elites", "sampler"]),  # cem needs its elite count
    ({"sampler": "cem", "elites": "0"}, ["elites"]), ({"sampler": "cem", "elites": "-2"}, ["elites"]),
    ({"sampler": "cem", "elites": "1.5"}, ["elites"]),
    ({"sampler": "cem", "elites": "17"}, ["elites", "samples", "first_samples"]),
    ({"sampler": "cem", "elites": "17", "samples": "32"}, ["elites", "first_samples"]),
    ({"knots": "1", "interpolation": "linear"}, ["knots"]),
    ({"knots": "-1"}, ["knots"]), ({"knots": "two"}, ["knots"]),
    ({"knots": "3"}, ["interpolation", "knots"]),  # knots need an interpolation
    ({"knots": "3", "interpolation": "quadratic"}, ["interpolation"]),
    ({"knots": "5", "interpolation": "zero"}, ["knots", "horizon"]),  # tiny's horizon is 4
    ({"replan": "0"}, ["replan"]), ({"replan": "-1"}, ["replan"]),
    ({"replan": "5"}, ["replan", "horizon"]),
    ({"plan_timestep": "0"}, ["plan_timestep"]), ({"plan_timestep": "-2"}, ["plan_timestep"]),
    ({"plan_timestep": "3"}, ["plan_timestep", "interval"]),  # 16 physics steps per control step
    ({"plan_timestep": "2", "interval": "5"}, ["plan_timestep", "interval"]),
])
def test_bad_option_values_are_errors_naming_the_fields(overrides, fields):
    with pytest.raises(ConfigError) as err:
        planner_preset("tiny", overrides)
    for field in fields:
        assert f"field '{field}'" in str(err.value), (field, str(err.value))


@pytest.mark.parametrize("overrides, fields", [
    ({"elites": "4"}, ["elites", "sampler"]),
    ({"sampler": "ps", "elites": "4"}, ["elites", "sampler"]),
    ({"interpolation": "linear"}, ["interpolation", "knots"]),
    ({"sampler": "ps", "kappa": "2"}, ["kappa", "sampler"]),
    ({"sampler": "cem", "elites": "2", "kappa": "0.5"}, ["kappa", "sampler"]),
    ({"knots": "3", "interpolation": "zero", "history_std": "0.1"}, ["history_std", "knots"]),
    ({"knots": "3", "interpolation": "zero", "history_std": "0"}, ["history_std", "knots"]),
])
def test_options_that_would_be_ignored_are_errors_naming_both_fields(overrides, fields):
    with pytest.raises(ConfigError) as err:
        planner_preset("tiny", overrides)
    for field in fields:
        assert f"field '{field}'" in str(err.value), (field, str(err.value))


@pytest.mark.parametrize("field, value", [
    ("sampler", 3), ("sampler", None), ("interpolation", 1), ("knots", 2.0), ("knots", True),
    ("replan", 1.0), ("replan", True), ("elites", 1.5), ("plan_timestep", 2.0),
    ("plan_timestep", True),
])
def test_wrong_option_types_in_python_are_errors_naming_the_field(field, value):
    extra = {"sampler": "cem"} if field == "elites" else {}
    if field == "interpolation":
        extra = {"knots": 2}
    with pytest.raises(ConfigError, match=f"field '{field}'"):
        PlannerConfig(**extra, **{field: value})


def test_the_options_each_planner_uses_are_accepted():
    for cfg in (PlannerConfig(sampler="ps"), PlannerConfig(sampler="cem", elites=64),
                PlannerConfig(sampler="mppi", kappa=3.0, knots=16, interpolation="zero",
                              warm_start_std=0.1, replan=16, horizon=16),
                PlannerConfig(knots=2, interpolation="linear", history_std=0.05)):
        assert dataclasses.replace(cfg) == cfg


def test_horizon_checks_wait_for_the_task_horizon():
    cfg = PlannerConfig(replan=20, knots=20, interpolation="cubic")  # the task's horizon: unknown
    cfg.check_horizon(32)
    with pytest.raises(ConfigError, match="field 'replan'.*16 control steps"):
        cfg.check_horizon(16)
    with pytest.raises(ConfigError, match="field 'knots'"):
        dataclasses.replace(cfg, replan=1).check_horizon(16)
    with pytest.raises(ConfigError, match="field 'horizon'"):
        PlannerConfig().check_horizon(1)


def test_horizon_scale_scales_each_tasks_own_horizon():
    cfg = PlannerConfig(horizon_scale=0.5)
    assert cfg.horizon_for(16) == 8 and cfg.horizon_for(32) == 16
    assert PlannerConfig().horizon_for(32) == 32
    assert PlannerConfig(horizon=6).horizon_for(32) == 6
    assert PlannerConfig(horizon_scale=0.01).horizon_for(16) == 2  # never below two steps


@pytest.mark.parametrize("bad", [0.0, -1.0, 5.0, float("nan"), "x"])
def test_horizon_scale_must_be_a_sensible_factor(bad):
    with pytest.raises(ConfigError, match="horizon_scale"):
        PlannerConfig(horizon_scale=bad)


def test_horizon_scale_with_a_fixed_horizon_is_refused():
    with pytest.raises(ConfigError, match="horizon_scale.*horizon"):
        PlannerConfig(horizon=8, horizon_scale=0.5)


# --------------------------------------------------------------------------- a task's own noise

def test_a_tasks_own_noise_reads_the_same_however_it_is_written():
    """``--set task_warm_start_std=wall:0.75,spin:1.5``, a dict and pairs are one setting:
    sorted pairs, equal and hashing equal, so a resumed run compares like with like."""
    written = [planner_preset("fast", {"task_warm_start_std": "wall:0.75, spin:1.5"}),
               PlannerConfig(task_warm_start_std={"spin": 1.5, "wall": 0.75}),
               PlannerConfig(task_warm_start_std=[["spin", 1.5], ("wall", 0.75)])]
    assert {c.task_warm_start_std for c in written} == {(("spin", 1.5), ("wall", 0.75))}
    assert hash(written[1]) == hash(PlannerConfig(task_warm_start_std="spin:1.5,wall:0.75"))
    assert PlannerConfig(task_warm_start_std="").task_warm_start_std == ()


def test_for_task_gives_the_named_task_its_noise_and_the_others_the_configs():
    cfg = planner_preset("fast", {"task_warm_start_std": "spin:1.5"})
    spin, flat = cfg.for_task("spin"), cfg.for_task("flat")
    assert spin == dataclasses.replace(cfg, warm_start_std=1.5, task_warm_start_std=())
    assert flat == dataclasses.replace(cfg, task_warm_start_std=())
    assert flat.warm_start_std == 0.5
    plain = PlannerConfig()
    assert plain.for_task("spin") is plain


@pytest.mark.parametrize("value, match", [
    ("spin", "task:std pairs"), ("spin:x", "must be a number"), ("spin:-0.1", "0 or more"),
    ("spin:nan", "finite"), ("spin:1,spin:2", "twice"), (":1", "pairs"),
])
def test_a_bad_tasks_own_noise_is_an_error_naming_the_field(value, match):
    with pytest.raises(ConfigError, match=f"field 'task_warm_start_std'.*{match}"):
        planner_preset("paper", {"task_warm_start_std": value})
