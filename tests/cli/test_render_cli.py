"""``moghs render``: stills, videos from saved inputs, from a tiny plan, of a passive task,
and the one-line errors (exit 2) for what cannot be rendered.

In-process through ``moghs.cli.main.main(argv)`` at small image sizes; the only planning run
uses the ``tiny`` preset. Tests that draw skip when this machine cannot render.
"""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from conftest import README_DESIGNS
from moghs.cli import render_cmd
from moghs.cli.main import build_parser, main
from moghs.grammar import load_grammar
from moghs.robot import build_normalized_robot
from moghs.sim import render

FLAT = ", ".join(map(str, README_DESIGNS["Flat"]))
SMALL = ("--width", "160", "--height", "120")


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_user_error(capsys, *argv, match: str):
    code, out, err = run(capsys, *argv)
    assert code == 2, (out, err)
    line = err.strip()
    assert line.startswith("moghs: error: ") and "\n" not in line, err
    assert match in line, line
    return line


@pytest.fixture(scope="module")
def can_render():
    try:
        return render.gl_backend()
    except render.RenderError as exc:
        pytest.skip(f"offscreen rendering unavailable: {exc}")


@pytest.fixture(scope="module")
def dof():
    return build_normalized_robot(load_grammar().derive(README_DESIGNS["Flat"])).dof


def test_render_is_a_subcommand():
    args = build_parser().parse_args(["render", "--rules", FLAT])
    assert args.func.__name__ == "run_render"


def test_still_default_name(can_render, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, "render", "--rules", FLAT, *SMALL)
    assert code == 0, err
    assert (tmp_path / "design.png").exists() and "design.png" in out
    with Image.open(tmp_path / "design.png") as im:
        assert im.size == (160, 120)
        assert np.asarray(im, dtype=float).std() > 20


def test_still_on_the_task_terrain(can_render, capsys, tmp_path):
    code, out, err = run(capsys, "render", "--rules", FLAT, "--task", "ridged",
                         "-o", str(tmp_path / "r.png"), *SMALL)
    assert code == 0, err
    assert "ridged terrain" in out and (tmp_path / "r.png").exists()
    code, out, err = run(capsys, "render", "--rules", FLAT, "--task", "flat", "--terrain", "hill",
                         "-o", str(tmp_path / "h.png"), *SMALL)
    assert code == 0, err
    assert "hill terrain" in out


def test_video_from_saved_inputs(can_render, capsys, tmp_path, dof):
    saved = tmp_path / "in.npy"
    np.save(saved, 0.3 * np.random.default_rng(0).standard_normal((3, dof)))
    video = tmp_path / "v.gif"
    code, out, err = run(capsys, "render", "--rules", FLAT, "--video", str(video),
                         "--inputs", str(saved), *SMALL)
    assert code == 0, err
    assert str(video) in out and "replayed from" in out
    assert not (tmp_path / "design.png").exists()  # with --video a still only when -o is given
    with Image.open(video) as im:
        assert im.n_frames == 1 + 3 * 16 // 8  # spawn + one frame per 8 physics steps (30 fps)
        assert im.size == (160, 120)


def test_video_planned_with_the_tiny_preset_and_a_still(can_render, capsys, tmp_path):
    video, still = tmp_path / "v.gif", tmp_path / "s.png"
    code, out, err = run(capsys, "render", "--rules", FLAT, "--task", "flat", "--video", str(video),
                         "-o", str(still), "--preset", "tiny", "--seed", "1", "--fps", "15", *SMALL)
    assert code == 0, err
    assert "planned with the tiny preset, seed 1: reward" in out
    assert video.exists() and still.exists()
    with Image.open(video) as im:
        assert im.n_frames == 1 + 16 * 16 // 16  # tiny: 16 control steps; 15 fps = every 16 steps


def test_video_of_a_passive_task(can_render, capsys, tmp_path):
    video = tmp_path / "p.gif"
    code, out, err = run(capsys, "render", "--rules", FLAT, "--task", "height", "--video", str(video),
                         "--fps", "5", "--width", "64", "--height", "48")
    assert code == 0, err
    assert "passive episode" in out
    with Image.open(video) as im:
        assert 2 <= im.n_frames <= 1 + 2048 // 48  # identical resting frames may be merged


