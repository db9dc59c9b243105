"""Terrain layouts against spec evaluation.md §7, and their MuJoCo translation (§3.2, §3.3, §10.3)."""

import mujoco
import numpy as np
import pytest

from moghs.sim.terrains import (TERRAINS, is_ground_slab, BoxProp, HeightfieldProp, Terrain, UnknownTerrainError,
                                add_terrain_to_spec, fill_heightfields, make_terrain)

DT = 1.0 / 240.0


def compile_terrain(terrain: Terrain, link_friction: float = 0.9, slabs_as_planes: bool = True):
    spec = mujoco.MjSpec()
    spec.option.gravity = [0.0, -9.81, 0.0]
    spec.option.timestep = DT
    add_terrain_to_spec(spec, terrain, link_friction, slabs_as_planes=slabs_as_planes)
    model = spec.compile()
    fill_heightfields(model, terrain)
    return spec, model


def ray_down(model, data, x, z, top=5.0):
    """World y of the first surface hit straight below (x, top, z)."""
    geomid = np.array([-1], dtype=np.int32)
    dist = mujoco.mj_ray(model, data, np.array([x, top, z]), np.array([0.0, -1.0, 0.0]),
                         None, True, -1, geomid)
    assert dist >= 0.0, f"ray at x={x}, z={z} hit nothing"
    return top - dist


# -- seed-0 reference values (§7) -----------------------------------------------------------------

def test_wall_positions_seed0():
    walls = make_terrain("wall").boxes[3:]
    assert len(walls) == 10
    xz = [(w.pos[0], w.pos[2]) for w in walls]
    expected_first = [(0.6764, -0.4600), (2.5979, 0.7241), (4.6868, -0.5977),
                      (6.5950, 0.4849), (8.4897, -0.4589)]
    np.testing.assert_allclose(xz[:5], expected_first, atol=5e-5)
    np.testing.assert_allclose(xz[-1], (18.5313, 0.4146), atol=5e-5)
    assert all(w.half_extents == (0.05, 0.5, 0.25) and w.pos[1] == 0.0 for w in walls)


def test_wall_corridor():
    floor, left, right = make_terrain("wall").boxes[:3]
    assert floor == BoxProp((20.0, 1.0, 10.0), (0.0, -1.0, 0.0), 0.5)
    assert {left.pos, right.pos} == {(0.0, 0.0, 1.0), (0.0, 0.0, -1.0)}
    assert left.half_extents == right.half_extents == (20.0, 0.5, 0.05)


def test_ridged_bumps_seed0():
    floor, *bumps = make_terrain("ridged").boxes
    assert floor.half_extents == (20.0, 1.0, 10.0) and len(bumps) == 20
    np.testing.assert_allclose([b.pos[0] for b in bumps[:5]],
                               [0.6764, 1.5400, 2.5979, 3.7241, 4.6868], atol=5e-5)
    tops = [b.pos[1] + b.half_extents[1] for b in bumps]
    np.testing.assert_allclose(tops, 0.02 * np.arange(1, 21), atol=1e-12)


def _gap_layout(terrain: Terrain):
    *platforms, pit = terrain.boxes
    right = np.array([p.pos[0] + p.half_extents[0] for p in platforms[:-1]])
    left = np.array([p.pos[0] - p.half_extents[0] for p in platforms[1:]])
    return platforms, pit, 0.5 * (left + right), left - right


def test_gap_centres_and_widths_seed0():
    platforms, pit, centres, widths = _gap_layout(make_terrain("gap"))
    assert len(platforms) == 21
    np.testing.assert_allclose(centres[:3], [0.6764, 1.5400, 2.5979], atol=5e-5)
    np.testing.assert_allclose(widths[:3], [0.1, 0.1211, 0.1421], atol=5e-5)
    np.testing.assert_allclose(widths, np.linspace(0.1, 0.5, 20), atol=1e-12)
    assert platforms[0].pos[0] - platforms[0].half_extents[0] == pytest.approx(-20.0)
    assert platforms[-1].pos[0] + platforms[-1].half_extents[0] == pytest.approx(20.0)
    assert pit == BoxProp((20.0, 1.0, 10.0), (0.0, -2.0, 0.0), 0.5)


def test_gap_heights_restart_the_sequence():
    """add_terrain draws from a fresh generator, so platform i reuses normal z_i of the jitter."""
    platforms, _, centres, _ = _gap_layout(make_terrain("gap"))
    z = (centres - np.arange(0.5, 20.0, 1.0)) / 0.1
    offsets = np.array([p.pos[1] + 1.0 for p in platforms[:20]])
    np.testing.assert_allclose(offsets, 0.01 * np.arange(20) * z, atol=1e-12)
    assert platforms[0].pos[1] == -1.0


