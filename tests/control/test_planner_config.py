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
    cfg = planner_preset("quick", {"kappa": "2.5", "history_std": "0", "warm_start_std": "0.5",
                                   "gamma": "1", "horizon": "none", "threads": "1"})
    assert (cfg.kappa, cfg.history_std, cfg.warm_start_std, cfg.gamma) == (2.5, 0.0, 0.5, 1.0)
    assert cfg.horizon is None and cfg.threads == 1
    for preset in PRESETS.values():  # the presets themselves pass their own checks
        assert dataclasses.replace(preset) == preset


def test_threads_above_the_cores_are_lowered_with_a_warning(monkeypatch):
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    with pytest.warns(ParallelismWarning, match="threads"):
        cfg = with_overrides(PRESETS["quick"], {"threads": "100000"})
    assert cfg.threads == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert PlannerConfig(threads=0).threads == 0  # all cores, resolved where it runs