def test_errors_are_one_line(capsys, tmp_path, dof):
    assert_user_error(capsys, "render", "--rules", FLAT, "--task", "nosuch", match="unknown task 'nosuch'")
    assert_user_error(capsys, "render", "--rules", FLAT, "-o", str(tmp_path / "x.jpg"), match=".png")
    assert_user_error(capsys, "render", "--rules", FLAT, "--video", str(tmp_path / "x.avi"),
                      match=".gif or .mp4")
    assert_user_error(capsys, "render", "--rules", FLAT, "--task", "design", "--video",
                      str(tmp_path / "d.gif"), match="no motion")
    assert_user_error(capsys, "render", "--rules", FLAT, "--terrain", "moon", match="moon")
    assert_user_error(capsys, "render", "--rules", FLAT, "--inputs", "x.npy", match="--video")
    assert_user_error(capsys, "render", "--rules", FLAT, "--width", "0", match="--width")
    assert_user_error(capsys, "render", "--rules", FLAT, "--video", str(tmp_path / "f.gif"),
                      "--fps", "100", match="--fps")
    assert_user_error(capsys, "render", "--rules", FLAT, "--video", str(tmp_path / "f.gif"),
                      "--preset", "huge", match="unknown preset")
    assert not list(tmp_path.iterdir())  # nothing written


def test_mp4_without_ffmpeg(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    assert_user_error(capsys, "render", "--rules", FLAT, "--video", str(tmp_path / "m.mp4"),
                      match="ffmpeg")


def test_errors_needing_the_design(can_render, capsys, tmp_path, dof):
    assert_user_error(capsys, "render", "--rules", "0, 7", "-o", str(tmp_path / "p.png"),
                      match="not complete")
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((3, dof + 2)))
    assert_user_error(capsys, "render", "--rules", FLAT, "--video", str(tmp_path / "b.gif"),
                      "--inputs", str(bad), match=f"[steps, {dof}]")
    assert_user_error(capsys, "render", "--rules", FLAT, "--video", str(tmp_path / "b.gif"),
                      "--inputs", str(tmp_path / "missing.npy"), match="cannot read saved inputs")


def test_seed_out_of_range_exits_2(capsys, tmp_path):
    for seed in ("-1", "99999999999999999999"):
        assert_user_error(capsys, "render", "--rules", FLAT, "--video", str(tmp_path / "v.gif"),
                          "--preset", "tiny", "--seed", seed, match="--seed must be a whole number")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("kind", ["rows0", "rows_over", "nan", "garbage", "pickle", "npz", "empty"])
def test_bad_saved_inputs_exit_2_before_anything_is_written(can_render, capsys, tmp_path, dof, kind):
    bad = tmp_path / "bad.npy"
    if kind == "rows0":
        np.save(bad, np.zeros((0, dof)))
    elif kind == "rows_over":
        np.save(bad, np.zeros((render_cmd.MAX_VIDEO_STEPS + 1, dof)))
    elif kind == "nan":
        np.save(bad, np.full((3, dof), np.nan))
    elif kind == "garbage":
        bad.write_text("garbage")
    elif kind == "pickle":
        np.save(bad, np.array([None, 1], dtype=object), allow_pickle=True)
    elif kind == "npz":
        with open(bad, "wb") as f:
            np.savez(f, a=np.zeros((3, dof)))
    else:
        bad.write_bytes(b"")
    line = assert_user_error(capsys, "render", "--rules", FLAT, "--video", str(tmp_path / "v.gif"),
                             "-o", str(tmp_path / "s.png"), "--inputs", str(bad), *SMALL,
                             match=str(bad))
    if kind.startswith("rows"):
        assert f"expected [steps, {dof}]: 1 to {render_cmd.MAX_VIDEO_STEPS} rows" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.npy"]  # no still, no video

