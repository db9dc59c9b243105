"""Joint motors: RoboGrammar's Bullet servo approximated by inertia-scaled PD.

Bullet's motor is a velocity constraint, solved with the contacts, that asks
for ``kp*(q* - q)/dt + qdot + kd*(qdot* - qdot)`` with its impulse capped at
``torque*dt`` (spec evaluation.md §4.1). MuJoCo has no capped velocity-target
constraint, so we use "option A" of §10.2: a PD actuator whose gains are
scaled by the joint's effective inertia M_eff = 1/[M^-1]_ii (with the floating
base's DOFs) and by a stiffness factor c. For every c the unloaded tracking
rate is kp/(kd*dt) = 4.8/s, as in Bullet; the sag under static load shrinks
as 1/c; ``implicitfast`` integrates the damping implicitly so c = 30 stays
stable. The torque cap is MuJoCo's force range, which is all that the
low-power task changes.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from moghs.grammar.types import JointControlMode
from moghs.robot.links import Robot

VELOCITY_INPUT_SCALE = 5.0  # RoboGrammar: qdot* = 5 * input for velocity-mode joints

INTEGRATORS = {
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}


@dataclasses.dataclass(frozen=True)
class MotorConfig:
    """How joint motors are modelled.

    ``stiffness`` is c of spec §10.2 (30 by default: 0.012 rad of sag for a
    standing robot, where Bullet has none). ``stiffness=1`` with
    ``integrator="euler"`` reproduces Bullet's unloaded single-joint response
    exactly, but robots then sag under their own weight.
    """
    stiffness: float = 30.0
    integrator: str = "implicitfast"
    torque_scale: float = 1.0  # multiplies every joint's torque cap (low power: 0.2)

    def __post_init__(self):
        if not self.stiffness > 0:
            raise ValueError(f"motor stiffness must be positive, got {self.stiffness}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"unknown integrator '{self.integrator}'; "
                             f"known: {', '.join(INTEGRATORS)}")
        if not self.torque_scale > 0:
            raise ValueError(f"torque_scale must be positive, got {self.torque_scale}")


def add_motor_actuators(spec: mujoco.MjSpec, robot: Robot, joint_names, config: MotorConfig) -> list[str]:
    """One actuator per hinge in DOF order, so that ``ctrl`` is the input vector.

    Gains are placeholders until :func:`set_motor_gains` knows M_eff, which
    needs a compiled model.
    """
    names = []
    for link_index, jname in zip(robot.hinge_links, joint_names):
        link = robot.links[link_index]
        cap = link.joint_torque * config.torque_scale
        act = spec.add_actuator(name=f"motor{link_index}", target=jname,
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        act.gainprm[0] = 1.0
        act.biasprm[:3] = [0.0, -1.0, -1.0]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-cap, cap]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE  # inputs are unbounded radians
        names.append(act.name)
    return names


def effective_inertia(model: mujoco.MjModel, data: mujoco.MjData, dof_adr: np.ndarray) -> np.ndarray:
    """M_eff,i = 1/[M^-1]_ii at the current configuration, free-base DOFs included."""
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    inv_diag = np.diag(np.linalg.inv(full))
    return 1.0 / inv_diag[dof_adr]


def set_motor_gains(model: mujoco.MjModel, robot: Robot, m_eff: np.ndarray, config: MotorConfig) -> None:
    dt = model.opt.timestep
    c = config.stiffness
    for i, link_index in enumerate(robot.hinge_links):
        link = robot.links[link_index]
        kp, kd = link.joint_kp, link.joint_kd
        if link.control_mode == JointControlMode.VELOCITY:
            # q* = q + qdot*·dt makes the servo a pure velocity servo:
            # tau = (M_eff/dt)·((kp + kd)·qdot* - kd·qdot), qdot* = 5·input
            gain = c * m_eff[i] * (kp + kd) / dt * VELOCITY_INPUT_SCALE
            model.actuator_gainprm[i, 0] = gain
            model.actuator_biasprm[i, :3] = [0.0, 0.0, -c * m_eff[i] * kd / dt]
        else:
            stiff = c * m_eff[i] * kp / dt ** 2
            model.actuator_gainprm[i, 0] = stiff
            model.actuator_biasprm[i, :3] = [0.0, -stiff, -c * m_eff[i] * kd / dt]
