"""Sampling planners behind one interface, and the episode loop written once against it.

The model is mujoco_mpc's: a planner is updated from the current state (one
batched rollout of all its samples) and advanced one control step at a time,
handing out the input to apply. :func:`run_episode` is the only episode loop;
:class:`SamplingPlanner` is every planner ``PlannerConfig`` describes, a
parameterisation (``moghs.control.inputs``) plus an update rule
(``moghs.control.updates``), so a new sampler or parameterisation is one small
class, not another branch in the loop.

Every sample's rollout runs inside ``mujoco.rollout`` (C, multi-threaded), ONE call per
update for all samples: the planner's Python work per update is a handful of array
operations on the whole batch, so its cost stays small next to the physics.

- One planner state. With no external noise, RoboGrammar's 64 sample simulators stay
  in lockstep with the main simulation, so every update starts from the main
  simulation's state (including the solver warm start) and the 64 redundant "advance"
  copies are skipped (spec evaluation.md §6.6, [prop]).
- Rewards of sensor tasks: MuJoCo computes sensors before integrating, so such
  rollouts take one extra step and drop the first sensor row (post-step sensors).
- Noise for update u comes from a generator keyed on (seed, u); the exact mt19937
  stream of the original is not needed (§6.2).
"""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from typing import Callable

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from moghs.sim.world import World

from .config import (PlannerConfig, physics_steps_per_evaluation, update_steps,
                     updates_per_episode)
from .inputs import Inputs, make_inputs
from .simulation import (Episode, MainSimulation, RewardFn, default_threads, replay_episode,
                         stalled)
from .updates import UpdateRule, make_update_rule

# the step counts of an episode are config arithmetic (moghs.control.config); here too,
# next to the loop whose counter they match
__all__ = ["Planner", "SamplingPlanner", "make_planner", "plan_episode", "run_episode",
           "physics_steps_per_evaluation", "update_steps", "updates_per_episode"]


class Planner(ABC):
    """What the episode loop needs of a planner.

    ``physics_steps`` counts the physics steps of the planner's own rollouts and
    ``updates`` its updates so far.
    """
    physics_steps: int = 0
    updates: int = 0

    @abstractmethod
    def update(self, state: np.ndarray, warmstart: np.ndarray, n: int) -> None:
        """Improve the plan from ``state`` (``World.get_state`` layout) with n samples."""

    @abstractmethod
    def advance(self) -> np.ndarray:
        """The input [dof] for the next control step; the plan moves on by one step."""


class SamplingPlanner(Planner):
    """Sample parameters around the plan, roll them all out at once, let the rule choose."""

    def __init__(self, world: World, reward_fn: RewardFn, config: PlannerConfig, horizon: int,
                 seed: int, runner: "mj_rollout.Rollout", threads: int,
                 inputs: Inputs | None = None, rule: UpdateRule | None = None):
        config.check_horizon(horizon)
        self.world, self.reward_fn, self.config = world, reward_fn, config
        self.horizon, self.seed, self.runner = horizon, seed, runner
        self.inputs = inputs if inputs is not None else make_inputs(config, world.dof, horizon)
        self.rule = rule if rule is not None else make_update_rule(config)
        self.model = planning_model(world.model, config.plan_timestep)
        self.datas = [mujoco.MjData(self.model) for _ in range(threads)]
        self.updates = 0
        self.physics_steps = 0
        discount = config.gamma ** np.arange(horizon)
        # per physics step of a rollout; a coarse step stands for plan_timestep fine ones
        self._discount = np.repeat(discount, config.plan_substeps) * config.plan_timestep

    def nominal_inputs(self) -> np.ndarray:
        """The current plan as inputs [dof, H], one per control step of the horizon."""
        return self.inputs.inputs(self.inputs.nominal)

    def update(self, state, warmstart, n):
        model = self.model
        rng = np.random.default_rng([self.seed, self.updates])
        params = self.inputs.sample(n, rng, self.rule.keeps_nominal)  # [n, dof, P]
        x = self.inputs.inputs(params)  # [n, dof, H]
        ctrl = np.repeat(x.transpose(0, 2, 1), self.config.plan_substeps, axis=1)  # [n, H*s, dof]
        steps = ctrl.shape[1]
        if self.reward_fn.needs_sensors:
            ctrl = np.concatenate([ctrl, ctrl[:, -1:]], axis=1)  # one extra step: post-step sensors
        states, sens = self.runner.rollout(model, self.datas, state[None], ctrl,
                                           initial_warmstart=warmstart[None])
        self.physics_steps += ctrl.shape[0] * ctrl.shape[1]
        self.updates += 1
        post_sens = sens[:, 1:] if self.reward_fn.needs_sensors else None
        rewards = self.reward_fn(states[:, :steps], post_sens)  # [n, steps]
        returns = rewards @ self._discount
        returns[~np.isfinite(returns)] = -np.inf
        returns[stalled(self.world, states, state[self.world.offsets["time"]],
                        model.opt.timestep)] = -np.inf
        chosen = self.rule.choose(params, returns)
        if chosen is not None:  # None: every sample blew up, keep the current plan
            self.inputs.nominal = chosen

    def advance(self):
        return self.inputs.advance()


