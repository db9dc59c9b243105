"""The MuJoCo model of a robot against spec evaluation.md §2.1, §3.4 and §10.1.

- masses and principal inertias equal Bullet's formulas (capsule: its bounding box;
  cylinder: exact), with the wheel grammar providing a cylinder;
- the contact filter equals RoboGrammar's (same rigid cluster through fixed joints,
  or direct parent–child), checked both from the model's static data (weld groups
  and the exclude list) and behaviourally (every geom given a large margin, so that
  every pair MuJoCo does consider produces a contact);
- the exported MJCF loads from disk, stands upright in +z (default) or keeps +y up,
  and rests on the floor. MuJoCo's XML writer keeps 6 significant digits, so poses
  read back from a file agree to ~1e-6, not to machine precision (XML_TOL).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from moghs.grammar import load_grammar
from moghs.grammar.types import JointControlMode, JointType, LinkShape
from moghs.robot import (RobotBuildError, build_normalized_robot, compile_robot, export_mjcf,
                         export_spec, presimulate)
from moghs.robot.mjcf import geom_world_frames
from conftest import README_DESIGNS

DESIGNS = README_DESIGNS
# wheel grammar: one body, a leg pair (swing limb link) ending in wheels (rule 20)
WHEEL_RULES = [0, 7, 6, 2, 16, 8, 20]
# a longer wheeled design: FrozenLake's legs, each with a wheel instead of end_limb (step 21)
WHEEL_RULES_2 = [0, 1, 1, 1, 6, 7, 10, 11, 13, 2, 4, 3, 4, 16, 8, 14, 4, 8, 3, 15, 15, 3, 9, 8,
                 20]
ONE_STEP_DROP = 9.81 / 240.0 ** 2
XML_TOL = 2e-6  # MJCF numbers are written with 6 significant digits


@pytest.fixture(scope="module")
def robots():
    grammar = load_grammar("terrestrial")
    return {name: build_normalized_robot(grammar.derive(seq)) for name, seq in DESIGNS.items()}


WHEEL_GRAMMAR = (Path(__file__).resolve().parents[2].parent / "shared" / "data" / "grammars"
                 / "grammar_apr30_wheel.dot")


@pytest.fixture(scope="module")
def wheel_grammar():
    if not WHEEL_GRAMMAR.exists():
        pytest.skip(f"reference grammar not available: {WHEEL_GRAMMAR}")
    return load_grammar(WHEEL_GRAMMAR)


@pytest.fixture(scope="module")
def wheel_robots(wheel_grammar):
    out = {}
    for key, seq in (("wheel", WHEEL_RULES), ("wheel2", WHEEL_RULES_2)):
        g = wheel_grammar.derive(seq)
        assert g.is_terminal, (key, wheel_grammar.applicable(g))
        out[key] = build_normalized_robot(g)
    return out


def all_robots(robots, wheel_robots):
    return {**robots, **wheel_robots}


# --------------------------------------------------------------------------- §2.1 mass, inertia


def bullet_inertia(shape, m, length, r):
    """evaluation.md §2.1, written out independently of the implementation."""
    if shape == LinkShape.CYLINDER:
        return (m * r * r / 2.0, m * (3 * r * r + length ** 2) / 12.0,
                m * (3 * r * r + length ** 2) / 12.0)
    assert shape == LinkShape.CAPSULE
    return (m * (8 * r * r) / 12.0, m * ((length + 2 * r) ** 2 + 4 * r * r) / 12.0,
            m * ((length + 2 * r) ** 2 + 4 * r * r) / 12.0)


def _check_mass_inertia(robot):
    model, names = compile_robot(robot)
    for link in robot.links:
        b = model.body(names.bodies[link.index]).id
        m = link.length * link.density
        assert model.body_mass[b] == pytest.approx(m, rel=1e-12), link.index
        expected = bullet_inertia(link.shape, m, link.length, link.radius)
        assert np.allclose(model.body_inertia[b], expected, rtol=1e-10, atol=0), (
            link.index, model.body_inertia[b], expected)
        assert np.allclose(model.body_iquat[b], (1, 0, 0, 0), atol=1e-12)
        ipos = (0.0, 0.0, 0.0) if link.parent < 0 else (link.length / 2.0, 0.0, 0.0)
        assert np.allclose(model.body_ipos[b], ipos, atol=1e-12), link.index
        g = model.geom(names.geoms[link.index]).id
        assert model.geom_bodyid[g] == b
        gtype = (mujoco.mjtGeom.mjGEOM_CYLINDER if link.shape == LinkShape.CYLINDER
                 else mujoco.mjtGeom.mjGEOM_CAPSULE)
        assert model.geom_type[g] == gtype
        assert np.allclose(model.geom_size[g][:2], (link.radius, link.length / 2.0), atol=1e-12)
        assert np.allclose(model.geom_pos[g], ipos, atol=1e-12)  # geom centred on the COM
    root = model.body(names.root).id
    assert model.body_subtreemass[root] == pytest.approx(robot.total_mass, rel=1e-12)
    return model


@pytest.mark.parametrize("name", list(DESIGNS))
def test_masses_and_capsule_box_inertia(robots, name):
    _check_mass_inertia(robots[name])


def test_capsule_inertia_numbers(robots):
    """Spot values: a body segment of Ridged (m 0.15) and a 0.10 limb link (m 0.10)."""
    model, names = compile_robot(robots["Ridged"])
    seg = model.body(names.bodies[0]).id
    m, L, r = 0.15, 0.15, 0.045
    assert model.body_inertia[seg][0] == pytest.approx(m * 8 * r * r / 12, rel=1e-12)
    assert model.body_inertia[seg][1] == pytest.approx(m * (0.24 ** 2 + 4 * r * r) / 12, rel=1e-12)
    assert model.body_inertia[seg][2] == model.body_inertia[seg][1]
    link = model.body(names.bodies[13]).id  # acute-lift limb link, L 0.15, r 0.025, m 0.15
    assert model.body_inertia[link] == pytest.approx(
        (0.15 * 8 * 0.025 ** 2 / 12, 0.15 * (0.2 ** 2 + 4 * 0.025 ** 2) / 12,
         0.15 * (0.2 ** 2 + 4 * 0.025 ** 2) / 12), rel=1e-12)


@pytest.mark.parametrize("key", ["wheel", "wheel2"])
def test_wheel_cylinder_mass_and_exact_inertia(wheel_robots, key):
    robot = wheel_robots[key]
    wheels = [link for link in robot.links if link.shape == LinkShape.CYLINDER]
    assert len(wheels) == 2  # a mirrored pair
    for w in wheels:
        assert (w.length, w.radius, w.density) == pytest.approx((0.05, 0.1, 1.0))
        m = 0.05
        assert bullet_inertia(w.shape, m, 0.05, 0.1) == pytest.approx(
            (m * 0.01 / 2, m * (0.03 + 0.0025) / 12, m * (0.03 + 0.0025) / 12))
    _check_mass_inertia(robot)


@pytest.mark.parametrize("key", ["wheel", "wheel2"])
def test_wheel_joints_are_velocity_mode(wheel_robots, key):
    robot = wheel_robots[key]
    for link in robot.links:
        if link.shape == LinkShape.CYLINDER:
            assert link.joint_type == JointType.HINGE
            assert link.control_mode == JointControlMode.VELOCITY
            assert link.joint_axis[:2] == pytest.approx((1.0, 0.0))
            assert link.joint_pos == pytest.approx(1.0)
        else:
            assert link.control_mode == JointControlMode.POSITION
    # the wheel hinges are ordinary DOFs of the model
    model, names = compile_robot(robot)
    wheel_dofs = [k for k, i in enumerate(robot.hinge_links)
                  if robot.links[i].control_mode == JointControlMode.VELOCITY]
    assert len(wheel_dofs) == 2
    for k in wheel_dofs:
        j = model.joint(names.joints[k]).id
        assert model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
        assert model.jnt_limited[j] == 0


def test_joints_are_unlimited_and_undamped(robots):
    model, names = compile_robot(robots["Ridged"])
    for jname in names.joints:
        j = model.joint(jname).id
        assert model.jnt_limited[j] == 0
        dof = model.jnt_dofadr[j]
        assert model.dof_damping[dof] == 0.0 and model.dof_armature[dof] == 0.0
        assert np.allclose(model.jnt_pos[j], 0.0)  # the joint sits at the body origin = pivot


def test_model_options(robots):
    model, _ = compile_robot(robots["Flat"])
    assert model.opt.timestep == pytest.approx(1.0 / 240.0, rel=1e-15)
    assert np.allclose(model.opt.gravity, (0.0, -9.81, 0.0))
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL


def test_partial_design_does_not_compile():
    grammar = load_grammar("terrestrial")
    robot = build_normalized_robot(grammar.derive([0, 7, 1, 3]))
    with pytest.raises(RobotBuildError):
        compile_robot(robot)
    with pytest.raises(RobotBuildError):
        export_spec(robot)


# --------------------------------------------------------------------------- §3.4 contact filter


def cluster_top(robot, i: int) -> int:
    while robot.links[i].joint_type == JointType.FIXED:
        i = robot.links[i].parent
    return i


def expected_excluded(robot) -> set[tuple[int, int]]:
    """evaluation.md §3.4: same rigid cluster, or direct parent–child."""
    out = set()
    for i, j in itertools.combinations(range(len(robot.links)), 2):
        if cluster_top(robot, i) == cluster_top(robot, j) or robot.links[j].parent == i:
            out.add((i, j))
    return out


def decode_signature(sig: int) -> tuple[int, int]:
    return int(sig) >> 16, int(sig) & 0xFFFF


def test_exclude_signature_encoding():
    """Check how this MuJoCo encodes exclude pairs before relying on it."""
    xml = """<mujoco><worldbody>
      <body name="a"><geom size=".1"/>
        <body name="b" pos="1 0 0"><joint/><geom size=".1"/></body></body>
      <body name="c" pos="0 1 0"><freejoint/><geom size=".1"/></body>
      <body name="d" pos="0 2 0"><freejoint/><geom size=".1"/></body>
    </worldbody>
    <contact><exclude body1="c" body2="a"/><exclude body1="a" body2="b"/>
             <exclude body1="d" body2="c"/></contact></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    ids = {m.body(n).id: n for n in "abcd"}
    decoded = {tuple(sorted((ids[x], ids[y]))) for x, y in map(decode_signature, m.exclude_signature)}
    assert decoded == {("a", "c"), ("a", "b"), ("c", "d")}
    for sig in m.exclude_signature:
        lo, hi = decode_signature(sig)
        assert lo < hi  # (smaller id << 16) + larger id, body ids without offset


