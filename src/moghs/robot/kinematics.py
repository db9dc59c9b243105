"""Forward kinematics and bounds in RoboGrammar's world frame (+y up, +x forward).

These are the analytic poses that the MuJoCo model must reproduce (tests
compare the two). Bullet's convention: the child frame relative to its parent
is the *conjugate* of the stored joint rotation, and link frames sit at link
centres with +x along the link (spec grammar.md §4.3).
"""

from __future__ import annotations

import math

import numpy as np

from moghs.grammar.types import LinkShape, Quat

from .links import Robot

# 180 degrees about +y: the root's +x points to world -x, so the body chain
# trails behind the root and the robot heads toward +x.
SPAWN_QUAT: Quat = (0.0, 0.0, 1.0, 0.0)


def quat_to_mat(q) -> np.ndarray:
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0:
        return np.eye(3)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def mat_to_quat(m: np.ndarray) -> Quat:
    """Rotation matrix to a unit quaternion (w, x, y, z) with w >= 0."""
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    if q[0] < 0:
        q = tuple(-c for c in q)
    return tuple(float(c) for c in q)


def conj(q) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def axis_angle_mat(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    n = np.linalg.norm(a)
    if n == 0 or angle == 0:
        return np.eye(3)
    a = a / n
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def link_frames(robot: Robot, root_pos=(0.0, 0.0, 0.0), root_quat=SPAWN_QUAT,
                angles=None) -> tuple[np.ndarray, np.ndarray]:
    """World centres [N, 3] and rotations [N, 3, 3] of every link.

    ``angles`` gives hinge angles in DOF order (zeros by default).
    """
    n = len(robot.links)
    centres = np.zeros((n, 3))
    rots = np.zeros((n, 3, 3))
    dof_angle = {}
    if angles is not None:
        dof_angle = dict(zip(robot.hinge_links, angles))
    for link in robot.links:
        if link.parent < 0:
            centres[link.index] = root_pos
            rots[link.index] = quat_to_mat(root_quat)
            continue
        p = robot.links[link.parent]
        rp = rots[p.index]
        pivot = centres[p.index] + rp @ np.array([(link.joint_pos - 0.5) * p.length, 0.0, 0.0])
        r = rp @ quat_to_mat(conj(link.joint_rot))
        theta = dof_angle.get(link.index, 0.0)
        if theta:
            r = r @ axis_angle_mat(link.joint_axis, theta)
        rots[link.index] = r
        centres[link.index] = pivot + r @ np.array([link.length / 2.0, 0.0, 0.0])
    return centres, rots


def shape_half_extents(link) -> np.ndarray:
    """Bullet's oriented bounding box of a link shape, in link axes."""
    if link.shape == LinkShape.CYLINDER:
        return np.array([link.length / 2.0, link.radius, link.radius])
    return np.array([link.length / 2.0 + link.radius, link.radius, link.radius])


def world_aabb(robot: Robot, centres: np.ndarray, rots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Union of per-link oriented-box bounds (RoboGrammar's get_robot_world_aabb).

    This is looser than the exact capsule bound for tilted links, by design:
    the spawn height of the original depends on it.
    """
    lower = np.full(3, np.inf)
    upper = np.full(3, -np.inf)
    for link in robot.links:
        half = np.abs(rots[link.index]) @ shape_half_extents(link)
        lower = np.minimum(lower, centres[link.index] - half)
        upper = np.maximum(upper, centres[link.index] + half)
    return lower, upper