def test_stepped_walk_restarts_the_sequence():
    platforms = make_terrain("stepped").boxes
    assert len(platforms) == 41
    edges = np.array([p.pos[0] + p.half_extents[0] for p in platforms[:-1]])
    z = (edges - np.arange(0.0, 20.0, 0.5)) / 0.1
    np.testing.assert_allclose(edges[:3], [0.1764, 0.5400, 1.0979], atol=5e-5)
    steps = np.diff([p.pos[1] for p in platforms])
    scales = np.minimum(0.015 * np.arange(40), 0.1)
    np.testing.assert_allclose(steps, scales * z, atol=1e-12)
    assert platforms[0].pos[1] == -1.0


def test_hill_values_seed0():
    hf = make_terrain("hill").heightfield
    assert hf.heights.shape == (97, 33)
    assert (round(hf.heights.min(), 4), round(hf.heights.max(), 4),
            round(hf.heights.mean(), 4)) == (0.1104, 0.9752, 0.4962)
    assert hf.half_extents == (30.0, 0.25, 10.0) and hf.pos == (20.0, -0.25, 0.0)
    assert make_terrain("hill").boxes == ()


def test_flat_floor_top_at_zero():
    (floor,) = make_terrain("flat").boxes
    assert floor.half_extents == (40.0, 1.0, 10.0)
    assert floor.pos[1] + floor.half_extents[1] == 0.0
    _, model = compile_terrain(make_terrain("flat"))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for x in (-39.0, 0.0, 39.0):
        assert ray_down(model, data, x, 9.0) == pytest.approx(0.0, abs=1e-12)


def test_new_terrains_geometry():
    tops = [b.pos[1] + b.half_extents[1] for b in make_terrain("new_ridged2").boxes[1:]]
    assert tops[:3] == pytest.approx([0.06, 0.12, 0.18]) and tops[-1] == pytest.approx(0.18)
    for bump, i in zip(make_terrain("new_ridged").boxes[1:], range(20)):
        top = bump.pos[1] + bump.half_extents[1]
        assert 0.06 <= top <= min(0.2, 0.09 * (i + 1)) and abs(bump.pos[0] - 0.5 - i) < 0.3
    s1 = make_terrain("new_stepped1").boxes
    assert len(s1) == 68 and s1[0].pos == (-9.5, -5.0, 0.0)
    assert s1[5].pos[1] == pytest.approx(-5.0 + 0.35) and s1[1].half_extents[0] == pytest.approx(0.15)
    s3 = np.diff([b.pos[1] for b in make_terrain("new_stepped3").boxes])
    assert s3[0] == 0.0 and np.all(s3 >= 0.0) and np.all(s3 <= 0.1)
    _, pit, _, widths = _gap_layout(make_terrain("new_gap"))
    assert len(widths) == 28 and pit.pos == (0.0, -2.0, 0.0)
    assert 0.06 <= widths[0] <= 0.12 and np.all(widths > 0.0)
    walls = make_terrain("new_wall").boxes[3:]
    assert [w.pos for w in walls[:2]] == [(0.5, 0.0, -0.5), (2.0, 0.0, 0.5)]


def test_builders_are_deterministic_and_seeded():
    assert make_terrain("wall", 0) == make_terrain("wall")
    assert make_terrain("hill", 3) == make_terrain("hill", 3)
    assert make_terrain("wall", 1) != make_terrain("wall", 0)


# -- MuJoCo translation ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(TERRAINS))
@pytest.mark.parametrize("slabs_as_planes", [True, False])
def test_every_terrain_compiles(name, slabs_as_planes):
    terrain = make_terrain(name)
    _, model = compile_terrain(terrain, slabs_as_planes=slabs_as_planes)
    assert model.ngeom == len(terrain.boxes) + (terrain.heightfield is not None)
    assert tuple(model.opt.gravity) == (0.0, -9.81, 0.0) and model.opt.timestep == DT
    assert np.all(model.geom_priority == 1) and np.all(model.geom_condim == 3)
    assert np.all(model.geom_contype == 1) and np.all(model.geom_conaffinity == 1)
    for i, box in enumerate(terrain.boxes):
        gid = model.geom(f"terrain_box_{i}").id
        if slabs_as_planes and is_ground_slab(box):
            # the plane lies on the slab's top face
            assert model.geom_type[gid] == mujoco.mjtGeom.mjGEOM_PLANE
            top = np.array(box.pos) + np.array([0.0, box.half_extents[1], 0.0])
            np.testing.assert_allclose(model.geom_pos[gid], top)
            np.testing.assert_allclose(model.geom_size[gid][:2], box.half_extents[::2])
        else:
            assert model.geom_type[gid] == mujoco.mjtGeom.mjGEOM_BOX
            np.testing.assert_allclose(model.geom_size[gid], box.half_extents)
            np.testing.assert_allclose(model.geom_pos[gid], box.pos)