def mujoco_static_excluded(model, names) -> set[tuple[int, int]]:
    """Pairs MuJoCo filters: same weld group or an explicit exclude."""
    body_of = [model.body(n).id for n in names.bodies]
    link_of_body = {b: i for i, b in enumerate(body_of)}
    excl = set()
    for sig in model.exclude_signature:
        b1, b2 = decode_signature(sig)
        i, j = link_of_body[b1], link_of_body[b2]
        excl.add((min(i, j), max(i, j)))
    weld = model.body_weldid
    out = set()
    for i, j in itertools.combinations(range(len(body_of)), 2):
        if weld[body_of[i]] == weld[body_of[j]] or (i, j) in excl:
            out.add((i, j))
    return out


def mujoco_considered(robot) -> set[tuple[int, int]]:
    """Link pairs MuJoCo produces a contact for when every geom has a 10 m margin."""
    model, names = compile_robot(robot)
    model.geom_margin[:] = 10.0
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    link_of_geom = {model.geom(n).id: i for i, n in enumerate(names.geoms)}
    out = set()
    for c in data.contact[:data.ncon]:
        a, b = link_of_geom[int(c.geom1)], link_of_geom[int(c.geom2)]
        assert a != b
        out.add((min(a, b), max(a, b)))
    return out


def _designs_for_filter(robots, wheel_robots):
    return all_robots(robots, wheel_robots)


