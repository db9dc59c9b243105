"""Tasks: what a design is scored on, and the registry that names them.

A task turns a robot into one scalar reward. Three kinds exist: ``mpc``
(plan the motion with MPPI, score the executed episode), ``passive``
(simulate without planning) and ``design`` (a formula of the morphology,
no simulation). To add one, subclass :class:`Task`, give it a config
dataclass, and decorate it with :func:`register_task`::

    @register_task("crawl", kind="mpc", description="move forward, stay low")
    class Crawl(MPCTask):
        config: CrawlConfig = CrawlConfig()
        def reward_fn(self, world): ...
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable, ClassVar

import numpy as np

from moghs.errors import MoghsError
from moghs.config import with_overrides
from moghs.control.config import PlannerConfig
from moghs.control.mppi import Episode, RewardFn, plan_episode, replay_episode
from moghs.robot.links import Robot
from moghs.robot.presim import Presim
from moghs.sim.motors import MotorConfig
from moghs.sim.mujoco_log import mujoco_warnings_logged
from moghs.sim.world import World, build_world

KINDS = ("mpc", "passive", "design")


class UnknownTaskError(MoghsError, KeyError, ValueError):
    def __init__(self, name: str):
        self.name = name
        super().__init__(name)

    def __str__(self):
        return f"unknown task '{self.name}'; known tasks: {', '.join(sorted(TASKS))}"


@dataclasses.dataclass
class TaskResult:
    task: str
    reward: float | None  # None when the design is invalid for this task
    valid: bool
    reason: str | None
    seconds: float
    physics_steps: int
    inputs: np.ndarray | None = None  # [episode_len, dof] for mpc tasks

    def as_dict(self) -> dict:
        return {"task": self.task, "reward": self.reward, "valid": self.valid,
                "reason": self.reason, "seconds": round(self.seconds, 3),
                "physics_steps": self.physics_steps}


class Task:
    name: ClassVar[str] = ""
    kind: ClassVar[str] = ""
    description: ClassVar[str] = ""

    def __init__(self, config=None, **overrides):
        base = config if config is not None else type(self).default_config()
        self.config = with_overrides(base, overrides)

    @classmethod
    def default_config(cls):
        raise NotImplementedError

    def evaluate(self, robot: Robot, presim: Presim, seed: int, planner: PlannerConfig,
                 threads: int = 0, inputs: np.ndarray | None = None,
                 progress: Callable[[int, int], None] | None = None) -> TaskResult:
        raise NotImplementedError

    def _finish(self, value: float | None, valid: bool, reason: str | None, start: float,
                steps: int, inputs=None) -> TaskResult:
        bound = getattr(self.config, "result_bound", None)
        if valid and value is not None and bound is not None and value > bound:
            valid, reason = False, f"result {value:.3f} above the bound {bound:g} (simulation blow-up)"
        return TaskResult(self.name, value if valid else None, valid, reason,
                          time.perf_counter() - start, steps, inputs)


class MPCTask(Task):
    """A task whose reward is the mean per-step reward of an MPPI-planned episode."""
    kind = "mpc"

    def reward_fn(self, world: World) -> RewardFn:
        raise NotImplementedError

    def motors(self) -> MotorConfig:
        return MotorConfig(torque_scale=getattr(self.config, "torque_scale", 1.0))

    def needs_sensors(self) -> bool:
        return False

    def build_world(self, robot: Robot, presim: Presim) -> World:
        return build_world(robot, self.config.terrain, self.motors(),
                           link_sensors=self.needs_sensors(), presim=presim)

    def evaluate(self, robot, presim, seed, planner, threads=0, inputs=None, progress=None):
        start = time.perf_counter()
        planner = planner.for_task(self.name)
        world = self.build_world(robot, presim)
        fn = self.reward_fn(world)
        # the planner's unstable samples make MuJoCo warn; to the log, not the terminal
        with mujoco_warnings_logged():
            if inputs is not None:
                ep: Episode = replay_episode(world, fn, inputs, planner.interval)
            else:
                horizon = planner.horizon_for(self.config.horizon)
                ep = plan_episode(world, fn, planner, horizon, seed, threads, progress)
        return self._finish(ep.result if ep.valid else None, ep.valid, ep.reason, start,
                            ep.physics_steps, ep.inputs)


class _Reward:
    """A picklable reward callable with the sensor flag the planner reads."""

    def __init__(self, fn, needs_sensors: bool):
        self.fn, self.needs_sensors = fn, needs_sensors

    def __call__(self, states, sensors):
        return self.fn(states, sensors)


def make_reward(fn, needs_sensors: bool = False) -> RewardFn:
    return _Reward(fn, needs_sensors)


TASKS: dict[str, type[Task]] = {}


def register_task(name: str, kind: str, description: str):
    """Class decorator: make a task available by name everywhere (CLI, search)."""
    if kind not in KINDS:
        raise ValueError(f"task kind must be one of {KINDS}, got {kind!r}")

    def deco(cls):
        if name in TASKS:
            raise ValueError(f"task '{name}' is already registered")
        cls.name, cls.kind, cls.description = name, kind, description
        TASKS[name] = cls
        return cls
    return deco


def get_task(name: str, **overrides) -> Task:
    try:
        cls = TASKS[name]
    except KeyError:
        raise UnknownTaskError(name) from None
    return cls(**overrides)


def check_planner_tasks(planner: PlannerConfig) -> None:
    """The tasks a planner config gives its own settings must be planner tasks: a name
    that is misspelt, or a task that never plans, would be a setting accepted and ignored."""
    from moghs.config import ConfigError
    for name, _ in planner.task_warm_start_std:
        if name not in TASKS:
            raise ConfigError(f"field 'task_warm_start_std' names task '{name}', which does not "
                              f"exist; planner tasks: {', '.join(_planner_tasks())}")
        if TASKS[name].kind != "mpc":
            raise ConfigError(f"field 'task_warm_start_std' names task '{name}', which does not "
                              f"plan ({TASKS[name].kind}); planner tasks: "
                              f"{', '.join(_planner_tasks())}")


def _planner_tasks() -> list[str]:
    return sorted(n for n, c in TASKS.items() if c.kind == "mpc")


def list_tasks() -> list[tuple[str, str, str]]:
    return [(n, c.kind, c.description) for n, c in sorted(TASKS.items())]


def parse_task_list(text: str, known: bool = True) -> tuple[str, ...]:
    """``"flat, design"`` -> ``("flat", "design")``: the one parser of task lists (search,
    compare, evaluate). ``known=False`` accepts any names (the mock evaluator scores any)."""
    from moghs.config import ConfigError
    tasks = tuple(t.strip() for t in str(text).split(",") if t.strip())
    if not tasks:
        raise ConfigError(f"expected task names separated by commas, got {text!r}")
    for t in tasks:
        if known and t not in TASKS:
            raise UnknownTaskError(t)
    twice = sorted({t for t in tasks if tasks.count(t) > 1})
    if twice:
        raise ConfigError(f"a task is named twice: {', '.join(twice)}")
    return tasks
