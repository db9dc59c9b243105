"""Joint motors: the four required unit tests of spec evaluation.md §10.2 (and §12 item 8).

1. Step response of a single free-hanging joint: steady tracking rate kp/(kd·dt) = 4.8 s⁻¹
   (± 10 %).
2. Saturation: with a far target the motor delivers exactly τ_max and the joint accelerates
   at τ_max / I_eff.
3. A standing four-legged robot holding zero targets sags < 0.02 rad at c = 30.
4. Low power (torque_scale 0.2) changes ``actuator_forcerange`` (to ±0.2 N·m) and nothing
   else in the compiled model.

How "free-hanging" is arranged (tests 1 and 2): a hand-built two-link robot, root capsule +
one hinge child, in a world whose gravity is set to 0 and whose contacts are disabled after
compilation (the motor gains were already fixed at build time, so neither change touches the
motor). Nothing then loads the joint. Two versions of the base:

- ``heavy``: the root's density (mass per unit length) is 10⁶, so the root is a practically
  immovable base and the joint's effective inertia is the child's inertia about the pivot,
  I = I_zz + m(L/2)², computed by hand from Bullet's inertia formula (§2.1);
- ``floating``: a light root, free to counter-rotate. Here the effective inertia is
  1/[M⁻¹]_ii with the floating base included, exactly the M_eff that §4.1/§10.1 scale the
  gains with; the test computes it independently with ``mj_fullM``.

The hinge axis is the child's local z (the grammar's default), perpendicular to the link.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from moghs.grammar import load_grammar
from moghs.grammar.examples import README_DESIGNS
from moghs.grammar.types import Edge, EdgeAttrs, Graph, JointType, LinkShape, Node, NodeAttrs
from moghs.robot import build_normalized_robot, build_robot, presimulate
from moghs.sim.motors import MotorConfig, bullet_matched_stiffness
from moghs.sim.world import build_world
from moghs.tasks import get_task

DT = 1.0 / 240.0
KP, KD = 0.01, 0.5  # RoboGrammar's defaults (§4.1)
TRACKING_RATE = KP / (KD * DT)  # 4.8 1/s
HEAVY_DENSITY = 1e6

# A simple apr30 quadruped: two body segments (fixed body joint), each with a mirrored pair
# of legs (obtuse lift hinge, long limb link). 10 links, 4 DOF; it stands on its 4 feet.
QUADRUPED = [0, 7, 1, 6, 10, 2, 2, 18, 18, 9, 9, 5, 5]
FLAT_DESIGN = README_DESIGNS["Flat"]
SAG_LIMIT = 0.02  # rad, §10.2 test 3


def two_link_robot(root_density: float, torque: float = 1.0):
    g = Graph([Node("R", NodeAttrs(shape=LinkShape.CAPSULE, length=0.15, radius=0.045,
                                   density=root_density)),
               Node("A", NodeAttrs(shape=LinkShape.CAPSULE, length=0.15, radius=0.025, density=1.0))],
              [Edge(0, 1, EdgeAttrs(joint_type=JointType.HINGE, joint_torque=torque))])
    return build_robot(g)


def unloaded_world(base: str, motors: MotorConfig = MotorConfig()):
    robot = two_link_robot(HEAVY_DENSITY if base == "heavy" else 1.0)
    world = build_world(robot, "flat", motors)
    world.model.opt.gravity[:] = 0.0
    world.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return robot, world


def pivot_inertia(link) -> float:
    """Bullet's capsule inertia about a transverse axis (§2.1), moved to the pivot."""
    m, L, r = link.mass, link.length, link.radius
    return m * ((L + 2 * r) ** 2 + 4 * r * r) / 12.0 + m * (L / 2.0) ** 2


def effective_inertia(world) -> float:
    m = world.model
    data = world.initial_data()
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, data, full)
    i = world.qvel_adr[0]
    return 1.0 / np.linalg.inv(full)[i, i]


def run_joint(world, target: float, steps: int):
    m = world.model
    data = world.initial_data()
    data.ctrl[:] = target
    q, qd, force = np.zeros(steps), np.zeros(steps), np.zeros(steps)
    for k in range(steps):
        mujoco.mj_step(m, data)
        q[k] = data.qpos[world.qpos_adr[0]]
        qd[k] = data.qvel[world.qvel_adr[0]]
        force[k] = data.actuator_force[0]
    return q, qd, force