@pytest.mark.parametrize("name", list(DESIGNS) + ["wheel", "wheel2"])
def test_contact_filter_static(robots, wheel_robots, name):
    robot = _designs_for_filter(robots, wheel_robots)[name]
    model, names = compile_robot(robot)
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
    assert mujoco_static_excluded(model, names) == expected_excluded(robot)
    # weld groups are exactly the rigid clusters
    body_of = [model.body(n).id for n in names.bodies]
    for i, j in itertools.combinations(range(len(robot.links)), 2):
        same_weld = model.body_weldid[body_of[i]] == model.body_weldid[body_of[j]]
        assert same_weld == (cluster_top(robot, i) == cluster_top(robot, j)), (i, j)
    assert model.nexclude == robot.dof  # one exclude per hinge link (its parent)
    for geom in names.geoms:
        g = model.geom(geom).id
        assert model.geom_contype[g] & model.geom_conaffinity[g]


@pytest.mark.parametrize("name", list(DESIGNS) + ["wheel", "wheel2"])
def test_contact_filter_behaviour(robots, wheel_robots, name):
    robot = _designs_for_filter(robots, wheel_robots)[name]
    n = len(robot.links)
    every = set(itertools.combinations(range(n), 2))
    considered = mujoco_considered(robot)
    assert considered == every - expected_excluded(robot)


