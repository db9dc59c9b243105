"""Planner settings, with the ``paper`` and ``quick`` presets."""

from __future__ import annotations

import dataclasses
import math
import numbers

from moghs.config import ConfigError, check_parallelism, with_overrides


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """MPPI as RoboGrammar's ``simulate()`` runs it (spec evaluation.md §6.1).

    ``horizon`` None means "the task's own horizon" (16, or 32 for the wall
    tasks). ``threads`` 0 means all cores.
    """
    first_samples: int = 512
    samples: int = 64
    horizon: int | None = None
    interval: int = 16
    episode_len: int = 128
    kappa: float = 1.0
    gamma: float = 0.99
    history_std: float = 0.05
    warm_start_std: float = 0.25
    threads: int = 0

    def __post_init__(self):
        # Every field is checked: a NaN kappa or a negative std was accepted before and
        # silently made every design invalid (NaN weights), which looks like bad designs.
        for name in ("first_samples", "samples", "interval", "episode_len"):
            _whole(name, getattr(self, name), 1)
        if self.horizon is not None:
            _whole("horizon", self.horizon, 2)
        kappa = _finite("kappa", self.kappa)
        if kappa <= 0:
            raise ConfigError(f"field 'kappa' must be positive, got {self.kappa}")
        gamma = _finite("gamma", self.gamma)
        if not 0 < gamma <= 1:
            raise ConfigError(f"field 'gamma' must be in (0, 1], got {self.gamma}")
        for name in ("history_std", "warm_start_std"):
            if _finite(name, getattr(self, name)) < 0:
                raise ConfigError(f"field '{name}' must be 0 or more (a standard deviation), "
                                  f"got {getattr(self, name)}")
        if isinstance(self.threads, bool) or not isinstance(self.threads, numbers.Integral):
            raise ConfigError(f"field 'threads' must be a whole number (0 for all cores), "
                              f"got {self.threads!r}")
        # above the cores: lowered with a ParallelismWarning (see check_parallelism)
        object.__setattr__(self, "threads", check_parallelism("field 'threads'", self.threads))


def _whole(name: str, value, least: int) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"field '{name}' must be a whole number, got {value!r}")
    if value < least:
        raise ConfigError(f"field '{name}' must be at least {least}, got {value}")


def _finite(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"field '{name}' must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"field '{name}' must be a finite number, got {value}")
    return float(value)


PRESETS: dict[str, PlannerConfig] = {
    "paper": PlannerConfig(),
    # A small planner for demos and CI: same algorithm, a fraction of the compute.
    "quick": PlannerConfig(first_samples=16, samples=16, horizon=4, episode_len=16),
}


def planner_preset(name: str = "paper", overrides=None) -> PlannerConfig:
    try:
        base = PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown preset '{name}'; known presets: {', '.join(PRESETS)}") from None
    return with_overrides(base, overrides)