# --------------------------------------------------------------------------- test 1: tracking rate


@pytest.mark.parametrize("base", ["heavy", "floating"])
@pytest.mark.parametrize("target", [0.02, 0.3])  # below and above the torque cap at the start
@pytest.mark.parametrize("motors", [MotorConfig(), MotorConfig(stiffness=30.0),
                                    MotorConfig(stiffness=1.0, integrator="euler")],
                         ids=["matched-implicitfast", "c30-implicitfast", "c1-euler"])
def test_step_response_tracking_rate(base, target, motors):
    _, world = unloaded_world(base, motors)
    steps = 240  # 1 s ≈ 5 time constants
    q, qd, _ = run_joint(world, target, steps)
    err = target - q
    window = slice(48, steps)  # after the transient (0.2 s)
    # 1) the velocity is proportional to the remaining error: q̇ = rate·(q* − q)
    rate = qd[window] / err[window]
    assert np.all(np.abs(rate / TRACKING_RATE - 1.0) < 0.10), (rate.min(), rate.max())
    # 2) equivalently, the error decays exponentially at that rate
    slope = -np.polyfit(np.arange(steps)[window] * DT, np.log(err[window]), 1)[0]
    assert slope == pytest.approx(TRACKING_RATE, rel=0.10)
    # monotone approach, no overshoot
    assert np.all(err[window] > 0) and np.all(np.diff(err[window]) < 0)


@pytest.mark.parametrize("motors", [MotorConfig(), MotorConfig(integrator="euler"),
                                    MotorConfig(stiffness=1.0, integrator="euler")],
                         ids=["default", "matched-euler", "c1-euler"])
def test_matched_motor_takes_bullets_discrete_step(motors):
    """Bullet's unloaded update q̇⁺ = 0.5q̇ + 2.4(q* − q), step by step: the default
    (c = 1/(1 − kd) = 2, damping implicit) and §10.2's c = 1 with Euler both take it."""
    _, world = unloaded_world("heavy", motors)
    target = 0.02  # unsaturated throughout
    q, qd, force = run_joint(world, target, 60)
    assert np.abs(force).max() < 1.0
    q_prev = np.concatenate([[0.0], q[:-1]])
    qd_prev = np.concatenate([[0.0], qd[:-1]])
    predicted = (1 - KD) * qd_prev + KP / DT * (target - q_prev)
    # the heavy base is not infinitely heavy: allow a 1e-4 relative difference
    np.testing.assert_allclose(qd, predicted, rtol=1e-4, atol=1e-9)


# --------------------------------------------------------------------------- test 2: saturation


@pytest.mark.parametrize("base", ["heavy", "floating"])
@pytest.mark.parametrize("torque_scale", [1.0, 0.2])
def test_saturated_acceleration(base, torque_scale):
    robot, world = unloaded_world(base, MotorConfig(torque_scale=torque_scale))
    tau_max = robot.links[1].joint_torque * torque_scale
    i_eff = pivot_inertia(robot.links[1]) if base == "heavy" else effective_inertia(world)
    if base == "heavy":
        assert effective_inertia(world) == pytest.approx(i_eff, rel=1e-4)
    _, qd, force = run_joint(world, 20.0, 3)  # target 20 rad away: hard against the cap
    np.testing.assert_array_equal(force, np.full(3, tau_max))
    # first step from rest: q̇ = dt·τ_max/I_eff (the implicit damping term is off while clamped)
    assert qd[0] / DT == pytest.approx(tau_max / i_eff, rel=1e-3)
    if base == "heavy":  # a fixed axis: constant acceleration while saturated
        np.testing.assert_allclose(np.diff(qd) / DT, tau_max / i_eff, rtol=1e-3)


def test_saturation_sign_follows_the_error():
    _, world = unloaded_world("heavy")
    _, qd, force = run_joint(world, -20.0, 2)
    np.testing.assert_array_equal(force, [-1.0, -1.0])
    assert qd[0] < 0


# --------------------------------------------------------------------------- test 3: standing sag


