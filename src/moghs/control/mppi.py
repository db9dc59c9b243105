"""MPPI trajectory optimisation as in RoboGrammar's ``simulate()`` (spec evaluation.md §6).

Every sample's rollout runs inside ``mujoco.rollout`` (C, multi-threaded):
the planner's Python work per update is a handful of array operations on the
whole batch, so its cost stays small next to the physics. Three choices:

- One planner state. With no external noise, RoboGrammar's 64 sample
  simulators stay in lockstep with the main simulation, so we start every
  update from the main simulation's state (including the solver warm start)
  and skip the 64 redundant "advance" copies (§6.6, [prop]).
- Rewards come from post-step kinematics (§10.4 item 1). State-based rewards
  read the recorded states directly; rewards that need per-link geometry use
  sensors, which MuJoCo computes before integrating, so such rollouts take one
  extra step and drop the first sensor row.
- Noise for sample k of update u comes from a generator keyed on
  (seed, u); the exact mt19937 stream of the original is not needed (§6.2).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Callable, Protocol

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from moghs.sim.world import STATE_SPEC, World

from .config import PlannerConfig

# 5-tap low-pass FIR applied to the sampling noise (§6.2 step 3)
NOISE_FILTER = np.array([0.10422766377112629, 0.3239870556899027, 0.3658903830367387,
                         0.3239870556899027, 0.10422766377112629])
MAX_ROOT_SPEED = 20.0  # m/s; beyond this a trajectory is a simulation blow-up (§10.4 item 9)
MAX_ROOT_HEIGHT = 5.0  # m


class RewardFn(Protocol):
    """Per-physics-step rewards of a batch: states [B, T, nstate] (post-step) and
    link sensors [B, T, nsensor] (post-step, or None) -> rewards [B, T]."""
    needs_sensors: bool

    def __call__(self, states: np.ndarray, sensors: np.ndarray | None) -> np.ndarray: ...


def default_threads(threads: int = 0) -> int:
    return threads if threads > 0 else (os.cpu_count() or 1)


class Sampler:
    """RoboGrammar's DefaultInputSampler: half the samples replay recent motion."""

    def __init__(self, dof: int, horizon: int, history_std: float, warm_start_std: float):
        self.dof, self.horizon = dof, horizon
        self.history_std, self.warm_start_std = history_std, warm_start_std
        self._t = (np.arange(horizon) + 1.0) / horizon

    def sample(self, plan: np.ndarray, history: np.ndarray, n: int,
               rng: np.random.Generator) -> np.ndarray:
        """Input sequences [n, dof, H] around plan U [dof, H] and history Hs [dof, H]."""
        H, k = self.horizon, np.arange(n)
        x = np.broadcast_to(plan, (n, self.dof, H)).copy()
        even = k % 2 == 0
        if even.any():
            period = (k[even] // 2) % (H // 2) + H // 2 + 1  # cycles H/2+1 .. H
            cols = H - period[:, None] + np.arange(H)[None, :] % period[:, None]  # [ne, H]
            repeated = history[:, cols].transpose(1, 0, 2)  # [ne, dof, H]
            x[even] = self._t * repeated + (1.0 - self._t) * plan
        std = np.where(even, self.history_std, self.warm_start_std)
        noise = rng.standard_normal((n, self.dof, H + 4)) * std[:, None, None]
        for m, c in enumerate(NOISE_FILTER):
            x += c * noise[:, :, m:m + H]
        return x


@dataclasses.dataclass
class Episode:
    """Outcome of one planned episode of the main simulation."""
    inputs: np.ndarray  # [episode_len, dof], the applied inputs
    rewards: np.ndarray  # [episode_len * interval], post-step rewards of the main simulation
    physics_steps: int
    valid: bool
    reason: str | None

    @property
    def result(self) -> float:
        return float(np.mean(self.rewards)) if len(self.rewards) else float("nan")


class MainSimulation:
    """The simulation whose rewards are reported; steps one control step at a time."""

    def __init__(self, world: World, reward_fn: RewardFn, interval: int):
        self.world, self.reward_fn, self.interval = world, reward_fn, interval
        self.data = world.initial_data()
        self.state = world.get_state(self.data)
        self.steps = 0

    def step(self, u: np.ndarray) -> tuple[np.ndarray, str | None]:
        """Apply input u for one control step; returns its rewards and a blow-up reason."""
        model, world = self.world.model, self.world
        if not np.all(np.isfinite(u)):
            return np.zeros(0), "non-finite control input (treated as a blow-up)"
        start_time = self.state[world.offsets["time"]]
        ctrl = np.broadcast_to(u, (1, self.interval, model.nu))
        warm = self.data.qacc_warmstart.copy()[None]
        states, sens = mj_rollout.rollout(model, self.data, self.state[None], ctrl,
                                          initial_warmstart=warm)
        self.steps += self.interval
        states = states[0]
        self.last_states = states  # [interval, nstate] after each physics step (for replays)
        self.state = states[-1].copy()
        post_sens = None
        if self.reward_fn.needs_sensors:
            mujoco.mj_forward(model, self.data)  # sensors of the final state
            post_sens = np.concatenate([sens[0, 1:], self.data.sensordata[None]], axis=0)[None]
        reason = blow_up_reason(world, states, self.data)
        if reason is None and stalled(world, states[None], start_time)[0]:
            reason = "simulation blow-up: MuJoCo stopped integrating after a warning"
        rewards = self.reward_fn(states[None], post_sens)[0]
        return rewards, reason


_BAD_VALUE_WARNINGS = {
    mujoco.mjtWarning.mjWARN_BADQACC: "a bad acceleration",
    mujoco.mjtWarning.mjWARN_BADQPOS: "a bad position",
    mujoco.mjtWarning.mjWARN_BADQVEL: "a bad velocity",
    mujoco.mjtWarning.mjWARN_BADCTRL: "a bad control input",
}


def stalled(world: World, states: np.ndarray, start_time: float) -> np.ndarray:
    """Rollouts whose clock stopped: ``mujoco.rollout`` stops integrating after a
    warning and repeats the last state, which would otherwise look like a robot at rest."""
    t = states[..., -1, world.offsets["time"]]
    expected = start_time + states.shape[-2] * world.model.opt.timestep
    return np.abs(t - expected) > 0.5 * world.model.opt.timestep


def blow_up_reason(world: World, states: np.ndarray, data: mujoco.MjData | None = None) -> str | None:
    if not np.all(np.isfinite(states)):
        return "simulation blow-up: non-finite state"
    if data is not None:
        for warning, what in _BAD_VALUE_WARNINGS.items():
            if data.warning[warning].number > 0:
                return f"simulation blow-up: MuJoCo reported {what}"
    root = world.root_qpos(states)
    vel = world.root_qvel(states)
    speed = np.linalg.norm(vel[..., :3], axis=-1)
    if np.any(speed > MAX_ROOT_SPEED):
        return f"simulation blow-up: root speed {float(speed.max()):.1f} m/s > {MAX_ROOT_SPEED:g}"
    if np.any(root[..., 1] > MAX_ROOT_HEIGHT):
        return f"simulation blow-up: root height {float(root[..., 1].max()):.1f} m > {MAX_ROOT_HEIGHT:g}"
    return None


class MPPI:
    """The planner: a plan U, a history of applied inputs, batched rollouts."""

    def __init__(self, world: World, reward_fn: RewardFn, config: PlannerConfig, horizon: int,
                 seed: int, runner: "mj_rollout.Rollout", threads: int):
        self.world, self.reward_fn, self.config = world, reward_fn, config
        self.horizon, self.seed, self.runner = horizon, seed, runner
        self.plan = np.zeros((world.dof, horizon))
        self.history = np.zeros((world.dof, horizon))
        self.sampler = Sampler(world.dof, horizon, config.history_std, config.warm_start_std)
        self.datas = [mujoco.MjData(world.model) for _ in range(threads)]
        self.updates = 0
        self.physics_steps = 0
        discount = config.gamma ** np.arange(horizon)
        self._discount = np.repeat(discount, config.interval)  # per physics step

    def update(self, state: np.ndarray, warmstart: np.ndarray, n: int) -> None:
        cfg, model = self.config, self.world.model
        rng = np.random.default_rng([self.seed, self.updates])
        x = self.sampler.sample(self.plan, self.history, n, rng)  # [n, dof, H]
        ctrl = np.repeat(x.transpose(0, 2, 1), cfg.interval, axis=1)  # [n, H*interval, dof]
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
        returns[stalled(self.world, states, state[self.world.offsets["time"]])] = -np.inf
        best = returns.max()
        if not np.isfinite(best):
            return  # every sample blew up: keep the current plan
        weights = np.exp(cfg.kappa * (returns - best))
        self.plan = np.tensordot(weights, x, axes=1) / weights.sum()

    def advance(self) -> np.ndarray:
        """Take the first input of the plan, shift plan and history by one control step."""
        u = self.plan[:, 0].copy()
        self.history = np.concatenate([self.history[:, 1:], u[:, None]], axis=1)
        self.plan = np.concatenate([self.plan[:, 1:], np.zeros((self.world.dof, 1))], axis=1)
        return u


def plan_episode(world: World, reward_fn: RewardFn, config: PlannerConfig, horizon: int,
                 seed: int, threads: int = 0,
                 progress: Callable[[int, int], None] | None = None) -> Episode:
    """Plan and execute one episode (spec §6.6): 1 + episode_len MPPI updates."""
    threads = default_threads(threads or config.threads)
    if world.dof == 0:  # nothing to plan: the episode is the passive simulation
        return replay_episode(world, reward_fn, np.zeros((config.episode_len, 0)), config.interval)
    main = MainSimulation(world, reward_fn, config.interval)
    rewards, inputs = [], []
    with mj_rollout.Rollout(nthread=threads) as runner:
        mppi = MPPI(world, reward_fn, config, horizon, seed, runner, threads)
        mppi.update(main.state, main.data.qacc_warmstart, config.first_samples)
        for j in range(config.episode_len):
            mppi.update(main.state, main.data.qacc_warmstart, config.samples)
            u = mppi.advance()
            r, reason = main.step(u)
            inputs.append(u)
            rewards.append(r)
            if reason is not None:
                return Episode(np.array(inputs), np.concatenate(rewards),
                               mppi.physics_steps + main.steps, False, reason)
            if progress is not None:
                progress(j + 1, config.episode_len)
    return Episode(np.array(inputs), np.concatenate(rewards), mppi.physics_steps + main.steps,
                   True, None)


def replay_episode(world: World, reward_fn: RewardFn, inputs: np.ndarray, interval: int) -> Episode:
    """Execute saved inputs without planning; deterministic, so rewards repeat exactly."""
    main = MainSimulation(world, reward_fn, interval)
    rewards = []
    for j, u in enumerate(np.asarray(inputs, dtype=float).reshape(len(inputs), world.dof)):
        r, reason = main.step(u)
        rewards.append(r)
        if reason is not None:
            return Episode(np.asarray(inputs[:j + 1]), np.concatenate(rewards), main.steps, False, reason)
    return Episode(np.asarray(inputs), np.concatenate(rewards) if rewards else np.zeros(0),
                   main.steps, True, None)
