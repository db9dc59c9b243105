"""``presimulate`` against spec grammar.md §4.6 / §8 (presimulate table) and evaluation.md §2.2, §3.4.

- spawn position and oriented-box AABB of the four README designs;
- none of them self-collides; a random complete design that does is found and its
  reported link pairs are pairs the filter allows and that really interpenetrate;
- the filter: a hinge child overlapping its parent is never reported, while a hinge
  child overlapping another member of its parent's rigid cluster is.

Geometry is cross-checked with an independent capsule–capsule distance (segment
distance minus both radii), so the MuJoCo contact query is tested, not trusted.
"""

from __future__ import annotations

import itertools
import random

import numpy as np
import pytest

from moghs.grammar import load_grammar
from moghs.grammar.types import Edge, EdgeAttrs, Graph, JointType, LinkShape, Node, NodeAttrs
from moghs.robot import build_normalized_robot, build_robot, link_frames, presimulate
from conftest import README_DESIGNS

DESIGNS = README_DESIGNS
SPAWN = {
    "Ridged": (-0.12, 0.120923, 0.0),
    "Flat": (-0.12, 0.164225, 0.0),
    "Gap": (-0.12, 0.120923, 0.0),
    "FrozenLake": (-0.12, 0.0451703, 0.0),
}
# §8 presimulate table: x range and z half-width of the AABB
AABB_X = {"Ridged": (-0.42, 0.12), "Flat": (-1.17, 0.12), "Gap": (-0.57, 0.12),
          "FrozenLake": (-0.57, 0.12)}
AABB_Z = {"Ridged": 0.4092, "Flat": 0.2842, "Gap": 0.3842, "FrozenLake": 0.375}
ONE_STEP_DROP = 9.81 / 240.0 ** 2

N_RANDOM = 12  # first N seeded random complete designs searched for a self-colliding one
MAX_STEPS = 80


@pytest.fixture(scope="module")
def grammar():
    return load_grammar("terrestrial")


@pytest.fixture(scope="module")
def robots(grammar):
    return {name: build_normalized_robot(grammar.derive(seq)) for name, seq in DESIGNS.items()}


@pytest.fixture(scope="module")
def presims(robots):
    return {name: presimulate(robot) for name, robot in robots.items()}


# --------------------------------------------------------------------------- geometry helpers


