"""The robot as a MuJoCo model, built with MuJoCo's own MjSpec API.

Choices (spec evaluation.md §10.1), and why:
- The model stays in RoboGrammar's frame (+y up) so every reward formula and
  reference number carries over unchanged. Only the standalone export wraps
  it in a frame turned +90 degrees about x, so that MuJoCo's stock viewer
  (which assumes +z up) shows the robot upright.
- Mass and inertia are explicit: MuJoCo's geom density is volumetric and its
  capsule inertia exact, while RoboGrammar's density is per unit length and
  Bullet approximates a capsule by its bounding box.
- Non-root bodies have their origin at the joint pivot; the root's origin is
  its centre, which is also its centre of mass, so root velocities are COM
  velocities.
- The self-collision filter of RoboGrammar (evaluation.md §3.4): links joined
  by fixed joints form one MuJoCo weld body group and never collide; a hinge
  child never collides with its direct parent (explicit excludes); MuJoCo's
  own parent filter is disabled because it would also hide limb-versus-body
  contacts that the original allows.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np

from moghs.grammar.types import JointType, LinkShape

from .kinematics import SPAWN_QUAT, conj
from .links import Link, Robot, RobotBuildError

TIMESTEP = 1.0 / 240.0  # RoboGrammar's physics step
GRAVITY = (0.0, -9.81, 0.0)  # +y is up
_Z_TO_X = (math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0)  # MuJoCo capsules lie along local z
_Y_UP_TO_Z_UP = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class RobotNames:
    """Names of the robot's elements in a compiled model, in RoboGrammar order."""
    bodies: tuple[str, ...]  # one per link, link order
    geoms: tuple[str, ...]  # one per link, link order
    joints: tuple[str, ...]  # one per hinge, DOF order
    root: str


def link_inertia(link: Link) -> tuple[float, float, float]:
    """Bullet's principal inertia of a link about its centre (evaluation.md §2.1)."""
    m, L, r = link.mass, link.length, link.radius
    if link.shape == LinkShape.CYLINDER:
        return (m * r * r / 2.0, m * (3 * r * r + L * L) / 12.0, m * (3 * r * r + L * L) / 12.0)
    side = m * ((L + 2 * r) ** 2 + 4 * r * r) / 12.0
    return (m * 8 * r * r / 12.0, side, side)


def _check_buildable(robot: Robot) -> None:
    for link in robot.links:
        where = f"link {link.index} (graph node {link.node})"
        if link.shape == LinkShape.NONE:
            raise RobotBuildError(f"{where} has no shape: the design is not complete")
        if link.parent >= 0 and link.joint_type not in (JointType.HINGE, JointType.FIXED):
            raise RobotBuildError(f"{where} has joint type {link.joint_type.name}: only hinge "
                                  "and fixed joints connect links (is the design complete?)")
        if not (link.length > 0 and link.radius > 0 and link.mass > 0):
            raise RobotBuildError(f"{where}: length, radius and mass must be positive "
                                  f"(length {link.length}, radius {link.radius}, mass {link.mass})")


def _normalized(q) -> list[float]:
    n = math.sqrt(sum(c * c for c in q))
    return [c / n for c in q] if n > 0 else [1.0, 0.0, 0.0, 0.0]


