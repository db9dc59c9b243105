"""Forward kinematics against spec grammar.md §4.3 / §8.3, and MuJoCo against the analytic frames.

``link_frames`` is the analytic reference (Bullet's conventions); the compiled MuJoCo
model must put every link at the same pose, at zero and at random hinge angles
(evaluation.md §2.1, §10.1, §10.4 item 2: joints addressed through ``jnt_qposadr``).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from moghs.grammar import load_grammar
from moghs.robot import SPAWN_QUAT, build_normalized_robot, compile_robot, link_frames, world_aabb
from moghs.robot.kinematics import quat_to_mat
from moghs.robot.mjcf import geom_world_frames
from conftest import README_DESIGNS

DESIGNS = README_DESIGNS


@pytest.fixture(scope="module")
def robots():
    grammar = load_grammar("terrestrial")
    return {name: build_normalized_robot(grammar.derive(seq)) for name, seq in DESIGNS.items()}


# --------------------------------------------------------------------------- §8.3 Ridged

# (link index, centre, x-axis); §8.3 lists the mounts, swing links (0.15), backwards-lift
# and acute-lift links of both legs of S1 (the unmirrored one first: world -z).
RIDGED_POSES = [
    (0, (0, 0, 0), (-1, 0, 0)),
    (1, (-0.15, 0, 0), None),
    (2, (0, 0, -0.05), (0, 0, -1)),
    (3, (0, 0, 0.05), (0, 0, 1)),
    (5, (0, 0, -0.175), (0, 0, -1)),
    (6, (0, 0, 0.175), (0, 0, 1)),
    (9, (0, 0.0433, -0.275), (0, 0.866, -0.5)),
    (10, (0, 0.0433, 0.275), (0, 0.866, 0.5)),
    (13, (0, 0.0217, -0.3375), (0, -0.866, -0.5)),
    (14, (0, 0.0217, 0.3375), (0, -0.866, 0.5)),
]


def test_ridged_link_lengths_match_the_poses(robots):
    robot = robots["Ridged"]
    assert [robot.links[i].length for i in (5, 9, 13)] == pytest.approx([0.15, 0.10, 0.15])


@pytest.mark.parametrize("index,centre,xaxis", RIDGED_POSES)
def test_ridged_poses_section_8_3(robots, index, centre, xaxis):
    centres, rots = link_frames(robots["Ridged"])
    assert np.allclose(centres[index], centre, atol=1e-4), centres[index]
    if xaxis is not None:
        assert np.allclose(rots[index][:, 0], xaxis, atol=1e-4), rots[index][:, 0]


def test_ridged_poses_exact_values(robots):
    """The §8.3 numbers are rounded; the exact ones follow from 60° tilts."""
    centres, rots = link_frames(robots["Ridged"])
    h = math.sqrt(3.0) / 2.0
    assert np.allclose(centres[9], (0, 0.05 * h, -0.275), atol=1e-12)
    assert np.allclose(centres[13], (0, 0.1 * h - 0.075 * h, -0.3375), atol=1e-12)
    assert np.allclose(rots[13][:, 0], (0, -h, -0.5), atol=1e-12)


def test_root_frame_is_spawn_rotation(robots):
    centres, rots = link_frames(robots["Ridged"])
    assert np.allclose(rots[0], np.diag([-1.0, 1.0, -1.0]), atol=1e-12)
    assert np.allclose(quat_to_mat(SPAWN_QUAT), np.diag([-1.0, 1.0, -1.0]), atol=1e-12)


@pytest.mark.parametrize("name", list(DESIGNS))
def test_frames_are_rotations_and_chain_lengths_hold(robots, name):
    robot = robots[name]
    centres, rots = link_frames(robot)
    for link in robot.links:
        r = rots[link.index]
        assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
        if link.parent < 0:
            continue
        p = robot.links[link.parent]
        pivot_from_parent = centres[p.index] + rots[p.index][:, 0] * (link.joint_pos - 0.5) * p.length
        pivot_from_child = centres[link.index] - rots[link.index][:, 0] * link.length / 2.0
        assert np.allclose(pivot_from_parent, pivot_from_child, atol=1e-12)


def test_root_pose_is_applied(robots):
    robot = robots["FrozenLake"]
    base_c, base_r = link_frames(robot, root_quat=(1.0, 0.0, 0.0, 0.0))
    pos = np.array([0.3, -0.2, 1.5])
    c, r = link_frames(robot, root_pos=pos, root_quat=(1.0, 0.0, 0.0, 0.0))
    assert np.allclose(c, base_c + pos, atol=1e-12)
    assert np.allclose(r, base_r, atol=1e-12)


def test_hinge_angle_rotates_about_child_axis(robots):
    """A θ on the first DOF rotates the child and its subtree about the hinge axis."""
    robot = robots["Ridged"]
    j = robot.hinge_links[0]  # link 1: lift (0,0,1) between S1 and S2
    assert j == 1
    theta = 0.3
    c0, r0 = link_frames(robot)
    angles = np.zeros(robot.dof)
    angles[0] = theta
    c1, r1 = link_frames(robot, angles=angles)
    axis_world = r0[j] @ np.array(robot.links[j].joint_axis)
    pivot = c0[0] + r0[0][:, 0] * 0.5 * robot.links[0].length
    k = np.array([[0, -axis_world[2], axis_world[1]], [axis_world[2], 0, -axis_world[0]],
                  [-axis_world[1], axis_world[0], 0]])
    rot = np.eye(3) + math.sin(theta) * k + (1 - math.cos(theta)) * (k @ k)
    subtree = {1, 4, 7, 8, 11, 12, 15, 16}  # S2, S3 and S3's legs
    for i in range(len(robot.links)):
        if i in subtree:
            assert np.allclose(c1[i], pivot + rot @ (c0[i] - pivot), atol=1e-12), i
            assert np.allclose(r1[i], rot @ r0[i], atol=1e-12), i
        else:
            assert np.allclose(c1[i], c0[i], atol=1e-15) and np.allclose(r1[i], r0[i]), i


def test_mirror_reflects_through_parent_z_plane(robots):
    """§4.3: at zero angles a mirrored leg is the plain one reflected through z = 0 of the body."""
    robot = robots["FrozenLake"]
    centres, rots = link_frames(robot, root_quat=(1.0, 0.0, 0.0, 0.0))
    reflect = np.diag([1.0, 1.0, -1.0])
    for plain, copy in [(2, 3), (5, 6), (8, 9), (10, 11), (12, 13)]:
        assert np.allclose(centres[copy], reflect @ centres[plain], atol=1e-12)
        assert np.allclose(rots[copy][:, 0], reflect @ rots[plain][:, 0], atol=1e-12)


def test_world_aabb_of_single_segment():
    grammar = load_grammar("terrestrial")
    robot = build_normalized_robot(grammar.derive([0, 7, 6, 3]))
    centres, rots = link_frames(robot)
    lower, upper = world_aabb(robot, centres, rots)
    assert np.allclose(lower, (-0.12, -0.045, -0.045), atol=1e-12)
    assert np.allclose(upper, (0.12, 0.045, 0.045), atol=1e-12)


# --------------------------------------------------------------------------- MuJoCo vs analytic


def _mujoco_frames(robot, angles=None, pos=(0.0, 0.0, 0.0), quat=SPAWN_QUAT):
    model, names = compile_robot(robot, pos=pos, quat=quat)
    data = mujoco.MjData(model)
    assert len(names.joints) == robot.dof
    if angles is not None:
        for name, angle in zip(names.joints, angles):
            j = model.joint(name).id
            data.qpos[model.jnt_qposadr[j]] = angle
    mujoco.mj_forward(model, data)
    c, r = geom_world_frames(model, data, names)
    return model, data, names, c, r


@pytest.mark.parametrize("name", list(DESIGNS))
def test_joint_names_follow_dof_order(robots, name):
    robot = robots[name]
    model, names = compile_robot(robot)
    assert len(names.bodies) == len(names.geoms) == len(robot.links)
    assert len(names.joints) == robot.dof
    for k, link_i in enumerate(robot.hinge_links):
        j = model.joint(names.joints[k]).id
        assert model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
        assert model.jnt_bodyid[j] == model.body(names.bodies[link_i]).id
    for link in robot.links[1:]:
        b = model.body(names.bodies[link.index]).id
        assert model.body_parentid[b] == model.body(names.bodies[link.parent]).id
    # a free root, and one hinge per DOF
    assert model.njnt == robot.dof + 1 and model.nq == robot.dof + 7 and model.nv == robot.dof + 6


@pytest.mark.parametrize("name", list(DESIGNS))
def test_mujoco_matches_analytic_at_zero(robots, name):
    robot = robots[name]
    centres, rots = link_frames(robot)
    _, _, _, c, r = _mujoco_frames(robot)
    assert np.abs(c - centres).max() < 1e-9
    assert np.abs(r - rots).max() < 1e-9


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("name", list(DESIGNS))
def test_mujoco_matches_analytic_at_random_angles(robots, name, seed):
    robot = robots[name]
    rng = np.random.default_rng(seed)
    angles = rng.uniform(-2.5, 2.5, size=robot.dof)
    angles[np.abs(angles) < 0.05] = 0.5  # all nonzero
    centres, rots = link_frames(robot, angles=angles)
    model, data, names, c, r = _mujoco_frames(robot, angles=angles)
    assert np.abs(c - centres).max() < 1e-9
    assert np.abs(r - rots).max() < 1e-9
    # hinge axes (world) and pivots agree as well
    for k, link_i in enumerate(robot.hinge_links):
        link = robot.links[link_i]
        j = model.joint(names.joints[k]).id
        axis = rots[link_i] @ np.array(link.joint_axis, dtype=float)
        axis /= np.linalg.norm(axis)
        assert np.allclose(data.xaxis[j], axis, atol=1e-9)
        pivot = centres[link_i] - rots[link_i][:, 0] * link.length / 2.0
        assert np.allclose(data.xanchor[j], pivot, atol=1e-9)


@pytest.mark.parametrize("name", ["Ridged", "Gap"])
def test_mujoco_matches_analytic_with_root_pose(robots, name):
    robot = robots[name]
    rng = np.random.default_rng(7)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    pos = (0.4, 0.7, -0.3)
    angles = rng.uniform(-1.0, 1.0, size=robot.dof)
    centres, rots = link_frames(robot, root_pos=pos, root_quat=tuple(q), angles=angles)
    _, _, _, c, r = _mujoco_frames(robot, angles=angles, pos=pos, quat=tuple(q))
    assert np.abs(c - centres).max() < 1e-9
    assert np.abs(r - rots).max() < 1e-9


def test_mujoco_dof_order_is_not_body_order(robots):
    """MuJoCo orders bodies depth-first; DOF order must still be link order (§10.4 item 2).

    Setting only the k-th DOF must move exactly the subtree of ``hinge_links[k]``.
    """
    robot = robots["FrozenLake"]
    _, base_r = link_frames(robot)
    children = robot.children()
    for k, link_i in enumerate(robot.hinge_links):
        angles = np.zeros(robot.dof)
        angles[k] = 0.7
        _, _, _, _, r = _mujoco_frames(robot, angles=angles)
        subtree, stack = set(), [link_i]
        while stack:
            i = stack.pop()
            subtree.add(i)
            stack.extend(children[i])
        # every link below the hinge turns (centres on a roll axis stay put, so compare frames)
        moved = {i for i in range(len(robot.links)) if np.abs(r[i] - base_r[i]).max() > 1e-9}
        assert moved == subtree, (k, link_i, moved)
