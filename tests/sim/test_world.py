"""The simulation world against spec evaluation.md §2, §3.2, §3.4, §10.1, §10.4 and §12 item 6.

- contact material: link–floor friction 0.45 (0.045 on FrozenLake), link–link 0.81, read
  from MuJoCo's *active* contacts (``data.contact[i].friction``), not from geom attributes;
- the self-collision filter: MuJoCo's pair filter (weld groups + explicit excludes) equals
  the rule of §3.4 for every link pair, and in a constructed configuration a hinge child
  that lies on its parent and on its parent's cluster-mate touches only the latter;
- the state layout: ``World.root_qpos/root_qvel/joint_positions/joint_velocities`` read the
  right slices of ``mj_getState(FULLPHYSICS)`` vectors (single and batched);
- DOF order: actuator i drives the joint of ``robot.hinge_links[i]`` (RoboGrammar's
  breadth-first link order, not MuJoCo's depth-first DOF order);
- the root starts at presimulate's spawn with quaternion (0, 0, 1, 0).
"""

from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pytest

from moghs.grammar import load_grammar
from moghs.grammar.examples import README_DESIGNS
from moghs.grammar.types import Edge, EdgeAttrs, Graph, JointType, LinkShape, Node, NodeAttrs
from moghs.robot import build_normalized_robot, build_robot, presimulate
from moghs.sim.world import STATE_SPEC, build_world

FLAT_DESIGN = README_DESIGNS["Flat"]
RIDGED_DESIGN = README_DESIGNS["Ridged"]
FOLD_BACK = (0.0, 0.0, 0.0, 1.0)  # joint_rot of 180° about z: the child lies back along its parent
SETTLE_STEPS = 120  # 0.5 s: the README designs are standing on their feet by then


@pytest.fixture(scope="module")
def grammar():
    return load_grammar("terrestrial")


@pytest.fixture(scope="module")
def flat_robot(grammar):
    return build_normalized_robot(grammar.derive(FLAT_DESIGN))


@pytest.fixture(scope="module")
def flat_world(flat_robot):
    return build_world(flat_robot, "flat")


def robot_geom_ids(world) -> dict[int, int]:
    """MuJoCo geom id -> link index."""
    return {world.model.geom(g).id: i for i, g in enumerate(world.names.geoms)}


def settle(world, steps: int = SETTLE_STEPS, ctrl=None) -> mujoco.MjData:
    data = world.initial_data()
    if ctrl is not None:
        data.ctrl[:] = ctrl
    for _ in range(steps):
        mujoco.mj_step(world.model, data)
    mujoco.mj_forward(world.model, data)  # contacts of the final state
    return data


def classify_contacts(world, data):
    """Active contacts split into robot–terrain and robot–robot, with their friction."""
    links = robot_geom_ids(world)
    floor, self_ = [], []
    for c in data.contact[:data.ncon]:
        a, b = links.get(int(c.geom1)), links.get(int(c.geom2))
        if a is not None and b is not None:
            self_.append((min(a, b), max(a, b), c.friction.copy(), c.dist))
        elif a is not None or b is not None:
            floor.append((a if a is not None else b, c.friction.copy(), c.dist))
    return floor, self_


def _cap(name, length, radius=0.025):
    return Node(name, NodeAttrs(shape=LinkShape.CAPSULE, length=length, radius=radius))


def folded_cluster_robot():
    """R -fixed-> A -hinge, folded back over A and R-> B (spec §3.4's "other members" case).

    B overlaps its parent A (never a contact: parent–child) and R (a contact: R is in A's
    rigid cluster but is not B's parent).
    """
    g = Graph([_cap("R", 0.15, 0.045), _cap("A", 0.15, 0.045), _cap("B", 0.3)],
              [Edge(0, 1, EdgeAttrs(joint_type=JointType.FIXED)),
               Edge(1, 2, EdgeAttrs(joint_type=JointType.HINGE, joint_rot=FOLD_BACK))])
    return build_robot(g)


# --------------------------------------------------------------------------- contact friction