def standing_sag(rules, motors: MotorConfig, seconds: float = 3.0):
    """Largest |q| (targets are 0) after settling, and the number of foot contacts."""
    robot = build_normalized_robot(load_grammar().derive(rules))
    world = build_world(robot, "flat", motors)
    m = world.model
    data = world.initial_data()
    sags = []
    for k in range(int(seconds * 240)):
        mujoco.mj_step(m, data)
        if (k + 1) % 240 == 0:
            sags.append(float(np.abs(data.qpos[world.qpos_adr]).max()))
    mujoco.mj_forward(m, data)
    links = {m.geom(g).id: i for i, g in enumerate(world.names.geoms)}
    touching = {links.get(int(c.geom1), links.get(int(c.geom2))) for c in data.contact[:data.ncon]}
    return sags, touching - {None}, world, data


def test_standing_quadruped_sag_at_c30():
    sags, touching, world, data = standing_sag(QUADRUPED, MotorConfig(stiffness=30.0))
    robot = world.robot
    # it really stands: four limb tips on the floor, the body in the air
    feet = {i for i in touching if robot.links[i].radius < 0.03}
    assert len(feet) == 4 and feet == touching, touching
    assert data.qpos[world.root_qpos_adr + 1] > 0.1
    # settled (the last two seconds agree) and within the limit
    assert abs(sags[-1] - sags[-2]) < 1e-3, sags
    assert max(sags[1:]) < SAG_LIMIT, f"sag {max(sags[1:]):.4f} rad at c = 30 (limit {SAG_LIMIT})"
    assert sags[-1] > 1e-4  # the PD servo does sag a little (Bullet's would not)


def test_the_matched_motor_stands_but_sags_more_than_c30():
    """The price of Bullet's transient (c = 2): a standing robot still stands on its four
    feet, lower and with several times the joint sag of c = 30 (measured 0.11 rad against
    0.014 after 3 s; Bullet's constraint would have none)."""
    sags, touching, world, data = standing_sag(QUADRUPED, MotorConfig())
    stiff, _, _, stiff_data = standing_sag(QUADRUPED, MotorConfig(stiffness=30.0))
    feet = {i for i in touching if world.robot.links[i].radius < 0.03}
    assert len(feet) == 4 and feet == touching, touching
    assert 0.1 < data.qpos[world.root_qpos_adr + 1] < stiff_data.qpos[world.root_qpos_adr + 1]
    assert 4 * stiff[-1] < sags[-1] < 0.2, (sags, stiff)


def test_sag_shrinks_as_one_over_c():
    """§10.2: the static-load error of option A scales as 1/c."""
    s10 = standing_sag(QUADRUPED, MotorConfig(stiffness=10.0))[0][-1]
    s30 = standing_sag(QUADRUPED, MotorConfig(stiffness=30.0))[0][-1]
    assert s10 / s30 == pytest.approx(3.0, rel=0.25), (s10, s30)


@pytest.mark.xfail(strict=True, reason=(
    "fidelity gap, not a code bug: the README Flat design (18 links, long body cantilevered "
    "ahead of its front legs) sags ≈0.036 rad at c = 30 after 3 s, over §10.2's 0.02 rad. "
    "Option A's static error is τ_load·dt²/(c·M_eff·kp) and its light limb joints have "
    "M_eff ≈ 4e-4 kg·m²; §10.2's 0.012 rad was measured on a different prototype robot"))
def test_readme_flat_design_sag_at_c30():
    sags, _, _, _ = standing_sag(FLAT_DESIGN, MotorConfig(stiffness=30.0))
    assert sags[-1] < SAG_LIMIT, f"README Flat design sags {sags[-1]:.4f} rad at c = 30"


# --------------------------------------------------------------------------- test 4: low power


def model_arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    out = {}
    for name in dir(model):
        if name.startswith("_"):
            continue
        try:
            value = getattr(model, name)
        except Exception:  # noqa: BLE001 - some attributes are not readable without context
            continue
        if isinstance(value, np.ndarray):
            out[name] = value.copy()
    return out


def model_option_values(model: mujoco.MjModel) -> dict[str, object]:
    out = {}
    for name in dir(model.opt):
        if name.startswith("_"):
            continue
        value = getattr(model.opt, name)
        if isinstance(value, (int, float, np.ndarray)):
            out[name] = np.array(value).copy()
    return out


