"""Offscreen renders (``moghs.sim.render``) and replayed states (``moghs.control.trajectory``).

- backend: a working one is found here (EGL on Debian with Mesa); when none works the error
  is one line naming the Debian packages (checked in a subprocess with the libraries hidden);
- stills: a PNG of the asked size, with clear pixel variance, in which the robot is visible
  (compared with the same view with the robot hidden), lit, and framed near the centre;
- frames and videos: one frame per ``every``-th state, GIF frame count and running time,
  ``.mp4`` through ``ffmpeg`` (a stand-in executable here) and a clear error without it;
- replay_states reproduces the main simulation of ``replay_episode`` state for state.

Render tests skip with the backend's reason on a machine where rendering is impossible.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from PIL import Image

from conftest import README_DESIGNS
from moghs.control.mppi import replay_episode
from moghs.control.trajectory import replay_states
from moghs.grammar import load_grammar
from moghs.robot import build_normalized_robot, presimulate
from moghs.sim import render
from moghs.sim.render import RenderError, gif_durations, render_frames, render_image, write_video
from moghs.sim.terrains import TERRAIN_RGBA
from moghs.sim.world import build_world
from moghs.tasks import make_reward

W, H = 320, 240
INTERVAL = 16


@pytest.fixture(scope="module")
def backend():
    try:
        return render.gl_backend()
    except RenderError as exc:
        pytest.skip(f"offscreen rendering unavailable: {exc}")


@pytest.fixture(scope="module")
def world():
    robot = build_normalized_robot(load_grammar().derive(README_DESIGNS["Flat"]))
    return build_world(robot, "flat", presim=presimulate(robot))


@pytest.fixture(scope="module")
def inputs(world):
    return 0.4 * np.random.default_rng(3).standard_normal((4, world.dof))


@pytest.fixture(scope="module")
def states(world, inputs):
    return replay_states(world, inputs, INTERVAL)


def hidden_robot(world):
    """The same world with every link transparent (MuJoCo does not draw alpha-0 geoms)."""
    model = copy.copy(world.model)
    for g in world.names.geoms:
        model.geom_rgba[model.geom(g).id, 3] = 0.0
    return dataclasses.replace(world, model=model)


# --------------------------------------------------------------------------- backend


def test_backend_is_found_here(backend):
    assert backend in ("egl", "osmesa", "glfw", "glx")
    assert render.gl_backend() == backend  # chosen once


def test_no_backend_gives_one_line_naming_the_packages():
    code = textwrap.dedent("""
        import ctypes.util, os
        os.environ.pop("MUJOCO_GL", None)
        ctypes.util.find_library = lambda name: None  # as on a machine without EGL and OSMesa
        from moghs.sim import render
        try:
            render.gl_backend()
        except render.RenderError as exc:
            print(exc)
            try:
                render.gl_backend()
            except render.RenderError as again:
                assert str(again) == str(exc)
            assert "MUJOCO_GL" not in os.environ
        else:
            raise SystemExit("no error")
    """)
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    line = out.stdout.strip()
    assert "\n" not in line
    assert "egl:" in line and "osmesa:" in line
    for package in ("libegl1", "libegl-mesa0", "libgl1-mesa-dri", "libosmesa6"):
        assert package in line


# --------------------------------------------------------------------------- stills


def test_still_is_a_png_of_the_asked_size_with_variance(backend, world, tmp_path):
    path = render.render_still(world, tmp_path / "sub" / "design.png", width=W, height=H)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(path) as im:
        assert im.size == (W, H) and im.mode == "RGB"
        pixels = np.asarray(im, dtype=float)
    assert pixels.std() > 20.0  # not blank
    assert pixels.mean() > 60.0  # lit: not a dark frame


def test_robot_is_visible_lit_and_framed(backend, world):
    with_robot = render_image(world, width=W, height=H).astype(int)
    empty = render_image(hidden_robot(world), width=W, height=H).astype(int)
    changed = np.abs(with_robot - empty).sum(axis=2) > 40
    # the robot (and its shadow) covers a good part of the frame, not a speck nor all of it
    assert 0.03 < changed.mean() < 0.6
    rows, cols = np.nonzero(changed)
    assert H * 0.25 < rows.mean() < H * 0.75 and W * 0.25 < cols.mean() < W * 0.75
    # nothing of the robot is cut off at the image border
    assert not changed[0].any() and not changed[-1].any()
    assert not changed[:, 0].any() and not changed[:, -1].any()
    # the links are lit: the brightest robot pixels are well above black
    robot_pixels = with_robot[changed].mean(axis=1)
    assert np.percentile(robot_pixels, 90) > 80


def test_floor_and_sky_are_visible(backend, world):
    image = render_image(hidden_robot(world), width=W, height=H).astype(float)
    floor = image[-H // 4:].reshape(-1, 3).mean(axis=0)
    sky = image[:3].reshape(-1, 3).mean(axis=0)
    terrain = 255 * np.array(TERRAIN_RGBA[:3])
    assert np.abs(floor - terrain).max() < 60  # the lower quarter is lit floor
    assert np.abs(sky - 255 * np.array(render.SKY_RGBA[:3])).max() < 10  # no black void above


def test_any_image_size(backend, world):
    tall = render_image(world, width=120, height=200)
    assert tall.shape == (200, 120, 3) and tall.dtype == np.uint8
    big = render_image(world, width=1000, height=700)  # beyond the model's 640x480 buffer
    assert big.shape == (700, 1000, 3)


def test_still_needs_png_name(backend, world, tmp_path):
    with pytest.raises(RenderError, match=r"\.png"):
        render.render_still(world, tmp_path / "design.jpg")


# --------------------------------------------------------------------------- frames and videos


def test_frames_follow_the_states(backend, world, states):
    frames = list(render_frames(world, states[:9], every=4, width=160, height=120))
    assert len(frames) == 3  # states 0, 4, 8
    assert all(f.shape == (120, 160, 3) and f.dtype == np.uint8 for f in frames)
    moving = list(render_frames(world, [states[0], states[-1]], width=160, height=120))
    assert np.abs(moving[0].astype(int) - moving[1].astype(int)).max() > 40  # the robot moved


def test_gif_has_one_frame_per_image_and_real_time(tmp_path):
    rng = np.random.default_rng(0)
    frames = [np.full((40, 50, 3), 20 * i, dtype=np.uint8) + rng.integers(0, 5, (40, 50, 3), dtype=np.uint8)
              for i in range(12)]
    path = write_video(iter(frames), tmp_path / "m.gif", fps=30)
    with Image.open(path) as im:
        assert im.n_frames == 12 and im.size == (50, 40)
        total = 0
        for i in range(im.n_frames):
            im.seek(i)
            total += im.info["duration"]
    assert total == 400  # 12 frames at 30 fps: 0.4 s, although GIF counts in 1/100 s
    assert gif_durations(3, 30) == [30, 40, 30]
    assert set(gif_durations(10, 200)) == {20}  # GIF players' lower limit


def test_rendered_gif(backend, world, states, tmp_path):
    path = write_video(render_frames(world, states, every=8, width=160, height=120),
                       tmp_path / "motion.gif", fps=30)
    with Image.open(path) as im:
        assert im.n_frames == len(states[::8]) == 9  # spawn + 64 steps / 8


def test_video_names(tmp_path, monkeypatch):
    with pytest.raises(RenderError, match=r"\.gif or \.mp4"):
        write_video([np.zeros((4, 4, 3), np.uint8)], tmp_path / "m.avi")
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    with pytest.raises(RenderError, match=r"ffmpeg.*\.gif"):
        write_video([np.zeros((4, 4, 3), np.uint8)], tmp_path / "m.mp4")
    with pytest.raises(RenderError, match="no frames"):
        write_video([], tmp_path / "m.gif")


def test_mp4_pipes_raw_frames_to_ffmpeg(tmp_path, monkeypatch):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    fake = bin_dir / "ffmpeg"
    fake.write_text(f"#!{sys.executable}\n"
                    "import sys\n"
                    "data = sys.stdin.buffer.read()\n"
                    "open(sys.argv[-1], 'wb').write(data)\n"
                    "open(sys.argv[-1] + '.args', 'w').write(' '.join(sys.argv[1:]))\n")
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", str(bin_dir))
    frames = [np.full((6, 8, 3), i, dtype=np.uint8) for i in range(5)]
    path = write_video(frames, tmp_path / "m.mp4", fps=24)
    assert path.read_bytes() == b"".join(f.tobytes() for f in frames)
    args = (tmp_path / "m.mp4.args").read_text().split()
    assert args[args.index("-s") + 1] == "8x6" and args[args.index("-r") + 1] == "24"
    assert args[args.index("-pix_fmt") + 1] == "rgb24"


# --------------------------------------------------------------------------- replay_states


def test_replay_states_are_the_states_of_replay_episode(world, inputs):
    seen = []

    def record(states, sensors):
        seen.append(states[0].copy())
        return np.zeros(states.shape[:-1])
    ep = replay_episode(world, make_reward(record), inputs, INTERVAL)
    assert ep.valid
    full = replay_states(world, inputs, INTERVAL)
    assert full.shape == (1 + len(inputs) * INTERVAL, world.offsets["size"])
    np.testing.assert_array_equal(full[0], world.get_state(world.initial_data()))
    np.testing.assert_array_equal(full[1:], np.concatenate(seen))
    np.testing.assert_array_equal(full[-1], seen[-1][-1])  # the final state, bit for bit
    sparse = replay_states(world, inputs, INTERVAL, every=5)
    np.testing.assert_array_equal(sparse, full[::5])


def test_replay_states_moves_the_robot(world, states):
    root = world.root_qpos(states)[:, :3]
    assert np.linalg.norm(root[-1] - root[0]) > 0.01


def test_replay_states_stops_at_a_blow_up(world, inputs):
    bad = inputs.copy()
    bad[2, 0] = np.nan  # a non-finite input counts as a blow-up before it is applied
    states = replay_states(world, bad, INTERVAL)
    assert len(states) == 1 + 2 * INTERVAL and np.all(np.isfinite(states))


def test_replay_states_checks_the_shape(world):
    with pytest.raises(ValueError, match="inputs must be"):
        replay_states(world, np.zeros((3, world.dof + 1)), INTERVAL)
    with pytest.raises(ValueError, match="every"):
        replay_states(world, np.zeros((3, world.dof)), INTERVAL, every=0)