@pytest.mark.parametrize("terrain, expected", [("flat", 0.45), ("frozen", 0.045)])
def test_link_floor_contact_friction(flat_robot, terrain, expected):
    world = build_world(flat_robot, terrain)
    data = settle(world)
    floor, _ = classify_contacts(world, data)
    assert len(floor) >= 3, f"the README Flat design should stand on its feet on {terrain}"
    for link, friction, dist in floor:
        assert dist < 1e-3
        # condim 3: two tangential coefficients, both the product link μ × prop μ
        assert friction[0] == pytest.approx(expected, abs=1e-12), (terrain, link, friction)
        assert friction[1] == pytest.approx(expected, abs=1e-12), (terrain, link, friction)


@pytest.mark.parametrize("terrain", ["ridged", "wall"])
def test_box_terrain_contact_friction_is_the_product(flat_robot, terrain):
    """Boxes other than the floor plane: the same 0.9 × 0.5 product through geom priority."""
    world = build_world(flat_robot, terrain)
    m = world.model
    links = robot_geom_ids(world)
    terrain_geoms = [i for i in range(m.ngeom) if i not in links]
    assert terrain_geoms
    for i in terrain_geoms:
        assert m.geom_friction[i, 0] == pytest.approx(0.45, abs=1e-12)
        assert m.geom_priority[i] > max(m.geom_priority[j] for j in links)
        assert m.geom_condim[i] == 3


def test_link_link_contact_friction():
    robot = folded_cluster_robot()
    world = build_world(robot, "flat")
    data = world.initial_data()  # mj_forward at the spawn pose
    _, self_ = classify_contacts(world, data)
    assert self_, "the folded limb must touch the root"
    for a, b, friction, dist in self_:
        assert friction[0] == pytest.approx(0.81, abs=1e-12), (a, b, friction)
        assert friction[1] == pytest.approx(0.81, abs=1e-12), (a, b, friction)
    # rolling and spinning friction play no role: condim 3 everywhere
    assert set(world.model.geom_condim) == {3}


# --------------------------------------------------------------------------- self-collision filter


def spec_excluded(robot, i: int, j: int) -> bool:
    """§3.4: same rigid cluster (walk up through FIXED joints), or direct parent–child."""
    def top(k):
        while robot.links[k].joint_type == JointType.FIXED:
            k = robot.links[k].parent
        return k
    li, lj = robot.links[i], robot.links[j]
    return top(i) == top(j) or li.parent == j or lj.parent == i


def mujoco_filters_pair(world, i: int, j: int) -> bool:
    """Whether MuJoCo's broadphase filter drops the body pair of links i and j."""
    m = world.model
    bi, bj = m.body(world.names.bodies[i]).id, m.body(world.names.bodies[j]).id
    if m.body_weldid[bi] == m.body_weldid[bj]:
        return True
    signatures = set(int(s) for s in m.exclude_signature)
    lo, hi = min(bi, bj), max(bi, bj)
    if ((lo << 16) + hi) in signatures or ((hi << 16) + lo) in signatures:
        return True
    gi, gj = m.geom(world.names.geoms[i]).id, m.geom(world.names.geoms[j]).id
    compatible = (m.geom_contype[gi] & m.geom_conaffinity[gj]) or (m.geom_contype[gj] & m.geom_conaffinity[gi])
    return not compatible


@pytest.mark.parametrize("rules", [FLAT_DESIGN, RIDGED_DESIGN], ids=["Flat", "Ridged"])
def test_pair_filter_matches_spec_rule(grammar, rules):
    robot = build_normalized_robot(grammar.derive(rules))
    world = build_world(robot, "flat")
    m = world.model
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT, \
        "MuJoCo's weld-aware parent filter must be off (§10.4 item 5)"
    kinds = {True: 0, False: 0}
    for i, j in itertools.combinations(range(len(robot.links)), 2):
        expected = spec_excluded(robot, i, j)
        kinds[expected] += 1
        assert mujoco_filters_pair(world, i, j) == expected, (i, j, expected)
    assert kinds[True] and kinds[False]
    # every hinge child has an exclude with its parent, and nothing else is excluded
    assert m.nexclude == robot.dof


