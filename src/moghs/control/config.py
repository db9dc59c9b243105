"""Planner settings, with the ``paper`` and ``quick`` presets."""

from __future__ import annotations

import dataclasses

from moghs.config import ConfigError, with_overrides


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
        for name in ("first_samples", "samples", "interval", "episode_len"):
            if getattr(self, name) < 1:
                raise ConfigError(f"field '{name}' must be at least 1, got {getattr(self, name)}")
        if self.horizon is not None and self.horizon < 2:
            raise ConfigError(f"field 'horizon' must be at least 2, got {self.horizon}")
        if self.threads < 0:
            raise ConfigError(f"field 'threads' must be 0 (all cores) or more, got {self.threads}")
        if not 0 < self.gamma <= 1:
            raise ConfigError(f"field 'gamma' must be in (0, 1], got {self.gamma}")
        if self.kappa <= 0:
            raise ConfigError(f"field 'kappa' must be positive, got {self.kappa}")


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
