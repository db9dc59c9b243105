"""Joint motors: RoboGrammar's Bullet servo approximated by inertia-scaled PD.

Bullet's motor is a velocity constraint, solved with the contacts, that asks
for ``kp*(q* - q)/dt + qdot + kd*(qdot* - qdot)`` with its impulse capped at
``torque*dt`` (spec evaluation.md §4.1). MuJoCo has no capped velocity-target
constraint, so we use "option A" of §10.2: a PD actuator whose gains are
scaled by the joint's effective inertia M_eff = 1/[M^-1]_ii (with the floating
base's DOFs) and by a stiffness factor c. The torque cap is MuJoCo's force
range, which is all that the low-power task changes.

Which c. ``implicitfast`` integrates the damping implicitly, so one unloaded
step of a joint is

    qdot+ = qdot / (1 + c*kd) + c / (1 + c*kd) * kp/dt * (q* - q)

and with c = 1/(1 - kd) (2 for the grammar's kd = 0.5) that is *exactly*
Bullet's step ``qdot+ = (1 - kd)*qdot + kp/dt*(q* - q)`` (§4.1, consequence 1),
for position and velocity joints alike. That is the default (world version 2).
Any c gives Bullet's steady tracking rate kp/(kd*dt) = 4.8/s, but a larger one
responds faster than Bullet in the first steps (c = 30: qdot+ = 0.06*qdot +
4.5*(q* - q)); what it buys is less sag under a static load, which shrinks as
1/c (Bullet's constraint has none). Measured with the `paper` planner on the
README Flat design, seeds 0-2 (the original scores 5.71 / 5.89 / 5.75):
c = 30 scores 4.96 / 5.22 / 4.79, c = 2 about the original's. The planner's
rewards follow the transient, not the static sag, so the transient is matched.
``stiffness=30`` keeps the previous world's motors (spec §10.2's default).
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

    ``stiffness`` is c of spec §10.2. None (the default) picks c = 1/(1 - kd)
    per joint, which with ``implicitfast`` reproduces Bullet's unloaded discrete
    servo step exactly (see the module docstring); a number fixes c for every
    joint (30 was the default of world version 1: 0.012 rad of sag for a
    standing quadruped). ``stiffness=1`` with ``integrator="euler"`` also
    reproduces Bullet's unloaded step, explicitly.
    """
    stiffness: float | None = None
    integrator: str = "implicitfast"
    torque_scale: float = 1.0  # multiplies every joint's torque cap (low power: 0.2)

    def __post_init__(self):
        if self.stiffness is not None and not self.stiffness > 0:
            raise ValueError(f"motor stiffness must be positive (or None: matched to Bullet's "
                             f"servo), got {self.stiffness}")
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


def bullet_matched_stiffness(kd: float, integrator: str = "implicitfast") -> float:
    """c for which the PD takes Bullet's unloaded servo step exactly: 1/(1 - kd) when the
    damping is integrated implicitly, 1 with explicit Euler."""
    if integrator == "euler":
        return 1.0
    if integrator == "rk4":
        raise ValueError("no motor stiffness reproduces Bullet's servo step with rk4; "
                         "set MotorConfig(stiffness=...) or use implicitfast")
    if not 0.0 <= kd < 1.0:
        raise ValueError(f"joint kd {kd} has no Bullet-matched motor stiffness (needs 0 <= kd < 1; "
                         "Bullet's servo keeps (1 - kd) of the joint velocity per step); "
                         "set MotorConfig(stiffness=...) instead")
    return 1.0 / (1.0 - kd)


def set_motor_gains(model: mujoco.MjModel, robot: Robot, m_eff: np.ndarray, config: MotorConfig) -> None:
    dt = model.opt.timestep
    for i, link_index in enumerate(robot.hinge_links):
        link = robot.links[link_index]
        kp, kd = link.joint_kp, link.joint_kd
        c = (bullet_matched_stiffness(kd, config.integrator) if config.stiffness is None
             else config.stiffness)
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