def segment_distance(p1, q1, p2, q2) -> float:
    """Closest distance between segments p1q1 and p2q2 (Ericson, Real-Time Collision Detection)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    eps = 1e-15
    if a <= eps and e <= eps:
        return float(np.linalg.norm(r))
    if a <= eps:
        s, t = 0.0, float(np.clip(f / e, 0.0, 1.0))
    else:
        c = d1 @ r
        if e <= eps:
            s, t = float(np.clip(-c / a, 0.0, 1.0)), 0.0
        else:
            b = d1 @ d2
            denom = a * e - b * b
            s = float(np.clip((b * f - c * e) / denom, 0.0, 1.0)) if denom > eps else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t, s = 0.0, float(np.clip(-c / a, 0.0, 1.0))
            elif t > 1.0:
                t, s = 1.0, float(np.clip((b - c) / a, 0.0, 1.0))
    return float(np.linalg.norm((p1 + d1 * s) - (p2 + d2 * t)))


def capsule_gaps(robot) -> dict[tuple[int, int], float]:
    """Signed distance between every pair of capsules at the spawn pose."""
    centres, rots = link_frames(robot)
    segs = []
    for link in robot.links:
        assert link.shape == LinkShape.CAPSULE
        half = rots[link.index][:, 0] * link.length / 2.0
        segs.append((centres[link.index] - half, centres[link.index] + half, link.radius))
    out = {}
    for i, j in itertools.combinations(range(len(robot.links)), 2):
        (p1, q1, r1), (p2, q2, r2) = segs[i], segs[j]
        out[(i, j)] = segment_distance(p1, q1, p2, q2) - r1 - r2
    return out


def cluster_top(robot, i: int) -> int:
    while robot.links[i].joint_type == JointType.FIXED:
        i = robot.links[i].parent
    return i


def is_excluded(robot, i: int, j: int) -> bool:
    """evaluation.md §3.4."""
    li, lj = robot.links[i], robot.links[j]
    return (cluster_top(robot, i) == cluster_top(robot, j)
            or li.parent == j or lj.parent == i)


def random_design(grammar, seed: int):
    rng = random.Random(seed)
    g = grammar.initial()
    seq = []
    while True:
        options = grammar.applicable(g)
        if not options:
            return seq, g
        if len(seq) >= MAX_STEPS:
            return None, None
        choice = rng.choice(options)
        seq.append(choice)
        g = grammar.apply(g, choice)


def test_segment_distance_helper():
    o = np.zeros(3)
    x = np.array([1.0, 0, 0])
    assert segment_distance(o, x, np.array([0.5, 1, 0]), np.array([0.5, 2, 0])) == pytest.approx(1)
    assert segment_distance(o, x, np.array([2.0, 0, 0]), np.array([3.0, 0, 0])) == pytest.approx(1)
    assert segment_distance(o, x, np.array([0.5, -1, 1]), np.array([0.5, 1, 1])) == pytest.approx(1)
    assert segment_distance(o, x, o, np.array([0, 1.0, 0])) == pytest.approx(0)


# --------------------------------------------------------------------------- §8 table


@pytest.mark.parametrize("name", list(DESIGNS))
def test_spawn_position(presims, name):
    assert np.allclose(presims[name].spawn, SPAWN[name], atol=1e-4), presims[name].spawn
    assert presims[name].spawn[2] == 0.0


@pytest.mark.parametrize("name", list(DESIGNS))
def test_aabb_extents(presims, name):
    pre = presims[name]
    lower, upper = np.array(pre.aabb_lower), np.array(pre.aabb_upper)
    assert lower[0] == pytest.approx(AABB_X[name][0], abs=1e-3)
    assert upper[0] == pytest.approx(AABB_X[name][1], abs=1e-3)
    assert lower[2] == pytest.approx(-AABB_Z[name], abs=1e-3)
    assert upper[2] == pytest.approx(AABB_Z[name], abs=1e-3)
    # spawn = (-upper.x, -lower.y + g·dt², 0)
    assert pre.spawn[0] == pytest.approx(-upper[0], abs=1e-12)
    assert pre.spawn[1] == pytest.approx(-lower[1] + ONE_STEP_DROP, abs=1e-12)


def test_ridged_aabb_y_after_one_step(presims):
    """§8 lists Ridged's bounds after the one-step drop: y from −0.1209 to 0.1206."""
    pre = presims["Ridged"]
    assert pre.aabb_lower[1] - ONE_STEP_DROP == pytest.approx(-0.1209, abs=1e-4)
    assert pre.aabb_upper[1] - ONE_STEP_DROP == pytest.approx(0.1206, abs=1e-4)


def test_frozenlake_is_flat(presims):
    pre = presims["FrozenLake"]
    assert pre.aabb_lower[1] == pytest.approx(-0.045, abs=1e-12)
    assert pre.aabb_upper[1] == pytest.approx(0.045, abs=1e-12)


@pytest.mark.parametrize("name", list(DESIGNS))
def test_readme_designs_do_not_self_collide(robots, presims, name):
    pre = presims[name]
    assert pre.self_collision is False
    assert pre.colliding_links == ()
    # independently: every pair the filter allows is apart
    robot = robots[name]
    for (i, j), gap in capsule_gaps(robot).items():
        if not is_excluded(robot, i, j):
            assert gap > 0.0, (name, i, j, gap)


@pytest.mark.parametrize("name", list(DESIGNS))
def test_hinge_child_touching_parent_is_not_reported(robots, presims, name):
    """Every hinge child overlaps its parent at the shared pivot, yet none is reported."""
    robot = robots[name]
    gaps = capsule_gaps(robot)
    hinge_pairs = [(link.parent, link.index) for link in robot.links if link.is_hinge]
    assert hinge_pairs
    for pair in hinge_pairs:
        assert gaps[pair] < -0.01, pair  # clearly interpenetrating
        assert pair not in presims[name].colliding_links


# --------------------------------------------------------------------------- hand-made filter cases


def _cap(name, length, radius=0.025):
    return Node(name, NodeAttrs(shape=LinkShape.CAPSULE, length=length, radius=radius))


FOLD_BACK = (0.0, 0.0, 0.0, 1.0)  # 180° about z: the child lies back along its parent


def test_folded_hinge_child_on_parent_is_not_a_collision():
    # R -hinge, folded back-> A: A lies on top of R for its whole length
    g = Graph([_cap("R", 0.2), _cap("A", 0.2)],
              [Edge(0, 1, EdgeAttrs(joint_type=JointType.HINGE, joint_rot=FOLD_BACK))])
    robot = build_robot(g)
    assert capsule_gaps(robot)[(0, 1)] < -0.04
    pre = presimulate(robot)
    assert not pre.self_collision and pre.colliding_links == ()