def planning_model(model: mujoco.MjModel, factor: int) -> mujoco.MjModel:
    """The model a planner rolls out: the world's own, or a copy whose timestep is
    ``factor`` times longer (``PlannerConfig.plan_timestep``). Gains are forces per unit
    of state, so the motors stay the same continuous-time servo."""
    if factor == 1:
        return model
    coarse = copy.copy(model)
    coarse.opt.timestep = model.opt.timestep * factor
    return coarse


def make_planner(world: World, reward_fn: RewardFn, config: PlannerConfig, horizon: int,
                 seed: int, runner: "mj_rollout.Rollout", threads: int) -> Planner:
    """The planner ``config`` describes, rolling out through ``runner``."""
    return SamplingPlanner(world, reward_fn, config, horizon, seed, runner, threads)


def run_episode(planner: Planner, main: MainSimulation, config: PlannerConfig,
                progress: Callable[[int, int], None] | None = None) -> Episode:
    """The episode loop (spec §6.6, with ``replan``): one update with ``first_samples``,
    then at control steps 0, replan, 2·replan, … an update with ``samples``; every control
    step applies the planner's next input to the main simulation."""
    replan_at = set(update_steps(config))
    planner.update(main.state, main.data.qacc_warmstart, config.first_samples)
    rewards, inputs = [], []
    for j in range(config.episode_len):
        if j in replan_at:
            planner.update(main.state, main.data.qacc_warmstart, config.samples)
        u = planner.advance()
        r, reason = main.step(u)
        inputs.append(u)
        rewards.append(r)
        if reason is not None:
            return Episode(np.array(inputs), np.concatenate(rewards),
                           planner.physics_steps + main.steps, False, reason)
        if progress is not None:
            progress(j + 1, config.episode_len)
    return Episode(np.array(inputs), np.concatenate(rewards), planner.physics_steps + main.steps,
                   True, None)


def plan_episode(world: World, reward_fn: RewardFn, config: PlannerConfig, horizon: int,
                 seed: int, threads: int = 0,
                 progress: Callable[[int, int], None] | None = None) -> Episode:
    """Plan and execute one episode (spec §6.6): 1 + ⌈episode_len / replan⌉ updates."""
    config.check_horizon(horizon)  # the task's horizon, when the config leaves it None
    threads = default_threads(threads or config.threads)
    if world.dof == 0:  # nothing to plan: the episode is the passive simulation
        return replay_episode(world, reward_fn, np.zeros((config.episode_len, 0)), config.interval)
    main = MainSimulation(world, reward_fn, config.interval)
    with mj_rollout.Rollout(nthread=threads) as runner:
        planner = make_planner(world, reward_fn, config, horizon, seed, runner, threads)
        return run_episode(planner, main, config, progress)
