"""Per-physics-step rewards, vectorised over batches of rollout states.

Each function takes states [B, T, nstate] (post-step) and, where it needs
per-link geometry, link sensors [B, T, 6 * links] (post-step: centre and
long axis of every link) and returns rewards [B, T]. No Python loop runs per
step or per sample: these are evaluated on every one of the millions of
planner steps.
"""

from __future__ import annotations

import numpy as np

from moghs.grammar.types import LinkShape
from moghs.sim.world import World


def root_axes(world: World, states: np.ndarray):
    """Root local x axis (d), local y axis (u) in world frame, and the rotation's
    second row (to turn body-frame angular velocity into world y)."""
    q = world.root_qpos(states)[..., 3:7]
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    n2 = w * w + x * x + y * y + z * z
    s = 2.0 / np.where(n2 > 0, n2, 1.0)
    d = np.stack([1 - s * (y * y + z * z), s * (x * y + w * z), s * (x * z - w * y)], axis=-1)
    u = np.stack([s * (x * y - w * z), 1 - s * (x * x + z * z), s * (y * z + w * x)], axis=-1)
    row_y = np.stack([s * (x * y + w * z), 1 - s * (x * x + z * z), s * (y * z - w * x)], axis=-1)
    return d, u, row_y


def dot_product_reward(world: World, states: np.ndarray, w_dir, w_up, w_vel) -> np.ndarray:
    """RoboGrammar's DotProductObjective: w_dir·x_axis + w_up·y_axis + w_vel·v (power 0)."""
    d, u, _ = root_axes(world, states)
    v = world.root_qvel(states)[..., 0:3]
    return d @ np.asarray(w_dir, float) + u @ np.asarray(w_up, float) + v @ np.asarray(w_vel, float)


def spin_rate(world: World, states: np.ndarray) -> np.ndarray:
    """Root angular velocity about world +y (counter-clockwise seen from above)."""
    _, _, row_y = root_axes(world, states)
    omega_body = world.root_qvel(states)[..., 3:6]
    return np.einsum("...i,...i->...", row_y, omega_body)


class LinkExtent:
    """Lowest and highest points of all link shapes, from link sensors."""

    def __init__(self, world: World):
        links = world.robot.links
        self.half = np.array([l.length / 2.0 for l in links])
        self.radius = np.array([l.radius for l in links])
        self.cylinder = np.array([l.shape == LinkShape.CYLINDER for l in links])

    def _parts(self, sensors: np.ndarray):
        s = sensors.reshape(*sensors.shape[:-1], -1, 6)
        cy, ay = s[..., 1], np.abs(s[..., 4])
        radial = np.where(self.cylinder, self.radius * np.sqrt(np.clip(1 - ay * ay, 0, 1)), self.radius)
        return cy, ay * self.half + radial

    def lowest(self, sensors: np.ndarray) -> np.ndarray:
        cy, reach = self._parts(sensors)
        return (cy - reach).min(axis=-1)

    def highest(self, sensors: np.ndarray) -> np.ndarray:
        cy, reach = self._parts(sensors)
        return (cy + reach).max(axis=-1)