@pytest.mark.parametrize("rules", [FLAT_DESIGN, QUADRUPED], ids=["Flat", "quadruped"])
def test_low_power_changes_only_forcerange(rules):
    robot = build_normalized_robot(load_grammar().derive(rules))
    normal = build_world(robot, "flat", MotorConfig())
    low = build_world(robot, "flat", MotorConfig(torque_scale=0.2))
    a, b = model_arrays(normal.model), model_arrays(low.model)
    assert a.keys() == b.keys()
    assert {"actuator_gainprm", "actuator_biasprm", "actuator_forcerange", "body_mass",
            "dof_damping", "geom_friction"} <= a.keys()
    differing = sorted(k for k in a if not np.array_equal(a[k], b[k]))
    assert differing == ["actuator_forcerange"], differing
    np.testing.assert_array_equal(a["actuator_forcerange"], np.tile([-1.0, 1.0], (robot.dof, 1)))
    np.testing.assert_allclose(b["actuator_forcerange"], np.tile([-0.2, 0.2], (robot.dof, 1)),
                               rtol=0, atol=1e-15)
    assert model_option_values(normal.model).keys() == model_option_values(low.model).keys()
    for k, v in model_option_values(normal.model).items():
        np.testing.assert_array_equal(v, model_option_values(low.model)[k], err_msg=k)
    np.testing.assert_array_equal(normal.m_eff, low.m_eff)


def test_lowpower_task_builds_the_low_power_world():
    robot = build_normalized_robot(load_grammar().derive(QUADRUPED))
    pre = presimulate(robot)
    flat = get_task("flat").build_world(robot, pre).model
    low = get_task("lowpower").build_world(robot, pre).model
    np.testing.assert_allclose(low.actuator_forcerange, 0.2 * flat.actuator_forcerange, atol=1e-15)
    np.testing.assert_array_equal(low.actuator_gainprm, flat.actuator_gainprm)
    np.testing.assert_array_equal(low.actuator_biasprm, flat.actuator_biasprm)


# --------------------------------------------------------------------------- gains (§10.1)


@pytest.mark.parametrize("stiffness, c", [(30.0, 30.0), (None, 2.0)], ids=["c30", "matched"])
def test_gains_are_inertia_scaled_pd(stiffness, c):
    """kp_act = c·M_eff·kp/dt², kv = c·M_eff·kd/dt, unlimited ctrl, limited force; the
    default c is 1/(1 − kd) = 2."""
    robot = build_normalized_robot(load_grammar().derive(QUADRUPED))
    world = build_world(robot, "flat", MotorConfig(stiffness=stiffness))
    m = world.model
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, world.initial_data(), full)
    m_eff = 1.0 / np.diag(np.linalg.inv(full))[world.qvel_adr]
    np.testing.assert_allclose(world.m_eff, m_eff, rtol=1e-12)
    stiff = c * m_eff * KP / DT ** 2
    damp = c * m_eff * KD / DT
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], stiff, rtol=1e-12)
    np.testing.assert_allclose(m.actuator_biasprm[:, :3], np.stack([0 * stiff, -stiff, -damp], 1),
                               rtol=1e-12)
    assert not m.actuator_ctrllimited.any()
    assert m.actuator_forcelimited.all()
    assert np.all(m.dof_damping == 0) and np.all(m.dof_armature == 0)
    assert not m.jnt_limited.any()


def test_motor_config_validation():
    with pytest.raises(ValueError, match="stiffness"):
        MotorConfig(stiffness=0)
    with pytest.raises(ValueError, match="integrator"):
        MotorConfig(integrator="verlet")
    with pytest.raises(ValueError, match="torque_scale"):
        MotorConfig(torque_scale=-1)
    with pytest.raises(ValueError, match="rk4"):
        bullet_matched_stiffness(0.5, "rk4")
    with pytest.raises(ValueError, match="kd"):
        bullet_matched_stiffness(1.0)
    assert bullet_matched_stiffness(0.5) == 2.0 and bullet_matched_stiffness(0.5, "euler") == 1.0
    assert dataclasses.asdict(MotorConfig()) == {"stiffness": None, "integrator": "implicitfast",
                                                 "torque_scale": 1.0}
