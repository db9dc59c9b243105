"""Link trees of designs against spec grammar.md §4.1–§4.5 and the test vectors of §8 / §8.2.

The four README designs (grammar_apr30 = built-in ``terrestrial``) are checked for
their counts, body joints, leg placement and leg chains (§8 table), the full link
table of FrozenLake (§8.2), and body-mass normalisation (§4.5, §8 presimulate table).
Hand-made graphs check root finding (§4.1), breadth-first duplication of mirrored
subtrees (§4.2), partial designs (§6) and the cycle guard (§9 item 19).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from moghs.grammar import load_grammar
from moghs.grammar.types import (Edge, EdgeAttrs, Graph, JointControlMode, JointType, LinkShape,
                                 Node, NodeAttrs)
from moghs.robot import RobotBuildError, build_normalized_robot, build_robot
from moghs.robot.links import find_root
from conftest import README_DESIGNS

DESIGNS = README_DESIGNS

# §8 table: rules, graph N/E, links, DOF, segments, legs
COUNTS = {
    "Ridged": (26, 10, 11, 17, 12, 3, 4),
    "Flat": (36, 13, 14, 18, 11, 8, 4),
    "Gap": (31, 12, 13, 20, 12, 4, 4),
    "FrozenLake": (25, 9, 9, 14, 10, 4, 2),
}

# §8 table: body joints S1–S2, S2–S3, ...; segments carrying legs (1-based);
# leg chain per leg (joint kind, link length) after the mount
BODY_JOINTS = {
    "Ridged": ["lift", "swing"],
    "Flat": ["swing", "fixed", "swing", "swing", "fixed", "swing", "swing"],
    "Gap": ["fixed", "fixed", "fixed"],
    "FrozenLake": ["roll", "fixed", "lift"],
}
LEG_CHAINS = {
    "Ridged": {1: [("swing", 0.15), ("backwards-lift", 0.10), ("acute-lift", 0.15)],
               3: [("swing", 0.15), ("obtuse-lift", 0.10)]},
    "Flat": {4: [("swing", 0.10), ("obtuse-lift", 0.10)],
             7: [("obtuse-lift", 0.15)]},
    "Gap": {2: [("swing", 0.15), ("obtuse-lift", 0.10), ("right-roll", 0.10)],
            4: [("swing", 0.10), ("swing", 0.10), ("obtuse-lift", 0.10)]},
    "FrozenLake": {1: [("swing", 0.10), ("left-roll", 0.10), ("right-roll", 0.15),
                       ("right-roll", 0.10)]},
}

# §8 presimulate table: body density after normalisation, total mass
MASSES = {"Ridged": (1.0, 2.15), "Flat": (0.375, 1.55), "Gap": (0.75, 2.15),
          "FrozenLake": (0.75, 1.55)}

S = math.sqrt(0.5)
C30 = math.sqrt(3.0) / 2.0
# §7.1: (joint_rot, joint_axis) of the unmirrored joint each rule creates
LIMB_JOINTS = {
    "left-roll": ((S, 0.0, -S, 0.0), (1.0, 0.0, 0.0)),
    "right-roll": ((S, 0.0, S, 0.0), (1.0, 0.0, 0.0)),
    "swing": ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "acute-lift": ((0.5, 0.0, 0.0, C30), (0.0, 0.0, 1.0)),
    "obtuse-lift": ((C30, 0.0, 0.0, 0.5), (0.0, 0.0, 1.0)),
    "backwards-lift": ((C30, 0.0, 0.0, -0.5), (0.0, 0.0, 1.0)),
}
BODY_HINGES = {(1.0, 0.0, 0.0): "roll", (0.0, 1.0, 0.0): "swing", (0.0, 0.0, 1.0): "lift"}
MOUNT_ROT = (S, 0.0, S, 0.0)  # unmirrored body->limb_mount edge, axis_angle (0,1,0,90)


@pytest.fixture(scope="module")
def grammar():
    return load_grammar("terrestrial")


@pytest.fixture(scope="module")
def robots(grammar):
    return {name: build_normalized_robot(grammar.derive(seq)) for name, seq in DESIGNS.items()}


def is_body(link) -> bool:
    return bool(np.isclose(link.radius, 0.045))


def close(a, b, tol=1e-9) -> bool:
    return bool(np.allclose(np.asarray(a, float), np.asarray(b, float), atol=tol, rtol=0))


def mirrored(rot, axis):
    """§4.2: a mirrored joint stores (w, -x, -y, z) and (ax, ay, -az)."""
    return (rot[0], -rot[1], -rot[2], rot[3]), (axis[0], axis[1], -axis[2])


def body_chain(robot) -> list[int]:
    """Body link indices from the root backwards (S1, S2, ...)."""
    children = robot.children()
    chain = [0]
    while True:
        nxt = [c for c in children[chain[-1]] if is_body(robot.links[c])]
        assert len(nxt) <= 1, f"body link {chain[-1]} has several body children {nxt}"
        if not nxt:
            return chain
        chain.append(nxt[0])


def limb_joint_kind(link) -> str:
    for kind, (rot, axis) in LIMB_JOINTS.items():
        if close(link.joint_rot, rot, 1e-6) and close(link.joint_axis, axis, 1e-6):
            return kind
    raise AssertionError(f"link {link.index}: unknown limb joint {link.joint_rot} {link.joint_axis}")


def leg_chain(robot, mount: int) -> list[int]:
    children = robot.children()
    chain = []
    cur = mount
    while children[cur]:
        assert len(children[cur]) == 1, f"limb link {cur} branches: {children[cur]}"
        cur = children[cur][0]
        chain.append(cur)
    return chain


# --------------------------------------------------------------------------- §8 table


@pytest.mark.parametrize("name", list(DESIGNS))
def test_counts_of_section8_table(grammar, robots, name):
    n_rules, n_nodes, n_edges, n_links, dof, segments, legs = COUNTS[name]
    assert len(DESIGNS[name]) == n_rules
    g = grammar.derive(DESIGNS[name])
    assert g.is_terminal and grammar.applicable(g) == []
    assert (len(g.nodes), len(g.edges)) == (n_nodes, n_edges)
    robot = robots[name]
    assert len(robot.links) == n_links
    assert robot.dof == dof
    assert len(robot.hinge_links) == dof
    assert robot.hinge_links == sorted(robot.hinge_links)  # DOF order = link order
    assert sum(is_body(link) for link in robot.links) == segments
    mounts = [link for link in robot.links
              if link.parent >= 0 and is_body(robot.links[link.parent]) and not is_body(link)]
    assert len(mounts) == legs


@pytest.mark.parametrize("name", list(DESIGNS))
def test_link_tree_invariants(robots, name):
    robot = robots[name]
    for i, link in enumerate(robot.links):
        assert link.index == i
        if i == 0:
            assert link.parent == -1 and link.joint_type == JointType.FREE
        else:
            assert 0 <= link.parent < i  # BFS: parents come first
            assert link.joint_type in (JointType.HINGE, JointType.FIXED)
        assert link.shape == LinkShape.CAPSULE
        assert link.control_mode == JointControlMode.POSITION
        assert link.friction == pytest.approx(0.9)
        if i:
            assert (link.joint_kp, link.joint_kd, link.joint_torque) == (0.01, 0.5, 1.0)


@pytest.mark.parametrize("name", list(DESIGNS))
def test_body_joints_along_the_chain(robots, name):
    robot = robots[name]
    chain = body_chain(robot)
    assert len(chain) == COUNTS[name][5]  # every segment is on the one chain
    kinds = []
    for link_i in chain[1:]:
        link = robot.links[link_i]
        assert link.joint_pos == pytest.approx(1.0)  # at the parent's distal end
        assert close(link.joint_rot, (1, 0, 0, 0))
        if link.joint_type == JointType.FIXED:
            kinds.append("fixed")
        else:
            assert link.joint_type == JointType.HINGE
            kinds.append(BODY_HINGES[tuple(float(c) for c in link.joint_axis)])
    assert kinds == BODY_JOINTS[name]


@pytest.mark.parametrize("name", list(DESIGNS))
def test_legs_on_segments_and_leg_chains(robots, name):
    robot = robots[name]
    chain = body_chain(robot)
    children = robot.children()
    found = {}
    for seg_no, body_i in enumerate(chain, start=1):
        mounts = [c for c in children[body_i] if not is_body(robot.links[c])]
        if not mounts:
            continue
        assert len(mounts) == 2, f"S{seg_no}: legs come in mirrored pairs"
        m_plain, m_mirror = mounts  # plain edge first, the mirrored one second (edge order)
        lp, lm = robot.links[m_plain], robot.links[m_mirror]
        for m in (lp, lm):
            assert m.joint_type == JointType.FIXED
            assert m.joint_pos == pytest.approx(0.5)
            assert (m.length, m.radius) == pytest.approx((0.10, 0.025))
        assert close(lp.joint_rot, MOUNT_ROT, 1e-12) and close(lp.joint_axis, (0, 0, 1))
        rot_m, axis_m = mirrored(lp.joint_rot, lp.joint_axis)
        assert close(lm.joint_rot, rot_m, 1e-12) and close(lm.joint_axis, axis_m, 1e-12)
        assert lp.node == lm.node  # one graph node, two links
        plain, mirror = leg_chain(robot, m_plain), leg_chain(robot, m_mirror)
        assert len(plain) == len(mirror)
        for a, b in zip(plain, mirror):
            la, lb = robot.links[a], robot.links[b]
            assert la.node == lb.node
            assert la.joint_type == lb.joint_type == JointType.HINGE
            assert la.length == lb.length and la.radius == lb.radius == pytest.approx(0.025)
            rot_m, axis_m = mirrored(la.joint_rot, la.joint_axis)
            assert close(lb.joint_rot, rot_m, 1e-12), (a, b)
            assert close(lb.joint_axis, axis_m, 1e-12), (a, b)
        found[seg_no] = [(limb_joint_kind(robot.links[k]), round(robot.links[k].length, 6))
                         for k in plain]
    expected = {s: [(kind, round(length, 6)) for kind, length in ch]
                for s, ch in LEG_CHAINS[name].items()}
    assert found == expected


def test_link_count_and_dof_formulas(robots):
    """§8: links = segments + legs·(1 + chain); DOF = body hinges + legs·chain hinges."""
    for name, robot in robots.items():
        segments = COUNTS[name][5]
        chains = LEG_CHAINS[name]
        assert len(robot.links) == segments + sum(2 * (1 + len(c)) for c in chains.values())
        body_hinges = sum(k != "fixed" for k in BODY_JOINTS[name])
        assert robot.dof == body_hinges + sum(2 * len(c) for c in chains.values())


# --------------------------------------------------------------------------- §8.2

FROZENLAKE_TABLE = [
    # idx, parent, joint, offset, axis, q (w, x, y, z), L
    (0, -1, "free", 0.0, (0, 0, 0), (1, 0, 0, 0), 0.15),
    (1, 0, "hinge", 1.0, (1, 0, 0), (1, 0, 0, 0), 0.15),
    (2, 0, "fixed", 0.5, (0, 0, 1), (.7071, 0, .7071, 0), 0.10),
    (3, 0, "fixed", 0.5, (0, 0, -1), (.7071, 0, -.7071, 0), 0.10),
    (4, 1, "fixed", 1.0, (0, 0, 1), (1, 0, 0, 0), 0.15),
    (5, 2, "hinge", 1.0, (0, 1, 0), (1, 0, 0, 0), 0.10),
    (6, 3, "hinge", 1.0, (0, 1, 0), (1, 0, 0, 0), 0.10),
    (7, 4, "hinge", 1.0, (0, 0, 1), (1, 0, 0, 0), 0.15),
    (8, 5, "hinge", 1.0, (1, 0, 0), (.7071, 0, -.7071, 0), 0.10),
    (9, 6, "hinge", 1.0, (1, 0, 0), (.7071, 0, .7071, 0), 0.10),
    (10, 8, "hinge", 1.0, (1, 0, 0), (.7071, 0, .7071, 0), 0.15),
    (11, 9, "hinge", 1.0, (1, 0, 0), (.7071, 0, -.7071, 0), 0.15),
    (12, 10, "hinge", 1.0, (1, 0, 0), (.7071, 0, .7071, 0), 0.10),
    (13, 11, "hinge", 1.0, (1, 0, 0), (.7071, 0, -.7071, 0), 0.10),
]
# §8.2 names: b1 b2 m1 m1' b3 k1 k1' b4 k2 k2' k3 k3' k4 k4'
FROZENLAKE_NODE_NAMES = ["body", "body", "limb_mount", "limb_mount", "body", "limb_link",
                         "limb_link", "body", "limb_link", "limb_link", "limb_link", "limb_link",
                         "limb_link", "limb_link"]


def test_frozenlake_link_table(robots):
    robot = robots["FrozenLake"]
    assert len(robot.links) == len(FROZENLAKE_TABLE)
    for (idx, parent, joint, offset, axis, q, length), link in zip(FROZENLAKE_TABLE, robot.links):
        where = f"link {idx}"
        assert link.index == idx, where
        assert link.parent == parent, where
        assert link.joint_type.name.lower() == joint, where
        assert link.joint_pos == pytest.approx(offset, abs=1e-4), where
        assert np.allclose(link.joint_axis, axis, atol=1e-4), (where, link.joint_axis)
        assert np.allclose(link.joint_rot, q, atol=1e-4), (where, link.joint_rot)
        assert link.length == pytest.approx(length, abs=1e-4), where
        assert link.radius == pytest.approx(0.045 if FROZENLAKE_NODE_NAMES[idx] == "body"
                                            else 0.025, abs=1e-9), where


def test_frozenlake_mirrored_copies_share_graph_nodes(grammar, robots):
    """Mirrored copies (m1', k1', ...) are separate links built from the same graph node."""
    g = grammar.derive(DESIGNS["FrozenLake"])
    robot = robots["FrozenLake"]
    names = [g.nodes[link.node].name for link in robot.links]
    assert names == FROZENLAKE_NODE_NAMES
    for plain, copy in [(2, 3), (5, 6), (8, 9), (10, 11), (12, 13)]:
        assert robot.links[plain].node == robot.links[copy].node
        assert not robot.links[plain].mirrored and robot.links[copy].mirrored
    assert len({link.node for link in robot.links}) == len(g.nodes) == 9


# --------------------------------------------------------------------------- §4.5


@pytest.mark.parametrize("name", list(DESIGNS))
def test_body_density_and_total_mass(robots, name):
    density, total = MASSES[name]
    robot = robots[name]
    body = [link for link in robot.links if is_body(link)]
    for link in body:
        assert link.density == pytest.approx(density, abs=1e-12)
        assert link.mass == pytest.approx(link.length * link.density)
    assert sum(link.mass for link in body) == pytest.approx(0.45, abs=1e-12)
    for link in robot.links:
        if not is_body(link):
            assert link.density == pytest.approx(1.0)  # limbs are not normalised
    assert robot.total_mass == pytest.approx(total, abs=1e-9)


def test_unnormalized_build_keeps_grammar_density(grammar):
    robot = build_robot(grammar.derive(DESIGNS["Flat"]))
    assert all(link.density == 3.0 for link in robot.links if is_body(link))


def test_normalisation_uses_last_body_link_as_target():
    """target mass = length·density of the *last* body link; density = target / Σ length."""
    body_a = NodeAttrs(shape=LinkShape.CAPSULE, length=0.2, radius=0.045, density=2.0)
    body_b = NodeAttrs(shape=LinkShape.CAPSULE, length=0.1, radius=0.045, density=5.0)
    other = NodeAttrs(shape=LinkShape.CAPSULE, length=0.1, radius=0.025, density=7.0)
    fixed = EdgeAttrs(joint_type=JointType.FIXED)
    g = Graph([Node("a", body_a), Node("b", body_b), Node("c", other)],
              [Edge(0, 1, fixed), Edge(0, 2, fixed)])
    robot = build_normalized_robot(g)
    assert [robot.links[i].node for i in range(3)] == [0, 1, 2]
    target = 0.1 * 5.0  # the last body link
    assert robot.links[0].density == pytest.approx(target / 0.3)
    assert robot.links[1].density == pytest.approx(target / 0.3)
    assert robot.links[2].density == 7.0


# --------------------------------------------------------------------------- §4.1 / §4.2 by hand

CAPS = NodeAttrs(shape=LinkShape.CAPSULE, length=0.1, radius=0.025)


def _node(name, **kw):
    return Node(name, CAPS.replace(**kw) if kw else CAPS)


def test_root_walks_up_first_incoming_edges():
    # node 0 is a leaf; walking up the first incoming edge reaches node 2
    g = Graph([_node("leaf"), _node("mid"), _node("top")],
              [Edge(2, 1, EdgeAttrs(joint_type=JointType.FIXED)),
               Edge(1, 0, EdgeAttrs(joint_type=JointType.FIXED))])
    assert find_root(g) == 2
    robot = build_robot(g)
    assert [link.node for link in robot.links] == [2, 1, 0]
    assert [link.parent for link in robot.links] == [-1, 0, 1]
    assert robot.links[0].joint_type == JointType.FREE


def test_root_takes_the_first_incoming_edge_in_edge_order():
    # node 0 has two parents; the first edge (in edge order) whose head is 0 comes from node 2
    hinge = EdgeAttrs(joint_type=JointType.HINGE)
    g = Graph([_node("x"), _node("p1"), _node("p2")], [Edge(2, 0, hinge), Edge(1, 0, hinge)])
    assert find_root(g) == 2
    g2 = Graph([_node("x"), _node("p1"), _node("p2")], [Edge(1, 0, hinge), Edge(2, 0, hinge)])
    assert find_root(g2) == 1


def test_base_node_is_the_root():
    fixed = EdgeAttrs(joint_type=JointType.FIXED)
    g = Graph([_node("a"), _node("b", base=True), _node("c", base=True)],
              [Edge(0, 1, fixed), Edge(1, 2, fixed)])
    assert find_root(g) == 1  # the first base node, not the top of the chain
    robot = build_robot(g)
    assert [link.node for link in robot.links] == [1, 2]  # node 0 is unreachable from the root


def test_root_of_readme_designs_is_the_front_body(grammar):
    for seq in DESIGNS.values():
        g = grammar.derive(seq)
        root = find_root(g)
        assert not any(e.head == root for e in g.edges)
        assert np.isclose(g.nodes[root].attrs.radius, 0.045)


def test_bfs_duplicates_subtrees_and_xors_mirror():
    q = (0.8, 0.1, 0.2, 0.3)  # not normalised on purpose: stored as given
    axis = (0.3, 0.4, 0.5)
    plain = EdgeAttrs(joint_type=JointType.FIXED, joint_pos=0.5, joint_rot=q, joint_axis=axis)
    mirror = plain.replace(mirror=True)
    hinge = EdgeAttrs(joint_type=JointType.HINGE, joint_rot=q, joint_axis=axis)
    hinge_mirror = hinge.replace(mirror=True)
    # r -> m (plain), r -> m (mirror); m -> k (plain); k -> t (mirror edge)
    g = Graph([_node("r", radius=0.045, length=0.15), _node("m"), _node("k"), _node("t")],
              [Edge(0, 1, plain), Edge(0, 1, mirror), Edge(1, 2, hinge), Edge(2, 3, hinge_mirror)])
    robot = build_robot(g)
    assert [link.node for link in robot.links] == [0, 1, 1, 2, 2, 3, 3]
    assert [link.parent for link in robot.links] == [-1, 0, 0, 1, 2, 3, 4]
    expect_mirror = [False, False, True, False, True, True, False]
    assert [link.mirrored for link in robot.links] == expect_mirror
    qm, am = mirrored(q, axis)
    for link, m in zip(robot.links[1:], expect_mirror[1:]):
        assert link.joint_rot == pytest.approx(qm if m else q)
        assert link.joint_axis == pytest.approx(am if m else axis)
    # the mirrored edge's own joint is mirrored (link 2) and so is everything below it
    # (link 4), until a second mirror cancels it (link 6)
    assert robot.dof == 4
    assert robot.hinge_links == [3, 4, 5, 6]


def test_bfs_order_follows_edge_order():
    fixed = EdgeAttrs(joint_type=JointType.FIXED)
    # edges listed deeper-first: BFS still emits by depth, children in edge order
    g = Graph([_node("r"), _node("a"), _node("b"), _node("c")],
              [Edge(1, 3, fixed), Edge(0, 2, fixed), Edge(0, 1, fixed)])
    robot = build_robot(g)
    assert [link.node for link in robot.links] == [0, 2, 1, 3]
    assert [link.parent for link in robot.links] == [-1, 0, 0, 2]


# --------------------------------------------------------------------------- partial designs


def test_partial_design_after_make_robot(grammar):
    robot = build_normalized_robot(grammar.derive([0]))
    assert len(robot.links) == 3  # head, body, tail; root = head
    assert [link.label for link in robot.links] == ["head", "body", "tail"]
    assert [link.parent for link in robot.links] == [-1, 0, 1]
    for link in robot.links:
        assert link.shape == LinkShape.NONE
        assert (link.length, link.radius, link.density) == (1.0, 0.05, 1.0)  # §1.3 defaults
    for link in robot.links[1:]:
        assert link.joint_type == JointType.NONE
        assert link.joint_pos == 1.0 and link.joint_axis == (0.0, 0.0, 1.0)
    assert robot.dof == 0


def test_initial_graph_builds_one_link(grammar):
    robot = build_normalized_robot(grammar.initial())
    assert len(robot.links) == 1
    assert robot.links[0].shape == LinkShape.NONE and robot.links[0].label == "robot"


def test_partial_design_normalises_only_finished_bodies(grammar):
    # 0 7 1 3 3: two finished body segments (density 3 each) and the tail
    g = grammar.derive([0, 7, 1, 3, 3])
    assert not g.is_terminal
    robot = build_normalized_robot(g)
    shapes = [link.shape for link in robot.links]
    assert shapes.count(LinkShape.CAPSULE) == 2 and shapes.count(LinkShape.NONE) == 1
    for link in robot.links:
        if link.shape == LinkShape.CAPSULE:
            assert link.density == pytest.approx(1.5)  # 0.45 kg over 0.30 m
        else:
            assert link.density == 1.0


def test_partial_design_with_legs_and_nonterminal_edges(grammar):
    g = grammar.derive([0, 1, 2])
    robot = build_normalized_robot(g)
    kinds = {(link.shape, link.joint_type) for link in robot.links}
    assert (LinkShape.NONE, JointType.NONE) in kinds
    # a mirrored mount pair already exists, so nodes < links
    assert len(robot.links) > len(g.nodes)


def test_cycle_raises_robot_build_error():
    fixed = EdgeAttrs(joint_type=JointType.FIXED)
    g = Graph([_node("a"), _node("b")], [Edge(0, 1, fixed), Edge(1, 0, fixed)])
    with pytest.raises(RobotBuildError):
        build_robot(g)


def test_cycle_below_the_root_raises():
    fixed = EdgeAttrs(joint_type=JointType.FIXED)
    g = Graph([_node("r", base=True), _node("a"), _node("b")],
              [Edge(0, 1, fixed), Edge(1, 2, fixed), Edge(2, 1, fixed)])
    with pytest.raises(RobotBuildError):
        build_normalized_robot(g)


def test_empty_graph_raises():
    with pytest.raises(RobotBuildError):
        build_robot(Graph([], []))
