"""Robot layer: the link tree of a design, its kinematics, and its MuJoCo model.

Typical use::

    from moghs.grammar import load_grammar
    from moghs.robot import build_normalized_robot, presimulate, export_mjcf
    robot = build_normalized_robot(load_grammar().derive(rules))
    pre = presimulate(robot)          # spawn position, self-collision
    export_mjcf(robot, "robot.xml", spawn=pre.spawn)
"""

from .kinematics import SPAWN_QUAT, link_frames, world_aabb
from .links import (Link, Robot, RobotBuildError, build_normalized_robot, build_robot,
                    normalize_body_mass)
from .mjcf import RobotNames, add_robot, compile_robot, export_mjcf, export_spec, new_spec
from .presim import Presim, presimulate

__all__ = ["SPAWN_QUAT", "link_frames", "world_aabb", "Link", "Robot", "RobotBuildError",
           "build_normalized_robot", "build_robot", "normalize_body_mass", "RobotNames",
           "add_robot", "compile_robot", "export_mjcf", "export_spec", "new_spec", "Presim",
           "presimulate"]
