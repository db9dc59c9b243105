"""Control layer: sampling-based trajectory optimisation over batched MuJoCo rollouts.

The default planner is RoboGrammar's MPPI; ``PlannerConfig`` also offers predictive
sampling and CEM updates, knot (spline) plans and replanning every few control steps.
"""

from .config import PRESETS, PlannerConfig, physics_steps_per_evaluation, planner_preset
from .mppi import MPPI, Episode, Sampler, plan_episode, replay_episode
from .planner import Planner, make_planner

__all__ = ["PRESETS", "PlannerConfig", "planner_preset", "Episode", "MPPI", "Sampler",
           "plan_episode", "replay_episode", "Planner", "make_planner",
           "physics_steps_per_evaluation"]