def test_hinge_child_never_touches_parent_but_touches_parents_cluster():
    robot = folded_cluster_robot()
    world = build_world(robot, "flat")
    m = world.model
    data = world.initial_data()
    seen = set()
    for step in range(60):
        _, self_ = classify_contacts(world, data)
        pairs = {(a, b) for a, b, _, _ in self_}
        assert (1, 2) not in pairs, f"hinge child B touched its parent A at step {step}"
        assert (0, 1) not in pairs, "R and A are one rigid cluster"
        seen |= pairs
        mujoco.mj_step(m, data)
        mujoco.mj_forward(m, data)
    assert (0, 2) in seen, "B must touch R, a member of its parent's rigid cluster"
    # B really overlaps its parent (so the absence of a contact is the filter, not geometry)
    ga, gb = (m.geom(world.names.geoms[k]).id for k in (1, 2))
    fromto = np.zeros(6)
    dist = mujoco.mj_geomDistance(m, data, ga, gb, 0.1, fromto)
    assert dist < -0.01


def test_spawn_self_collision_matches_world_contacts():
    """presimulate's verdict and the world's robot–robot contacts at spawn agree."""
    robot = folded_cluster_robot()
    pre = presimulate(robot)
    world = build_world(robot, "flat", presim=pre)
    _, self_ = classify_contacts(world, world.initial_data())
    assert pre.self_collision
    assert set(pre.colliding_links) == {(a, b) for a, b, _, dist in self_ if dist < 0}


# --------------------------------------------------------------------------- state layout


def random_motion(world, steps=40, seed=0):
    """Data after some steps of random targets, so every slot of the state is non-trivial."""
    rng = np.random.default_rng(seed)
    data = world.initial_data()
    data.qvel[world.root_qvel_adr + 3:world.root_qvel_adr + 6] = rng.normal(0, 0.5, 3)
    for _ in range(steps):
        data.ctrl[:] = rng.normal(0, 0.5, world.model.nu)
        mujoco.mj_step(world.model, data)
    return data


def test_state_offsets_match_mujoco(flat_world):
    m = flat_world.model
    assert flat_world.offsets["size"] == mujoco.mj_stateSize(m, STATE_SPEC)
    assert STATE_SPEC == mujoco.mjtState.mjSTATE_FULLPHYSICS
    data = random_motion(flat_world)
    state = flat_world.get_state(data)
    assert state.shape == (mujoco.mj_stateSize(m, STATE_SPEC),)
    o = flat_world.offsets
    np.testing.assert_array_equal(state[o["qpos"]:o["qpos"] + m.nq], data.qpos)
    np.testing.assert_array_equal(state[o["qvel"]:o["qvel"] + m.nv], data.qvel)
    assert state[o["time"]] == data.time


def test_state_accessors_read_the_right_slices(flat_world, flat_robot):
    m = flat_world.model
    data = random_motion(flat_world)
    state = flat_world.get_state(data)
    root = m.joint("root").id  # the free joint (mjcf.add_robot)
    assert m.jnt_type[root] == mujoco.mjtJoint.mjJNT_FREE
    a, v = m.jnt_qposadr[root], m.jnt_dofadr[root]
    np.testing.assert_array_equal(flat_world.root_qpos(state), data.qpos[a:a + 7])
    np.testing.assert_array_equal(flat_world.root_qvel(state), data.qvel[v:v + 6])
    # hinge q, q̇ in DOF (= hinge link) order, looked up through the link's body
    q_expected, qd_expected = [], []
    for link_index in flat_robot.hinge_links:
        body = m.body(flat_world.names.bodies[link_index]).id
        assert m.body_jntnum[body] == 1
        j = m.body_jntadr[body]
        q_expected.append(data.qpos[m.jnt_qposadr[j]])
        qd_expected.append(data.qvel[m.jnt_dofadr[j]])
    np.testing.assert_array_equal(flat_world.joint_positions(state), q_expected)
    np.testing.assert_array_equal(flat_world.joint_velocities(state), qd_expected)
    assert np.abs(q_expected).max() > 1e-3 and np.abs(qd_expected).max() > 1e-3