def add_robot(spec: mujoco.MjSpec, robot: Robot, pos=(0.0, 0.0, 0.0), quat=SPAWN_QUAT,
              prefix: str = "", parent=None) -> RobotNames:
    """Add the robot's bodies, joints, geoms and collision excludes to ``spec``.

    ``parent`` is the worldbody (default) or a frame in it. Actuators are the
    simulation layer's business and are not added here.
    """
    _check_buildable(robot)
    parent = spec.worldbody if parent is None else parent
    bodies, geoms, joints = [], [], []
    body_objs = []
    for link in robot.links:
        name = f"{prefix}link{link.index}"
        if link.parent < 0:
            body = parent.add_body(name=name, pos=list(pos), quat=_normalized(quat))
            body.add_freejoint(name=f"{prefix}root")
            centre = [0.0, 0.0, 0.0]
        else:
            p = robot.links[link.parent]
            along = (link.joint_pos - 0.5) * p.length if p.parent < 0 else link.joint_pos * p.length
            body = body_objs[link.parent].add_body(name=name, pos=[along, 0.0, 0.0],
                                                    quat=_normalized(conj(link.joint_rot)))
            centre = [link.length / 2.0, 0.0, 0.0]
            if link.joint_type == JointType.HINGE:
                jname = f"{prefix}joint{link.index}"
                body.add_joint(name=jname, type=mujoco.mjtJoint.mjJNT_HINGE,
                               axis=list(link.joint_axis), pos=[0.0, 0.0, 0.0],
                               limited=mujoco.mjtLimited.mjLIMITED_FALSE, damping=0.0, armature=0.0)
                joints.append(jname)
                spec.add_exclude(bodyname1=bodies[link.parent], bodyname2=name)
        body.explicitinertial = True
        body.mass = link.mass
        body.ipos = centre
        body.iquat = [1.0, 0.0, 0.0, 0.0]
        body.inertia = list(link_inertia(link))
        gtype = (mujoco.mjtGeom.mjGEOM_CYLINDER if link.shape == LinkShape.CYLINDER
                 else mujoco.mjtGeom.mjGEOM_CAPSULE)
        gname = f"{prefix}geom{link.index}"
        body.add_geom(name=gname, type=gtype, size=[link.radius, link.length / 2.0, 0.0],
                      pos=centre, quat=list(_Z_TO_X), condim=3,
                      friction=[link.friction * link.friction, 0.0, 0.0],
                      rgba=[*link.color, 1.0], mass=link.mass)
        bodies.append(name)
        geoms.append(gname)
        body_objs.append(body)
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
    return RobotNames(tuple(bodies), tuple(geoms), tuple(joints), bodies[0])


def new_spec(name: str = "robot") -> mujoco.MjSpec:
    """An empty model with RoboGrammar's world options (+y up, 240 Hz)."""
    spec = mujoco.MjSpec()
    spec.modelname = name
    spec.compiler.degree = False
    spec.option.timestep = TIMESTEP
    spec.option.gravity = list(GRAVITY)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    return spec


def export_spec(robot: Robot, spawn=(0.0, 0.0, 0.0), z_up: bool = True,
                floor: bool = True) -> mujoco.MjSpec:
    """A standalone model for viewing: the robot at its spawn pose on a floor.

    With ``z_up`` the RoboGrammar world is placed in a frame that turns +y up
    into +z up (gravity follows), so that stock MuJoCo tools show it upright.
    """
    spec = new_spec("moghs_robot")
    parent = spec.worldbody
    if z_up:
        spec.option.gravity = [0.0, 0.0, -9.81]
        parent = spec.worldbody.add_frame(name="roboGrammar_frame", quat=list(_Y_UP_TO_Z_UP))
    if floor:
        # plane geoms face local +z; in the y-up world turn +z to +y
        fquat = [1.0, 0.0, 0.0, 0.0] if z_up else list(conj(_Y_UP_TO_Z_UP))
        spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE,
                                size=[5.0, 5.0, 0.1], quat=fquat, rgba=[0.8, 0.8, 0.8, 1.0],
                                friction=[0.45, 0.0, 0.0], priority=1, condim=3)
    light_dir = [0.0, 0.0, -1.0] if z_up else [0.0, -1.0, 0.0]
    light_pos = [0.0, 0.0, 3.0] if z_up else [0.0, 3.0, 0.0]
    spec.worldbody.add_light(name="sun", pos=light_pos, dir=light_dir)
    add_robot(spec, robot, pos=spawn, parent=parent)
    return spec


def export_mjcf(robot: Robot, path: str | Path, spawn=(0.0, 0.0, 0.0), z_up: bool = True) -> Path:
    """Write the robot as an MJCF file that loads in MuJoCo and its viewer."""
    spec = export_spec(robot, spawn, z_up)
    spec.compile()
    path = Path(path)
    path.write_text(spec.to_xml())
    return path


def compile_robot(robot: Robot, pos=(0.0, 0.0, 0.0), quat=SPAWN_QUAT) -> tuple[mujoco.MjModel, RobotNames]:
    """A model of the robot alone (no floor), in RoboGrammar's frame."""
    spec = new_spec()
    names = add_robot(spec, robot, pos=pos, quat=quat)
    return spec.compile(), names


def geom_world_frames(model: mujoco.MjModel, data: mujoco.MjData,
                      names: RobotNames) -> tuple[np.ndarray, np.ndarray]:
    """Link centres and link rotations (link +x along the long axis) from MuJoCo."""
    ids = [model.geom(n).id for n in names.geoms]
    centres = data.geom_xpos[ids].copy()
    # geom frames have the capsule along local z; link frames along local x
    back = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # R_y(+90) transposed
    rots = np.array([data.geom_xmat[i].reshape(3, 3) @ back for i in ids])
    return centres, rots
