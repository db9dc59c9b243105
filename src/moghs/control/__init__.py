"""Control layer: MPPI trajectory optimisation over batched MuJoCo rollouts."""

from .config import PRESETS, PlannerConfig, planner_preset
from .mppi import Episode, MPPI, Sampler, plan_episode, replay_episode

__all__ = ["PRESETS", "PlannerConfig", "planner_preset", "Episode", "MPPI", "Sampler",
           "plan_episode", "replay_episode"]