def test_contact_filter_keeps_limb_versus_own_body(robots):
    """§3.4: a hinge child may touch other members of its parent's cluster (not its parent)."""
    robot = robots["Ridged"]
    considered = mujoco_considered(robot)
    # link 5 = first limb link of S1's plain leg: its parent is mount 2, welded to body 0
    assert robot.links[5].parent == 2 and robot.links[2].parent == 0
    assert robot.links[2].joint_type == JointType.FIXED
    assert (0, 5) in considered and (2, 5) not in considered
    assert (0, 2) not in considered and (2, 3) not in considered  # body and both its mounts
    assert (0, 1) not in considered  # hinge S1–S2, parent–child
    assert (5, 6) in considered  # mirrored siblings
    assert (1, 5) in considered  # limb link vs. the next segment


# --------------------------------------------------------------------------- export


def lowest_and_box_bounds(model, data, names, robot, up: int):
    """Exact lowest point over all geoms and Bullet's oriented-box bounds (evaluation.md §2.2)."""
    centres, rots = geom_world_frames(model, data, names)
    lowest = math.inf
    lower = np.full(3, math.inf)
    upper = np.full(3, -math.inf)
    for link in robot.links:
        c, r = centres[link.index], rots[link.index]
        a = r[:, 0]
        ends = [c + a * link.length / 2.0, c - a * link.length / 2.0]
        if link.shape == LinkShape.CYLINDER:
            disc = link.radius * math.sqrt(max(0.0, 1.0 - a[up] ** 2))
            low = min(e[up] for e in ends) - disc
            half = np.array([link.length / 2.0, link.radius, link.radius])
        else:
            low = min(e[up] for e in ends) - link.radius
            half = np.array([link.length / 2.0 + link.radius, link.radius, link.radius])
        lowest = min(lowest, low)
        ext = np.abs(r) @ half
        lower = np.minimum(lower, c - ext)
        upper = np.maximum(upper, c + ext)
    return lowest, lower, upper


def _export_and_load(robot, path, z_up=True):
    pre = presimulate(robot)
    kwargs = {} if z_up else {"z_up": False}
    out = export_mjcf(robot, path, spawn=pre.spawn, **kwargs)
    assert out.exists()
    model = mujoco.MjModel.from_xml_path(str(out))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    _, names = compile_robot(robot)  # same element names as the export
    return pre, model, data, names