def test_state_accessors_work_on_batches(flat_world):
    states = np.stack([np.stack([flat_world.get_state(random_motion(flat_world, 5 + t, seed=b))
                                 for t in range(3)]) for b in range(2)])  # [B=2, T=3, n]
    assert flat_world.root_qpos(states).shape == (2, 3, 7)
    assert flat_world.root_qvel(states).shape == (2, 3, 6)
    assert flat_world.joint_positions(states).shape == (2, 3, flat_world.dof)
    for b, t in itertools.product(range(2), range(3)):
        np.testing.assert_array_equal(flat_world.joint_positions(states)[b, t],
                                      flat_world.joint_positions(states[b, t]))
        np.testing.assert_array_equal(flat_world.root_qvel(states)[b, t],
                                      flat_world.root_qvel(states[b, t]))


def test_root_qvel_is_world_linear_and_body_angular(flat_world):
    """§10.1: free-joint qvel[0:3] is the world COM velocity, qvel[3:6] the body-frame ω."""
    m = flat_world.model
    data = random_motion(flat_world)
    mujoco.mj_forward(m, data)
    root_body = m.body(flat_world.names.root).id
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(m, data, mujoco.mjtObj.mjOBJ_BODY, root_body, vel, 0)  # world frame
    qvel = flat_world.root_qvel(flat_world.get_state(data))
    rot = data.xmat[root_body].reshape(3, 3)
    np.testing.assert_allclose(qvel[:3], vel[3:], atol=1e-12)
    np.testing.assert_allclose(rot @ qvel[3:], vel[:3], atol=1e-12)
    assert np.linalg.norm(qvel[3:]) > 1e-3


def test_dof_order_of_actuators_is_hinge_link_order(flat_world, flat_robot):
    m = flat_world.model
    assert m.nu == flat_robot.dof == len(flat_robot.hinge_links)
    for i, link_index in enumerate(flat_robot.hinge_links):
        assert m.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT
        joint = m.actuator_trnid[i, 0]
        assert m.jnt_bodyid[joint] == m.body(flat_world.names.bodies[link_index]).id, (i, link_index)
        assert flat_world.qpos_adr[i] == m.jnt_qposadr[joint]
        assert flat_world.qvel_adr[i] == m.jnt_dofadr[joint]
    # the design is one where MuJoCo's depth-first DOF order differs from link order,
    # so reading qpos[7:] would be wrong (§10.4 item 2)
    assert list(flat_world.qvel_adr) != sorted(flat_world.qvel_adr)


def test_ctrl_i_moves_dof_i(flat_robot):
    """Dynamically: a target on actuator i moves joint i (zero gravity, no contacts)."""
    world = build_world(flat_robot, "flat")
    m = world.model
    m.opt.gravity[:] = 0.0
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    for i in range(world.dof):
        data = world.initial_data()
        data.ctrl[:] = 0.0
        data.ctrl[i] = 0.05
        for _ in range(24):
            mujoco.mj_step(m, data)
        q = world.joint_positions(world.get_state(data))
        assert int(np.argmax(np.abs(q))) == i, (i, q)
        assert q[i] > 0.0


def test_root_spawns_at_presim_pose(flat_robot):
    pre = presimulate(flat_robot)
    world = build_world(flat_robot, "flat", presim=pre)
    data = world.initial_data()
    root = world.root_qpos(world.get_state(data))
    np.testing.assert_allclose(root[:3], pre.spawn, atol=1e-12)
    np.testing.assert_allclose(root[3:], (0.0, 0.0, 1.0, 0.0), atol=1e-12)
    assert world.spawn == pre.spawn
    body = world.model.body(world.names.root).id
    np.testing.assert_allclose(data.xpos[body], pre.spawn, atol=1e-12)
    np.testing.assert_allclose(data.xmat[body].reshape(3, 3), np.diag([-1.0, 1.0, -1.0]), atol=1e-12)
    # at rest, joints at zero
    assert np.all(world.joint_positions(world.get_state(data)) == 0.0)
    assert np.all(data.qvel == 0.0)


def test_world_options(flat_world):
    """§1, §10.1: y-up gravity, 240 Hz, pyramidal cone, implicitfast; blow-ups are not reset."""
    opt = flat_world.model.opt
    np.testing.assert_allclose(opt.gravity, (0.0, -9.81, 0.0))
    assert opt.timestep == pytest.approx(1.0 / 240.0, rel=1e-15)
    assert opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    assert opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert opt.disableflags & mujoco.mjtDisableBit.mjDSBL_AUTORESET
