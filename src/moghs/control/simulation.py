"""The main simulation, whose rewards are reported, and the checks every planner shares.

Kept apart from the planners so that each planner (``moghs.control.planner``) and the
replay of saved inputs use one and the same simulation of an episode: a replay repeats
a planned episode's rewards exactly because both step through :class:`MainSimulation`.
Rewards come from post-step kinematics (spec evaluation.md §10.4 item 1): state-based
rewards read the recorded states directly; rewards that need per-link geometry use
sensors, which MuJoCo computes before integrating, so the final sensors of a control
step come from one extra ``mj_forward``.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Protocol

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from moghs.sim.world import World

MAX_ROOT_SPEED = 20.0  # m/s; beyond this a trajectory is a simulation blow-up (§10.4 item 9)
MAX_ROOT_HEIGHT = 5.0  # m


class RewardFn(Protocol):
    """Per-physics-step rewards of a batch: states [B, T, nstate] (post-step) and
    link sensors [B, T, nsensor] (post-step, or None) -> rewards [B, T]."""
    needs_sensors: bool

    def __call__(self, states: np.ndarray, sensors: np.ndarray | None) -> np.ndarray: ...


def default_threads(threads: int = 0) -> int:
    return threads if threads > 0 else (os.cpu_count() or 1)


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


def stalled(world: World, states: np.ndarray, start_time: float,
            timestep: float | None = None) -> np.ndarray:
    """Rollouts whose clock stopped: ``mujoco.rollout`` stops integrating after a
    warning and repeats the last state, which would otherwise look like a robot at rest.
    ``timestep``: the rollouts' own (a planner's coarser model), default the world's."""
    dt = world.model.opt.timestep if timestep is None else timestep
    t = states[..., -1, world.offsets["time"]]
    expected = start_time + states.shape[-2] * dt
    return np.abs(t - expected) > 0.5 * dt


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