@pytest.mark.parametrize("name", list(DESIGNS) + ["wheel"])
def test_export_default_is_z_up_and_rests_on_floor(robots, wheel_robots, tmp_path, name):
    robot = all_robots(robots, wheel_robots)[name]
    pre, model, data, names = _export_and_load(robot, tmp_path / f"{name}.xml")
    assert np.allclose(model.opt.gravity, (0.0, 0.0, -9.81))
    root = model.body(names.root).id
    xmat = data.xmat[root].reshape(3, 3)
    assert np.allclose(xmat[:, 1], (0.0, 0.0, 1.0), atol=XML_TOL)  # RoboGrammar up -> +z
    assert np.allclose(xmat[:, 0], (-1.0, 0.0, 0.0), atol=XML_TOL)  # root x backwards
    # floor: a plane through z = 0 facing +z
    planes = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE]
    assert len(planes) == 1
    assert np.allclose(data.geom_xpos[planes[0]], 0.0, atol=1e-12)
    assert np.allclose(data.geom_xmat[planes[0]].reshape(3, 3)[:, 2], (0, 0, 1), atol=1e-12)
    lowest, lower, upper = lowest_and_box_bounds(model, data, names, robot, up=2)
    assert lower[2] == pytest.approx(ONE_STEP_DROP, abs=XML_TOL)  # box bound rests on the floor
    assert upper[0] == pytest.approx(0.0, abs=XML_TOL)  # front-most point on x = 0
    assert 0.0 <= lowest <= 0.015  # the exact shapes never start below the floor
    # the mass survives the round trip through XML
    assert model.body_subtreemass[root] == pytest.approx(robot.total_mass, rel=1e-5)
    assert model.nexclude == robot.dof


def test_export_flat_robot_lowest_point_is_at_floor(robots, tmp_path):
    """FrozenLake is flat: its lowest geom point is on z = 0 (plus the one-step drop)."""
    robot = robots["FrozenLake"]
    _, model, data, names = _export_and_load(robot, tmp_path / "fl.xml")
    lowest, _, _ = lowest_and_box_bounds(model, data, names, robot, up=2)
    assert lowest == pytest.approx(0.0, abs=1e-3)


@pytest.mark.parametrize("name", ["Ridged", "Gap"])
def test_export_y_up(robots, tmp_path, name):
    robot = robots[name]
    pre, model, data, names = _export_and_load(robot, tmp_path / "yup.xml", z_up=False)
    assert np.allclose(model.opt.gravity, (0.0, -9.81, 0.0))
    assert model.opt.timestep == pytest.approx(1.0 / 240.0, rel=1e-5)
    root = model.body(names.root).id
    xmat = data.xmat[root].reshape(3, 3)
    assert np.allclose(xmat[:, 1], (0.0, 1.0, 0.0), atol=XML_TOL)
    assert np.allclose(data.xpos[root], pre.spawn, atol=XML_TOL)
    planes = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE]
    assert len(planes) == 1
    assert np.allclose(data.geom_xmat[planes[0]].reshape(3, 3)[:, 2], (0, 1, 0), atol=1e-12)
    _, lower, upper = lowest_and_box_bounds(model, data, names, robot, up=1)
    assert lower[1] == pytest.approx(ONE_STEP_DROP, abs=XML_TOL)
    assert upper[0] == pytest.approx(0.0, abs=XML_TOL)


def test_export_matches_simulation_model_frames(robots, tmp_path):
    """The y-up export is the simulation model placed at the spawn position."""
    from moghs.robot import link_frames
    robot = robots["Flat"]
    pre, model, data, names = _export_and_load(robot, tmp_path / "flat.xml", z_up=False)
    centres, rots = geom_world_frames(model, data, names)
    ref_c, ref_r = link_frames(robot, root_pos=pre.spawn)
    assert np.abs(centres - ref_c).max() < XML_TOL
    assert np.abs(rots - ref_r).max() < XML_TOL
