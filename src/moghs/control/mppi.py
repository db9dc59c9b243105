"""MPPI trajectory optimisation as in RoboGrammar's ``simulate()`` (spec evaluation.md §6).

RoboGrammar's planner is the default :class:`~moghs.control.planner.SamplingPlanner`:
one input per control step sampled with the DefaultInputSampler
(:class:`~moghs.control.inputs.StepInputs`) and the softmax-weighted update
(:class:`~moghs.control.updates.MPPIUpdate`). :class:`MPPI` is that planner under
its own name, with the plan and history as attributes. The episode loop, the main
simulation and its checks live in ``moghs.control.planner`` and
``moghs.control.simulation``; they are importable from here too, where the
rest of the package has always found them.
"""

from __future__ import annotations

from moghs.config import ConfigError
from moghs.sim.world import World

from .config import PlannerConfig
from .inputs import NOISE_FILTER, Sampler
from .planner import SamplingPlanner, plan_episode
from .simulation import (MAX_ROOT_HEIGHT, MAX_ROOT_SPEED, Episode, MainSimulation, RewardFn,
                         blow_up_reason, default_threads, replay_episode, stalled)

__all__ = ["MAX_ROOT_HEIGHT", "MAX_ROOT_SPEED", "MPPI", "NOISE_FILTER", "Episode",
           "MainSimulation", "RewardFn", "Sampler", "blow_up_reason", "default_threads",
           "plan_episode", "replay_episode", "stalled"]


class MPPI(SamplingPlanner):
    """The planner of RoboGrammar: a plan U, a history of applied inputs, batched rollouts.

    Only for configs that describe it (sampler "mppi", knots 0), so that a config
    asking for another planner is never silently run as this one.
    """

    def __init__(self, world: World, reward_fn: RewardFn, config: PlannerConfig, horizon: int,
                 seed: int, runner, threads: int):
        if config.sampler != "mppi" or config.knots != 0:
            raise ConfigError(f"MPPI is the planner of field 'sampler' 'mppi' with field "
                              f"'knots' 0, not sampler '{config.sampler}' with knots "
                              f"{config.knots}; use moghs.control.planner.make_planner")
        # sampler "mppi" with knots 0: make_inputs and make_update_rule give StepInputs
        # and MPPIUpdate, so every option reaches them the one way it reaches any planner
        super().__init__(world, reward_fn, config, horizon, seed, runner, threads)

    @property
    def sampler(self) -> Sampler:
        return self.inputs.sampler

    @property
    def plan(self):
        """U [dof, H]: the input of each control step of the horizon."""
        return self.inputs.nominal

    @plan.setter
    def plan(self, value):
        self.inputs.nominal = value

    @property
    def history(self):
        """Hs [dof, H]: the last H applied inputs, oldest first."""
        return self.inputs.history

    @history.setter
    def history(self, value):
        self.inputs.history = value