@pytest.mark.parametrize("name", ["flat", "gap", "ridged"])
def test_slab_planes_are_surfaces_at_the_slab_tops(name):
    """Rays from above hit a converted slab exactly where they hit the box."""
    terrain = make_terrain(name)
    _, planes = compile_terrain(terrain)
    _, boxes = compile_terrain(terrain, slabs_as_planes=False)
    data_p, data_b = mujoco.MjData(planes), mujoco.MjData(boxes)
    mujoco.mj_forward(planes, data_p)
    mujoco.mj_forward(boxes, data_b)
    for x, z in [(-1.0, 0.0), (0.3, 0.2), (5.25, -3.0), (12.0, 4.0)]:
        hit_p = ray_down(planes, data_p, x, z)
        hit_b = ray_down(boxes, data_b, x, z)
        assert hit_p == pytest.approx(hit_b, abs=1e-9)


@pytest.mark.parametrize("name, mu", [("flat", 0.45), ("wall", 0.45), ("hill", 0.45),
                                      ("frozen", 0.045)])
def test_prop_friction_is_the_product(name, mu):
    _, model = compile_terrain(make_terrain(name))
    np.testing.assert_allclose(model.geom_friction[:, 0], mu, rtol=1e-12)
    np.testing.assert_allclose(model.geom_friction[:, 1:], 0.0)


def test_contact_uses_the_prop_friction():
    """A link geom with MuJoCo's default priority 0 and μ=0.9 gets 0.45, not max(0.9, 0.5)."""
    spec = mujoco.MjSpec()
    spec.option.gravity = [0.0, -9.81, 0.0]
    add_terrain_to_spec(spec, make_terrain("flat"))
    ball = spec.worldbody.add_body(pos=[0.0, 0.09, 0.0])
    ball.add_freejoint()
    ball.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0], friction=[0.9, 0, 0],
                  condim=3)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert data.ncon == 1
    assert data.contact.friction[0][0] == pytest.approx(0.45)


def test_free_box_has_bullet_mass_and_inertia():
    box = BoxProp((0.1, 0.2, 0.3), (0.0, 1.0, 0.0), 0.5, density=10.0)
    _, model = compile_terrain(Terrain("one_box", (box,)))
    body = model.body("terrain_body_0")
    assert model.nv == 6
    assert body.mass[0] == pytest.approx(8 * 0.1 * 0.2 * 0.3 * 10.0)
    m = box.mass
    np.testing.assert_allclose(body.inertia, [m * (0.04 + 0.09) / 3, m * (0.01 + 0.09) / 3,
                                              m * (0.01 + 0.04) / 3])


def test_hill_heights_by_ray():
    terrain = make_terrain("hill")
    hf = terrain.heightfield
    _, model = compile_terrain(terrain)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    nr, nc = hf.heights.shape
    points = [(0, 0), (nr - 1, nc - 1), (0, nc - 1), (nr - 1, 0), (48, 16), (1, 2), (17, 30),
              (96, 5), (60, 0)]
    for a, b in points:
        x, y, z = hf.grid_point(a, b)
        # Stay a hair inside the field so the ray does not graze its boundary.
        x = float(np.clip(x, -9.999999, 49.999999))
        z = float(np.clip(z, -9.999999, 9.999999))
        assert ray_down(model, data, x, z) == pytest.approx(y, abs=1e-5), (a, b)


def test_small_heightfield_mapping_is_not_symmetric_by_accident():
    """A 5 x 4 field with distinct values catches a swapped or mirrored axis."""
    heights = np.random.RandomState(7).uniform(0.1, 0.9, size=(5, 4))
    hf = HeightfieldProp((2.0, 0.5, 1.5), (1.0, 0.3, -0.5), heights, 0.5)
    terrain = Terrain("tiny", (), hf)
    _, model = compile_terrain(terrain)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for a in range(5):
        for b in range(4):
            x, y, z = hf.grid_point(a, b)
            x = float(np.clip(x, -1.0 + 1e-6, 3.0 - 1e-6))
            z = float(np.clip(z, -2.0 + 1e-6, 1.0 - 1e-6))
            assert ray_down(model, data, x, z) == pytest.approx(y, abs=1e-5), (a, b)


def test_unknown_terrain_lists_names():
    with pytest.raises(UnknownTerrainError) as info:
        make_terrain("lava")
    message = str(info.value)
    assert "lava" in message and all(name in message for name in TERRAINS)
    assert isinstance(info.value, KeyError) and isinstance(info.value, ValueError)


def test_props_validate_input():
    with pytest.raises(ValueError):
        BoxProp((0.0, 1.0, 1.0), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        HeightfieldProp((1.0, 1.0, 1.0), (0.0, 0.0, 0.0), np.full((3, 3), 1.5))
