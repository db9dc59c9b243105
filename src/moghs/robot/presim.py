"""Spawn placement and the self-collision test (RoboGrammar's ``presimulate``).

The original adds the robot at the origin, takes one physics step, then puts
the robot wholly behind x = 0 and resting on y = 0 using its oriented-box
bounds. We evaluate contacts and bounds at the spawn pose itself (``mj_forward``
at t = 0) and add the step's free-fall drop g*dt^2 to the height: with the
motors holding zero targets for one step, the robot moves rigidly, so this
gives the original's numbers without simulating unactuated joints sagging
(spec evaluation.md §2.2 allows the t = 0 check).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from .kinematics import SPAWN_QUAT, link_frames, world_aabb
from .links import Robot
from .mjcf import GRAVITY, TIMESTEP, compile_robot

ONE_STEP_DROP = -GRAVITY[1] * TIMESTEP * TIMESTEP


@dataclasses.dataclass(frozen=True)
class Presim:
    spawn: tuple[float, float, float]
    self_collision: bool
    colliding_links: tuple[tuple[int, int], ...]  # link pairs in contact, if any
    aabb_lower: tuple[float, float, float]  # with the root at the origin
    aabb_upper: tuple[float, float, float]


def self_collisions(robot: Robot) -> list[tuple[int, int]]:
    """Link pairs that penetrate at the spawn pose, under RoboGrammar's contact filter."""
    model, names = compile_robot(robot, quat=SPAWN_QUAT)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    link_of_geom = {model.geom(n).id: i for i, n in enumerate(names.geoms)}
    pairs = set()
    for c in data.contact[:data.ncon]:
        if c.dist < 0:
            a, b = link_of_geom.get(int(c.geom1)), link_of_geom.get(int(c.geom2))
            if a is not None and b is not None:
                pairs.add((min(a, b), max(a, b)))
    return sorted(pairs)


def presimulate(robot: Robot) -> Presim:
    centres, rots = link_frames(robot, root_quat=SPAWN_QUAT)
    lower, upper = world_aabb(robot, centres, rots)
    spawn = (float(-upper[0]), float(-lower[1] + ONE_STEP_DROP), 0.0)
    pairs = self_collisions(robot)
    return Presim(spawn, bool(pairs), tuple(pairs), tuple(map(float, lower)), tuple(map(float, upper)))


def spawn_link_centres(robot: Robot) -> np.ndarray:
    """Link centres at the spawn orientation with the root at the origin."""
    return link_frames(robot, root_quat=SPAWN_QUAT)[0]
