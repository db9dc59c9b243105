"""A simulation world: terrain, the robot at its spawn pose, motors, sensors.

Kept in RoboGrammar's frame (+y up, +x forward, 240 Hz) so that reward
formulas and reference numbers carry over unchanged (spec evaluation.md §10.1).
The world knows where everything sits in MuJoCo's state vector so that the
reward code can read batches of rollout states without Python loops.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from moghs.robot.links import Robot
from moghs.robot.mjcf import RobotNames, add_robot, new_spec
from moghs.robot.presim import Presim, presimulate

from .motors import INTEGRATORS, MotorConfig, add_motor_actuators, effective_inertia, set_motor_gains
from .terrains import Terrain, add_terrain_to_spec, fill_heightfields, make_terrain

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS

# Which physics a reward was measured in. Any change to the world that can change a
# reward (contacts, motors, solver, terrain) bumps it, so that results made before
# the change are never silently mixed with results made after it.
#   1: joint motors with a fixed stiffness c = 30 (runs that record no version).
#   2: c = 1/(1 - kd) per joint, which takes Bullet's unloaded servo step exactly
#      (moghs.sim.motors); planner rewards of the README designs rose by about 15 %.
WORLD_VERSION = 2


def state_offsets(model: mujoco.MjModel, spec: int = STATE_SPEC) -> dict[str, int]:
    """Offsets of qpos and qvel inside a state vector of the given spec."""
    out, offset = {}, 0
    for bit in sorted(int(b) for b in mujoco.mjtState.__members__.values()
                      if int(b) and (int(b) & (int(b) - 1)) == 0 and int(b) <= int(mujoco.mjtState.mjSTATE_PLASTIC)):
        if spec & bit:
            name = mujoco.mjtState(bit).name.removeprefix("mjSTATE_").lower()
            out[name] = offset
            offset += mujoco.mj_stateSize(model, bit)
    out["size"] = offset
    return out


@dataclasses.dataclass
class World:
    model: mujoco.MjModel
    robot: Robot
    names: RobotNames
    terrain: Terrain
    presim: Presim
    qpos_adr: np.ndarray  # per DOF (RoboGrammar order)
    qvel_adr: np.ndarray
    m_eff: np.ndarray
    offsets: dict[str, int]
    link_sensors: bool
    root_qpos_adr: int
    root_qvel_adr: int  # sensordata holds per-link centre (3) and axis (3), link order

    @property
    def dof(self) -> int:
        return len(self.qpos_adr)

    @property
    def spawn(self) -> tuple[float, float, float]:
        return self.presim.spawn

    def initial_data(self) -> mujoco.MjData:
        data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, data)
        return data

    def get_state(self, data: mujoco.MjData) -> np.ndarray:
        state = np.empty(self.offsets["size"])
        mujoco.mj_getState(self.model, data, state, STATE_SPEC)
        return state

    def joint_positions(self, states: np.ndarray) -> np.ndarray:
        return states[..., self.offsets["qpos"] + self.qpos_adr]

    def joint_velocities(self, states: np.ndarray) -> np.ndarray:
        return states[..., self.offsets["qvel"] + self.qvel_adr]

    def root_qpos(self, states: np.ndarray) -> np.ndarray:
        """Root position (3) and quaternion (4) from states (root is joint 0)."""
        o = self.offsets["qpos"] + self.root_qpos_adr
        return states[..., o:o + 7]

    def root_qvel(self, states: np.ndarray) -> np.ndarray:
        """Root linear velocity (world frame, 3) and angular velocity (body frame, 3)."""
        o = self.offsets["qvel"] + self.root_qvel_adr
        return states[..., o:o + 6]


def build_world(robot: Robot, terrain: Terrain | str = "flat", motors: MotorConfig = MotorConfig(),
                link_sensors: bool = False, presim: Presim | None = None) -> World:
    """Compile the world for one robot.

    ``link_sensors`` adds per-link centre and axis sensors, needed by rewards
    that look at every link (jump, height); other tasks leave them out because
    every sensor costs time in each of the millions of planner steps.
    """
    if isinstance(terrain, str):
        terrain = make_terrain(terrain)
    presim = presim or presimulate(robot)
    spec = new_spec("moghs_world")
    spec.option.integrator = INTEGRATORS[motors.integrator]
    # Blow-ups must stay visible (NaN), not be silently reset to the initial state.
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
    link_friction = robot.links[0].friction
    add_terrain_to_spec(spec, terrain, link_friction=link_friction)
    names = add_robot(spec, robot, pos=presim.spawn)
    add_motor_actuators(spec, robot, names.joints, motors)
    if link_sensors:
        for i, g in enumerate(names.geoms):
            spec.add_sensor(name=f"centre{i}", type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
                            objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=g)
            spec.add_sensor(name=f"axis{i}", type=mujoco.mjtSensor.mjSENS_FRAMEZAXIS,
                            objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=g)
    model = spec.compile()
    fill_heightfields(model, terrain)
    qpos_adr = np.array([model.jnt_qposadr[model.joint(j).id] for j in names.joints], dtype=int)
    qvel_adr = np.array([model.jnt_dofadr[model.joint(j).id] for j in names.joints], dtype=int)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    m_eff = effective_inertia(model, data, qvel_adr) if len(qvel_adr) else np.zeros(0)
    set_motor_gains(model, robot, m_eff, motors)
    root = model.joint("root").id
    return World(model, robot, names, terrain, presim, qpos_adr, qvel_adr, m_eff,
                 state_offsets(model), link_sensors, int(model.jnt_qposadr[root]),
                 int(model.jnt_dofadr[root]))
