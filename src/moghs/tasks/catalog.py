"""The task catalogue: RoboGrammar's terrains and the seven MOGHS objectives.

Formulas and constants follow spec evaluation.md §5, §7 and §8. Where the
MOGHS paper gives only words (jump, spin, design complexity, height) the
constants are the spec's proposals, kept in each task's config so they can
be calibrated without touching code.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from moghs.control.mppi import replay_episode
from moghs.sim.motors import MotorConfig
from moghs.sim.world import build_world

from .base import MPCTask, Task, make_reward, register_task
from .rewards import LinkExtent, dot_product_reward, root_axes, spin_rate

Vec3 = tuple[float, float, float]
FLAT_WEIGHTS = dict(dir_weight=(-2.0, 0.0, 0.0), up_weight=(0.0, 2.0, 0.0), vel_weight=(2.0, 0.0, 0.0))
NEW_WEIGHTS = dict(dir_weight=(-1.0, 0.0, 0.0), up_weight=(0.0, 1.0, 0.0), vel_weight=(8.0, 0.0, 0.0))


@dataclasses.dataclass(frozen=True)
class ForwardConfig:
    """RoboGrammar's ForwardSpeedTask: r = w_dir·x_axis + w_up·y_axis + w_vel·v."""
    terrain: str = "flat"
    horizon: int = 16
    dir_weight: Vec3 = (-2.0, 0.0, 0.0)
    up_weight: Vec3 = (0.0, 2.0, 0.0)
    vel_weight: Vec3 = (2.0, 0.0, 0.0)
    result_bound: float | None = 10.0
    torque_scale: float = 1.0


class ForwardTask(MPCTask):
    defaults: dict = {}

    @classmethod
    def default_config(cls):
        return ForwardConfig(**cls.defaults)

    def reward_fn(self, world):
        c = self.config
        return make_reward(lambda s, _: dot_product_reward(world, s, c.dir_weight, c.up_weight,
                                                           c.vel_weight))


def _forward(name: str, description: str, **defaults):
    cls = type(f"Forward_{name}", (ForwardTask,), {"defaults": defaults})
    return register_task(name, "mpc", description)(cls)


_forward("flat", "run forward fast on flat ground (RoboGrammar FlatTerrainTask)")
_forward("lowpower", "flat terrain with every motor's torque cap at 20%", torque_scale=0.2)
_forward("wall", "flat-terrain reward in a corridor of staggered walls (horizon 32)",
         terrain="wall", horizon=32)
_forward("ridged", "run over ridges of rising height", terrain="ridged")
_forward("gap", "run over gaps of growing width", terrain="gap")
_forward("stepped", "run up random steps", terrain="stepped")
_forward("frozen", "run forward on a slippery floor (friction 0.05)", terrain="frozen")
_forward("hill", "run over a random heightfield", terrain="hill")
_forward("new_ridged", "lower, closer ridges; speed-weighted reward", terrain="new_ridged", **NEW_WEIGHTS)
_forward("new_ridged2", "ridges of 6, 12 then 18 cm; speed-weighted reward", terrain="new_ridged2",
         **NEW_WEIGHTS)
_forward("new_gap", "narrow gaps close together", terrain="new_gap",
         dir_weight=(-1.0, 0.0, 0.0), up_weight=(0.0, 1.0, 0.0), vel_weight=(3.0, 0.0, 0.0))
_forward("new_stepped1", "regular steps of 7 cm", terrain="new_stepped1")
_forward("new_stepped2", "regular steps of 5 cm", terrain="new_stepped2")
_forward("new_stepped3", "random steps up to 10 cm", terrain="new_stepped3")
_forward("new_stepped4", "regular steps of 10 cm; speed-weighted reward", terrain="new_stepped4",
         **NEW_WEIGHTS)
_forward("new_wall", "slalom between walls that close half the corridor (horizon 32)",
         terrain="new_wall", horizon=32, **NEW_WEIGHTS)


@dataclasses.dataclass(frozen=True)
class JumpConfig:
    """r = w_dir·x_axis + w_up·y_axis + height_weight·max(lowest point, 0)."""
    terrain: str = "flat"
    horizon: int = 16
    dir_weight: Vec3 = (-2.0, 0.0, 0.0)
    up_weight: Vec3 = (0.0, 2.0, 0.0)
    height_weight: float = 20.0
    result_bound: float | None = 10.0


@register_task("jump", "mpc", "jump: lift the lowest point of the robot off the floor, stay upright")
class JumpTask(MPCTask):
    @classmethod
    def default_config(cls):
        return JumpConfig()

    def needs_sensors(self):
        return True

    def reward_fn(self, world):
        c, extent = self.config, LinkExtent(world)

        def fn(states, sensors):
            d, u, _ = root_axes(world, states)
            clearance = np.maximum(extent.lowest(sensors), 0.0)
            return d @ np.asarray(c.dir_weight) + u @ np.asarray(c.up_weight) + c.height_weight * clearance
        return make_reward(fn, needs_sensors=True)


@dataclasses.dataclass(frozen=True)
class SpinConfig:
    """r = spin_weight·ω_y (world vertical axis); no upright term."""
    terrain: str = "flat"
    horizon: int = 16
    spin_weight: float = 2.0
    result_bound: float | None = 20.0


@register_task("spin", "mpc", "spin in place: angular velocity about the vertical axis")
class SpinTask(MPCTask):
    @classmethod
    def default_config(cls):
        return SpinConfig()

    def reward_fn(self, world):
        c = self.config
        return make_reward(lambda s, _: c.spin_weight * spin_rate(world, s))


@dataclasses.dataclass(frozen=True)
class DesignConfig:
    """r = scale / number of links (a single link scores ``scale``)."""
    scale: float = 10.0


@register_task("design", "design", "design simplicity: 10 / number of links (no simulation)")
class DesignTask(Task):
    @classmethod
    def default_config(cls):
        return DesignConfig()

    def value(self, robot) -> float:
        return self.config.scale / len(robot.links)

    def evaluate(self, robot, presim, seed, planner, threads=0, inputs=None, progress=None):
        start = time.perf_counter()
        return self._finish(self.value(robot), True, None, start, 0)


@dataclasses.dataclass(frozen=True)
class HeightConfig:
    """Passive episode on flat ground, all joint targets 0:
    r = w_dir·x_axis + w_up·y_axis + height_weight·(highest point)."""
    terrain: str = "flat"
    steps: int = 2048
    dir_weight: Vec3 = (-2.0, 0.0, 0.0)
    up_weight: Vec3 = (0.0, 2.0, 0.0)
    height_weight: float = 20.0
    result_bound: float | None = None


@register_task("height", "passive", "robot height: the top of the robot in a passive episode, upright")
class HeightTask(Task):
    @classmethod
    def default_config(cls):
        return HeightConfig()

    def evaluate(self, robot, presim, seed, planner, threads=0, inputs=None, progress=None):
        start = time.perf_counter()
        c = self.config
        world = build_world(robot, c.terrain, MotorConfig(), link_sensors=True, presim=presim)
        extent = LinkExtent(world)

        def fn(states, sensors):
            d, u, _ = root_axes(world, states)
            return (d @ np.asarray(c.dir_weight) + u @ np.asarray(c.up_weight)
                    + c.height_weight * extent.highest(sensors))
        interval = planner.interval
        n_chunks = max(1, c.steps // interval)
        ep = replay_episode(world, make_reward(fn, True), np.zeros((n_chunks, world.dof)), interval)
        return self._finish(ep.result if ep.valid else None, ep.valid, ep.reason, start,
                            ep.physics_steps)
