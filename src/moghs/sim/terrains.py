"""RoboGrammar's terrains as plain data, and their translation into MuJoCo.

A terrain is described once, independently of the engine, so that its seeded
layout can be unit-tested against the numbers of spec evaluation.md §7 without
building a model. Every builder repeats the draws of
``numpy.random.RandomState(seed)`` in the original order. Two facts of the
original matter for that order (§7):

* Layout that the task computes in ``__init__`` and layout that it draws in
  ``add_terrain`` come from two *separate* generators seeded alike. Draws made
  in ``add_terrain`` therefore start the sequence again, so e.g. the Gap
  platform heights reuse the standard normals of the gap-centre jitter.
* Within one generator, vectorised draws (``size=n``) and n scalar draws give
  the same numbers, so only the order of the draws matters.

The world is y-up (§1): the caller sets gravity (0, -9.81, 0) and dt = 1/240.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import mujoco
import numpy as np

from moghs.errors import MoghsError

Vec3 = tuple[float, float, float]

PROP_FRICTION = 0.5  # what every task passes for its boxes (§7)
FROZEN_FRICTION = 0.05
MAX_COMBINED_FRICTION = 10.0  # Bullet clamps the friction product (§3.2)
HFIELD_BASE = 0.1  # depth of the solid below the lowest hfield value (§10.3)
HFIELD_NAME = "terrain_hfield"
HFIELD_GEOM_NAME = "terrain_heightfield"
# Turns hfield local z (MuJoCo's built-in "up") into world +y, local y into world -z.
HFIELD_QUAT = (np.cos(np.pi / 4), -np.sin(np.pi / 4), 0.0, 0.0)
TERRAIN_RGBA = (0.55, 0.55, 0.5, 1.0)


def _vec3(values, what: str) -> Vec3:
    out = tuple(float(v) for v in values)
    if len(out) != 3 or not all(np.isfinite(out)):
        raise ValueError(f"{what} must be 3 finite numbers, got {values!r}")
    return out


@dataclass(frozen=True)
class BoxProp:
    """A box spanning pos ± half_extents; density 0 means static (infinite mass), as in Bullet."""

    half_extents: Vec3
    pos: Vec3
    friction: float = 0.9
    density: float = 0.0

    def __post_init__(self):
        # Normalise numpy scalars to floats so terrains compare and print cleanly.
        object.__setattr__(self, "half_extents", _vec3(self.half_extents, "half_extents"))
        object.__setattr__(self, "pos", _vec3(self.pos, "pos"))
        object.__setattr__(self, "friction", float(self.friction))
        object.__setattr__(self, "density", float(self.density))
        if min(self.half_extents) <= 0.0:
            raise ValueError(f"box half extents must be positive, got {self.half_extents}")
        if self.friction < 0.0 or self.density < 0.0:
            raise ValueError("friction and density must be non-negative")

    @property
    def mass(self) -> float:
        hx, hy, hz = self.half_extents
        return 8.0 * hx * hy * hz * self.density

    @property
    def inertia(self) -> Vec3:
        """Solid-box principal inertia, because Bullet uses it and MuJoCo must not guess."""
        hx, hy, hz = self.half_extents
        m = self.mass
        return (m * (hy * hy + hz * hz) / 3.0,
                m * (hx * hx + hz * hz) / 3.0,
                m * (hx * hx + hy * hy) / 3.0)


@dataclass(frozen=True, eq=False)
class HeightfieldProp:
    """A static grid of raw heights filling pos ± half_extents (§3.3).

    ``heights[a, b]`` is the grid point at x index a and z index b. Values are
    *not* normalised: 0 sits at pos_y - h_y and 1 at pos_y + h_y. Values must
    stay in [0, 1] because MuJoCo bounds an hfield by its size.
    """

    half_extents: Vec3
    pos: Vec3
    heights: np.ndarray = field(repr=False)
    friction: float = 0.9

    def __post_init__(self):
        object.__setattr__(self, "half_extents", _vec3(self.half_extents, "half_extents"))
        object.__setattr__(self, "pos", _vec3(self.pos, "pos"))
        object.__setattr__(self, "friction", float(self.friction))
        heights = np.array(self.heights, dtype=np.float64)  # private copy
        if heights.ndim != 2 or min(heights.shape) < 2:
            raise ValueError(f"heights must be an nr x nc grid with nr, nc >= 2, got {heights.shape}")
        if not np.all(np.isfinite(heights)) or heights.min() < 0.0 or heights.max() > 1.0:
            raise ValueError("heights must be finite and within [0, 1]")
        if min(self.half_extents) <= 0.0 or self.friction < 0.0:
            raise ValueError("half extents must be positive and friction non-negative")
        heights.setflags(write=False)
        object.__setattr__(self, "heights", heights)

    def _key(self):
        return (self.half_extents, self.pos, self.friction, self.heights.shape,
                self.heights.tobytes())

    def __eq__(self, other):
        if not isinstance(other, HeightfieldProp):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self):
        return hash(self._key())

    def grid_point(self, a: int, b: int) -> Vec3:
        """World point of grid node (a, b) per §3.3; the reference for the MuJoCo mapping."""
        nr, nc = self.heights.shape
        (hx, hy, hz), (px, py, pz) = self.half_extents, self.pos
        return (px + (2.0 * a / (nr - 1) - 1.0) * hx,
                py + (self.heights[a, b] - 0.5) * 2.0 * hy,
                pz + (2.0 * b / (nc - 1) - 1.0) * hz)


@dataclass(frozen=True)
class Terrain:
    """Everything a task adds to the world before the robot; boxes keep the original add order."""

    name: str
    boxes: tuple[BoxProp, ...]
    heightfield: HeightfieldProp | None = None


class UnknownTerrainError(MoghsError, KeyError, ValueError):
    """A terrain name not in :data:`TERRAINS`; a KeyError for dict-like use, a ValueError for CLIs."""

    def __init__(self, name: str, known):
        self.name = name
        self.known = tuple(known)
        super().__init__(f"unknown terrain {name!r}; known terrains: {', '.join(self.known)}")

    def __str__(self):  # KeyError would repr() the message
        return str(self.args[0])


# ---------------------------------------------------------------------------
# Builders, one per RoboGrammar task (§7)
# ---------------------------------------------------------------------------

def _floor(friction: float = PROP_FRICTION) -> BoxProp:
    return BoxProp((20.0, 1.0, 10.0), (0.0, -1.0, 0.0), friction)


def _tiles(x_min: float, x_max: float, lo: np.ndarray, hi: np.ndarray):
    """Centres and half widths of the platforms between cuts: [x_min, lo0], [hi0, lo1], ..., [hi_n, x_max]."""
    starts = np.concatenate(([x_min], hi))
    ends = np.concatenate((lo, [x_max]))
    return 0.5 * (starts + ends), 0.5 * (ends - starts)


def _platform(half_width: float, half_height: float, x: float, y: float) -> BoxProp | None:
    # Overlapping cuts (possible for unlucky seeds, never for seed 0) leave no
    # platform; the draws are still consumed so later platforms do not shift.
    if half_width <= 0.0:
        return None
    return BoxProp((half_width, half_height, 10.0), (x, y, 0.0), PROP_FRICTION)


def _kept(props) -> tuple[BoxProp, ...]:
    return tuple(p for p in props if p is not None)


def flat(seed: int = 0) -> Terrain:
    return Terrain("flat", (BoxProp((40.0, 1.0, 10.0), (0.0, -1.0, 0.0), PROP_FRICTION),))


def frozen(seed: int = 0) -> Terrain:
    return Terrain("frozen", (_floor(FROZEN_FRICTION),))


def ridged(seed: int = 0) -> Terrain:
    rng = np.random.RandomState(seed)
    bumps = [BoxProp((0.1, 0.2, 10.0), (rng.normal(0.5, 0.1) + i, -0.2 + 0.02 * (i + 1), 0.0),
                     PROP_FRICTION) for i in range(20)]
    return Terrain("ridged", (_floor(), *bumps))


def new_ridged(seed: int = 0) -> Terrain:
    rng = np.random.RandomState(seed)
    bumps = []
    for i in range(20):
        # Draw order per bump: x first, then the top (the original evaluates the
        # position list left to right). §7 gives no seed-0 values to check this.
        x = rng.normal(0.5, 0.05) + i
        top = rng.uniform(0.06, min(0.20, 0.09 * (i + 1)))
        bumps.append(BoxProp((0.1, 0.2, 10.0), (x, -0.2 + top, 0.0), PROP_FRICTION))
    return Terrain("new_ridged", (_floor(), *bumps))


def new_ridged2(seed: int = 0) -> Terrain:
    rng = np.random.RandomState(seed)
    tops = [0.06, 0.12] + [0.18] * 18
    bumps = [BoxProp((0.1, 0.2, 10.0), (rng.normal(0.5, 0.05) + i, -0.2 + top, 0.0), PROP_FRICTION)
             for i, top in enumerate(tops)]
    return Terrain("new_ridged2", (_floor(), *bumps))


def gap(seed: int = 0) -> Terrain:
    rng = np.random.RandomState(seed)
    centres = np.arange(0.5, 20.0, 1.0)
    centres = centres + rng.normal(0.0, 0.1, size=centres.shape)
    widths = np.linspace(0.1, 0.5, num=len(centres))
    xs, hws = _tiles(-20.0, 20.0, centres - 0.5 * widths, centres + 0.5 * widths)
    # Heights are drawn in add_terrain from a fresh generator (§7), so platform
    # i is offset by 0.01 * i * z_i with z_i the i-th normal of the centre jitter.
    rng = np.random.RandomState(seed)
    platforms = [_platform(hw, 1.0, x, -1.0 + rng.normal(0.0, 0.01 * i))
                 for i, (x, hw) in enumerate(zip(xs, hws))]
    pit = BoxProp((20.0, 1.0, 10.0), (0.0, -2.0, 0.0), PROP_FRICTION)
    return Terrain("gap", (*_kept(platforms), pit))


def new_gap(seed: int = 0) -> Terrain:
    rng = np.random.RandomState(seed)
    centres = np.arange(0.5, 20.0, 0.7)
    centres = centres + rng.normal(0.0, 0.05, size=centres.shape)
    # Same generator, after all centres: widths grow with i, one draw per gap.
    widths = np.array([rng.uniform(min(0.06 * (i + 1), 0.2), min(0.12 * (i + 1), 0.4))
                       for i in range(len(centres))])
    xs, hws = _tiles(-20.0, 20.0, centres - 0.5 * widths, centres + 0.5 * widths)
    platforms = [_platform(hw, 1.0, x, -1.0) for x, hw in zip(xs, hws)]
    pit = BoxProp((20.0, 1.0, 10.0), (0.0, -2.0, 0.0), PROP_FRICTION)
    return Terrain("new_gap", (*_kept(platforms), pit))


def stepped(seed: int = 0) -> Terrain:
    rng = np.random.RandomState(seed)
    edges = np.arange(0.0, 20.0, 0.5)
    edges = edges + rng.normal(0.0, 0.1, size=edges.shape)
    xs, hws = _tiles(-20.0, 20.0, edges, edges)
    # The random walk is drawn in add_terrain from a fresh generator (§7): the
    # step after platform i is min(0.015 i, 0.1) * z_i, z_i as in the edge jitter.
    rng = np.random.RandomState(seed)
    y, platforms = -1.0, []
    for i, (x, hw) in enumerate(zip(xs, hws)):
        platforms.append(_platform(hw, 1.0, x, y))
        y += rng.normal(0.0, min(0.015 * i, 0.1))
    return Terrain("stepped", _kept(platforms))


def _regular_steps():
    edges = np.arange(0.0, 20.0, 0.3)
    return _tiles(-20.0, 20.0, edges, edges)


def _new_stepped(name: str, rise: float) -> Terrain:
    xs, hws = _regular_steps()
    # The 0.5 m shift of every centre is in the original: the first step edge is at x = 0.5.
    platforms = [_platform(hw, 5.0, 0.5 + x, -5.0 + rise * i) for i, (x, hw) in enumerate(zip(xs, hws))]
    return Terrain(name, _kept(platforms))


def new_stepped1(seed: int = 0) -> Terrain:
    return _new_stepped("new_stepped1", 0.07)


def new_stepped2(seed: int = 0) -> Terrain:
    return _new_stepped("new_stepped2", 0.05)


def new_stepped4(seed: int = 0) -> Terrain:
    return _new_stepped("new_stepped4", 0.10)


def new_stepped3(seed: int = 0) -> Terrain:
    xs, hws = _regular_steps()
    rng = np.random.RandomState(seed)
    y, platforms = -5.0, []
    for i, (x, hw) in enumerate(zip(xs, hws)):
        platforms.append(_platform(hw, 5.0, x, y))
        y += rng.uniform(0.0, min(0.02 * i, 0.1))  # i = 0 still consumes a draw
    return Terrain("new_stepped3", _kept(platforms))


def _corridor() -> tuple[BoxProp, ...]:
    side = (20.0, 0.5, 0.05)
    return (_floor(), BoxProp(side, (0.0, 0.0, 1.0), PROP_FRICTION),
            BoxProp(side, (0.0, 0.0, -1.0), PROP_FRICTION))


def wall(seed: int = 0) -> Terrain:
    rng = np.random.RandomState(seed)
    walls = []
    for i in range(10):
        x = rng.normal(2.0 * i + 0.5, 0.1)  # x before z for each wall (§7)
        z = rng.normal(i % 2 - 0.5, 0.1)
        walls.append(BoxProp((0.05, 0.5, 0.25), (x, 0.0, z), PROP_FRICTION))
    return Terrain("wall", (*_corridor(), *walls))


def new_wall(seed: int = 0) -> Terrain:
    walls = [BoxProp((0.05, 0.5, 0.45), (1.5 * i + 0.5, 0.0, i % 2 - 0.5), PROP_FRICTION)
             for i in range(10)]
    return Terrain("new_wall", (*_corridor(), *walls))


def hill(seed: int = 0) -> Terrain:
    rng = np.random.RandomState(seed)
    heights = np.clip(rng.normal(0.5, 0.125, size=(97, 33)), 0.0, 1.0)
    field_ = HeightfieldProp((30.0, 0.25, 10.0), (20.0, -0.25, 0.0), heights, PROP_FRICTION)
    return Terrain("hill", (), field_)


TERRAINS: dict[str, Callable[[int], Terrain]] = {
    "flat": flat,
    "ridged": ridged,
    "gap": gap,
    "stepped": stepped,
    "wall": wall,
    "frozen": frozen,
    "hill": hill,
    "new_ridged": new_ridged,
    "new_ridged2": new_ridged2,
    "new_gap": new_gap,
    "new_stepped1": new_stepped1,
    "new_stepped2": new_stepped2,
    "new_stepped3": new_stepped3,
    "new_stepped4": new_stepped4,
    "new_wall": new_wall,
}


def make_terrain(name: str, seed: int = 0) -> Terrain:
    try:
        builder = TERRAINS[name]
    except KeyError:
        raise UnknownTerrainError(name, TERRAINS) from None
    return builder(seed)


# ---------------------------------------------------------------------------
# MuJoCo translation (§10.1, §10.3)
# ---------------------------------------------------------------------------

def combined_friction(link_friction: float, prop_friction: float) -> float:
    """Bullet multiplies the two coefficients; MuJoCo would take the max, hence priority=1 (§3.2, §10.4)."""
    return min(link_friction * prop_friction, MAX_COMBINED_FRICTION)


def _contact_attrs(link_friction: float, prop_friction: float) -> dict:
    return dict(contype=1, conaffinity=1, condim=3, priority=1,
                friction=[combined_friction(link_friction, prop_friction), 0.0, 0.0],
                rgba=list(TERRAIN_RGBA))


def hfield_rows(prop: HeightfieldProp) -> np.ndarray:
    """The nc x nr array MuJoCo stores: data[r, c] = M[a=c, b=nc-1-r] (§10.3)."""
    return np.ascontiguousarray(prop.heights[:, ::-1].T)


# A static box at least this large in x and z is a ground slab: the robot can
# only ever touch its top face within an 8.5 s episode.
GROUND_SLAB_HALF_EXTENT = 10.0
# Turns a plane's normal (local +z) into world +y.
PLANE_QUAT = (np.cos(np.pi / 4), -np.sin(np.pi / 4), 0.0, 0.0)


def is_ground_slab(box: BoxProp) -> bool:
    hx, _, hz = box.half_extents
    return box.density == 0.0 and hx >= GROUND_SLAB_HALF_EXTENT and hz >= GROUND_SLAB_HALF_EXTENT


def add_terrain_to_spec(spec: mujoco.MjSpec, terrain: Terrain, link_friction: float = 0.9,
                        slabs_as_planes: bool = True) -> None:
    """Add the terrain to ``spec.worldbody``.

    With ``slabs_as_planes`` a ground slab (a static box at least 10 m in half
    extent along x and z, as every floor of the catalogue) becomes a plane at
    its top face. Contacts on the top face are identical (checked to 1e-14 on
    the README Flat design), and MuJoCo's plane-capsule test is about 2.5x
    cheaper than box-capsule, which cut the time of a physics step by a
    quarter; a robot could only tell the difference past the slab's edges,
    tens of metres away.

    ``link_friction`` is folded into each prop's friction because the product
    rule cannot be expressed per geom otherwise; it is exact when every robot
    link has the same coefficient (all shipped grammars use 0.9).

    A heightfield is left with MuJoCo's *rescaled* elevations: the compiler maps
    any given data (MJCF ``elevation`` or MjSpec ``userdata``, checked on
    mujoco 4.0.1) to [0, 1], and a constant grid to zeros. Call
    :func:`fill_heightfields` on the model returned by ``spec.compile()`` to
    restore the raw values; recompiling the spec undoes that again.
    """
    for i, box in enumerate(terrain.boxes):
        if slabs_as_planes and is_ground_slab(box):
            (hx, hy, hz), (px, py, pz) = box.half_extents, box.pos
            spec.worldbody.add_geom(name=f"terrain_box_{i}", type=mujoco.mjtGeom.mjGEOM_PLANE,
                                    size=[hx, hz, 1.0], pos=[px, py + hy, pz], quat=list(PLANE_QUAT),
                                    **_contact_attrs(link_friction, box.friction))
            continue
        geom_attrs = dict(name=f"terrain_box_{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
                          size=list(box.half_extents), **_contact_attrs(link_friction, box.friction))
        if box.density == 0.0:
            spec.worldbody.add_geom(pos=list(box.pos), **geom_attrs)
        else:
            # Explicit inertial: the mass must be Bullet's 8*hx*hy*hz*density, not
            # what MuJoCo would infer from the geom (§10.1).
            body = spec.worldbody.add_body(name=f"terrain_body_{i}", pos=list(box.pos),
                                           mass=box.mass, inertia=list(box.inertia),
                                           explicitinertial=True)
            body.add_freejoint(name=f"terrain_free_{i}")
            body.add_geom(**geom_attrs)

    prop = terrain.heightfield
    if prop is not None:
        (hx, hy, hz), (px, py, pz) = prop.half_extents, prop.pos
        nr, nc = prop.heights.shape
        spec.add_hfield(name=HFIELD_NAME, nrow=nc, ncol=nr,
                        size=[hx, hz, 2.0 * hy, HFIELD_BASE],
                        userdata=hfield_rows(prop).ravel().tolist())
        spec.worldbody.add_geom(name=HFIELD_GEOM_NAME, type=mujoco.mjtGeom.mjGEOM_HFIELD,
                                hfieldname=HFIELD_NAME, pos=[px, py - hy, pz],
                                quat=list(HFIELD_QUAT), **_contact_attrs(link_friction, prop.friction))


def fill_heightfields(model: mujoco.MjModel, terrain: Terrain) -> None:
    """Write the raw heights into a compiled model, undoing the compiler's rescaling.

    Must be called after every ``spec.compile()`` of a spec that received
    ``terrain`` through :func:`add_terrain_to_spec`; a no-op without a heightfield.
    """
    prop = terrain.heightfield
    if prop is None:
        return
    try:
        hid = model.hfield(HFIELD_NAME).id
    except KeyError:
        raise ValueError(f"model has no hfield {HFIELD_NAME!r}; "
                         "was the terrain added with add_terrain_to_spec?") from None
    rows = hfield_rows(prop)
    if (model.hfield_nrow[hid], model.hfield_ncol[hid]) != rows.shape:
        raise ValueError(f"hfield {HFIELD_NAME!r} is {model.hfield_nrow[hid]} x "
                         f"{model.hfield_ncol[hid]}, terrain needs {rows.shape[0]} x {rows.shape[1]}")
    adr = model.hfield_adr[hid]
    model.hfield_data[adr:adr + rows.size] = rows.ravel()