def test_folded_fixed_child_is_not_a_collision():
    g = Graph([_cap("R", 0.2), _cap("A", 0.2), _cap("B", 0.2)],
              [Edge(0, 1, EdgeAttrs(joint_type=JointType.FIXED, joint_rot=FOLD_BACK)),
               Edge(1, 2, EdgeAttrs(joint_type=JointType.FIXED, joint_rot=FOLD_BACK))])
    robot = build_robot(g)
    assert capsule_gaps(robot)[(0, 2)] < -0.04  # R and B overlap: same rigid cluster
    assert not presimulate(robot).self_collision


def test_hinge_child_against_parents_cluster_is_reported():
    # R -fixed-> A -hinge, folded back over A and R-> B
    g = Graph([_cap("R", 0.15), _cap("A", 0.15), _cap("B", 0.3)],
              [Edge(0, 1, EdgeAttrs(joint_type=JointType.FIXED)),
               Edge(1, 2, EdgeAttrs(joint_type=JointType.HINGE, joint_rot=FOLD_BACK))])
    robot = build_robot(g)
    gaps = capsule_gaps(robot)
    assert gaps[(0, 2)] < -0.04 and gaps[(1, 2)] < -0.04
    pre = presimulate(robot)
    assert pre.self_collision
    assert pre.colliding_links == ((0, 2),)  # B–A is parent–child, R–A one cluster


def test_hinge_grandchild_against_grandparent_is_reported():
    # R -hinge-> A -hinge, folded-> B: B vs R is neither parent-child nor one cluster
    g = Graph([_cap("R", 0.15), _cap("A", 0.15), _cap("B", 0.3)],
              [Edge(0, 1, EdgeAttrs(joint_type=JointType.HINGE)),
               Edge(1, 2, EdgeAttrs(joint_type=JointType.HINGE, joint_rot=FOLD_BACK))])
    pre = presimulate(build_robot(g))
    assert pre.colliding_links == ((0, 2),)


def test_siblings_can_collide():
    # two hinge children of R at its centre, one pointing along the other
    g = Graph([_cap("R", 0.2), _cap("A", 0.2), _cap("B", 0.2)],
              [Edge(0, 1, EdgeAttrs(joint_type=JointType.HINGE, joint_pos=0.5)),
               Edge(0, 2, EdgeAttrs(joint_type=JointType.HINGE, joint_pos=0.5))])
    pre = presimulate(build_robot(g))
    assert pre.colliding_links == ((1, 2),)


# --------------------------------------------------------------------------- random designs


@pytest.fixture(scope="module")
def random_designs(grammar):
    out = []
    for seed in range(N_RANDOM):
        seq, g = random_design(grammar, seed)
        if seq is None:
            continue
        assert g.is_terminal
        robot = build_normalized_robot(g)
        out.append((seed, seq, robot, presimulate(robot)))
    return out


def test_some_random_design_self_collides(random_designs):
    colliding = [d for d in random_designs if d[3].self_collision]
    assert colliding, f"none of the first {N_RANDOM} random designs self-collides"
    assert any(not d[3].self_collision for d in random_designs)


def test_reported_pairs_are_allowed_and_really_penetrate(random_designs):
    checked = 0
    for seed, seq, robot, pre in random_designs:
        assert pre.self_collision == bool(pre.colliding_links)
        gaps = capsule_gaps(robot)
        for i, j in pre.colliding_links:
            assert i < j
            assert not is_excluded(robot, i, j), (seed, seq, i, j)
            assert robot.links[j].parent != i and robot.links[i].parent != j
            assert cluster_top(robot, i) != cluster_top(robot, j)
            assert gaps[(i, j)] < 1e-9, (seed, i, j, gaps[(i, j)])
            checked += 1
        # and nothing the filter allows that penetrates is missed
        missed = [p for p, gap in gaps.items()
                  if gap < -1e-6 and not is_excluded(robot, *p) and p not in pre.colliding_links]
        assert not missed, (seed, seq, missed)
    assert checked > 0


def test_inspect_reports_colliding_design(grammar, random_designs):
    from moghs.robot.inspect import inspect_design
    seed, seq, robot, pre = next(d for d in random_designs if d[3].self_collision)
    info = inspect_design(grammar, seq)
    assert info["self_collision"] is True
    assert [tuple(p) for p in info["colliding_links"]] == list(pre.colliding_links)
