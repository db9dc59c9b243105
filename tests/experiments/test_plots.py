"""Comparison plots and the hypervolume curve: files are real images, the curve matches
a brute-force per-prefix hypervolume, bad shapes are refused."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from moghs.experiments.metrics import hypervolume
from moghs.experiments.plots import (
    _staircase,
    _styles,
    hypervolume_curve,
    plot_fronts,
    plot_hypervolume,
)

LONG = "an ablation of moghs with a very long label that would not fit any legend"


def assert_images(paths, stem):
    assert [p.name for p in paths] == [f"{stem.name}.png", f"{stem.name}.svg"]
    png, svg = paths
    with Image.open(png) as img:
        img.verify()
    with Image.open(png) as img:
        assert img.format == "PNG"
        assert min(img.size) > 200
        grey = np.asarray(img.convert("L"), dtype=float)
    assert grey.var() > 100.0, "PNG looks blank"
    root = ET.parse(svg).getroot()
    assert root.tag.endswith("svg")
    assert len(list(root.iter())) > 50  # more than an empty canvas


def some_fronts(m, rng):
    return {
        "moghs": rng.random((12, m)),
        "random": np.empty((0, m)),  # no valid design
        LONG: rng.random((4, m)) - 0.5,
        "dweights": rng.random((1, m)),
    }


@pytest.mark.parametrize("m", [2, 3, 4])
def test_plot_fronts_writes_png_and_svg(tmp_path, m):
    rng = np.random.default_rng(m)
    stem = tmp_path / "figs" / f"front_m{m}"
    objectives = [f"objective {i}: distance travelled per episode" for i in range(m)]
    paths = plot_fronts(some_fronts(m, rng), rng.random((8, m)) + 0.5, objectives, stem,
                        title="Flat terrain " * 12)
    assert_images(paths, stem)


def test_plot_fronts_all_empty_and_suffix_stem(tmp_path):
    paths = plot_fronts({"moghs": []}, np.empty((0, 2)), ["a", "b"], tmp_path / "empty.png")
    assert [p.name for p in paths] == ["empty.png", "empty.svg"]
    assert all(p.stat().st_size > 0 for p in paths)


@pytest.mark.parametrize("fronts, reference, objectives, match", [
    ({"moghs": np.zeros((3, 3))}, np.zeros((2, 2)), ["a", "b"], r"fronts\['moghs'\].*\[n, 2\]"),
    ({"moghs": np.zeros(2)}, np.zeros((2, 2)), ["a", "b"], r"fronts\['moghs'\].*shape \(2,\)"),
    ({"moghs": np.zeros((2, 2, 2))}, np.zeros((2, 2)), ["a", "b"], "fronts"),
    ({}, np.zeros((2, 3)), ["a", "b"], r"reference.*shape \(2, 3\)"),
    ({}, np.zeros((2, 1)), ["a"], "at least 2 objective"),
])
def test_plot_fronts_rejects_wrong_shapes(tmp_path, fronts, reference, objectives, match):
    with pytest.raises(ValueError, match=match):
        plot_fronts(fronts, reference, objectives, tmp_path / "bad")
    assert not list(tmp_path.iterdir())


def test_staircase_is_the_attainment_boundary():
    ax = Figure().add_subplot(1, 1, 1)
    ax.set_xlim(0, 4)
    ax.set_ylim(0, 4)
    ref = np.array([[2, 2], [1, 3], [1.5, 1.5], [3, 1], [2, 2]])  # one dominated, one duplicate
    _staircase(ax, ref)
    (line,) = ax.get_lines()
    np.testing.assert_array_equal(line.get_xdata(), [0, 1, 1, 2, 2, 3, 3])
    np.testing.assert_array_equal(line.get_ydata(), [3, 3, 2, 2, 1, 1, 0])
    assert ax.get_xlim() == (0, 4) and ax.get_ylim() == (0, 4)


def test_fixed_styles_do_not_depend_on_the_other_labels():
    a = _styles(["moghs", "mine", "dweights"])
    b = _styles(["other", "dweights", "GHS", "Random", "moghs"])
    assert a["moghs"] == b["moghs"] and a["dweights"] == b["dweights"]
    colours = [c for c, _ in b.values()]
    assert len(set(colours)) == len(colours)


def test_plot_hypervolume_unequal_seed_lengths(tmp_path):
    rng = np.random.default_rng(0)
    curves = {
        "moghs": [np.cumsum(rng.random(60)), np.cumsum(rng.random(35)), np.cumsum(rng.random(60))],
        "ghs": [np.cumsum(rng.random(50))],
        LONG: np.cumsum(rng.random((2, 40)), axis=1),  # a [seeds, n] array works too
        "random": [],  # nothing yet
        "dweights": [np.array([])],
    }
    stem = tmp_path / "hv"
    assert_images(plot_hypervolume(curves, stem, title="HV", ylabel="hypervolume (origin ref)"), stem)


def test_plot_hypervolume_rejects_wrong_shapes(tmp_path):
    with pytest.raises(ValueError, match=r"curves\['moghs'\]\[1\].*1-D"):
        plot_hypervolume({"moghs": [np.zeros(5), np.zeros((5, 2))]}, tmp_path / "bad")
    with pytest.raises(ValueError, match="1-D"):  # one curve passed instead of a list of seeds
        plot_hypervolume({"moghs": np.arange(5.0)}, tmp_path / "bad")


# ------------------------------------------------------------------ hypervolume_curve

def brute_curve(points, ref=None):
    return np.array([hypervolume(points[:k], ref) for k in range(1, len(points) + 1)])


def random_points(rng, n, m):
    # Negative values exercise the clipping; rounding makes ties and duplicates common.
    pts = np.round(rng.normal(0.5, 1.0, size=(n, m)), 1)
    pts[rng.random(n) < 0.1] = -2.0  # the failure sentinel
    return pts


@pytest.mark.parametrize("seed, m", [(0, 2), (1, 2), (2, 3), (3, 3), (4, 4)])
def test_curve_matches_brute_force(seed, m):
    rng = np.random.default_rng(seed)
    pts = random_points(rng, 120, m)
    curve = hypervolume_curve(pts)
    assert curve.shape == (120,)
    np.testing.assert_allclose(curve, brute_curve(pts), rtol=1e-12, atol=1e-12)
    assert (np.diff(curve) >= 0).all()
    assert curve[-1] == pytest.approx(hypervolume(pts), rel=1e-12)
    assert curve[-1] > 0


def test_curve_with_a_reference_point():
    rng = np.random.default_rng(7)
    pts = random_points(rng, 80, 3)
    ref = np.array([-1.0, -0.5, -2.5])
    np.testing.assert_allclose(hypervolume_curve(pts, ref), brute_curve(pts, ref), rtol=1e-12)


def test_curve_hand_case():
    pts = np.array([[1, 1], [0.5, 0.5], [2, 1], [1, 3], [-1, 5], [1, 3]], dtype=float)
    np.testing.assert_allclose(hypervolume_curve(pts), [1, 1, 2, 4, 4, 4])


@pytest.mark.parametrize("every", [2, 3, 7, 50, 200])
def test_every_forward_fills(every):
    rng = np.random.default_rng(every)
    n = 100
    pts = random_points(rng, n, 2)
    full = brute_curve(pts)
    curve = hypervolume_curve(pts, every=every)
    for k in range(1, n + 1):
        last = n if k == n else every * (k // every)  # latest evaluated episode <= k
        expected = full[last - 1] if last else 0.0
        assert curve[k - 1] == pytest.approx(expected, rel=1e-12, abs=1e-12), k
    assert curve[-1] == pytest.approx(hypervolume(pts), rel=1e-12)
    assert (np.diff(curve) >= 0).all()
    if every < n:
        assert not np.allclose(curve, full)  # it really skipped episodes


def test_curve_empty_and_bad_inputs():
    assert hypervolume_curve(np.empty((0, 3))).shape == (0,)
    for bad in (np.zeros(3), np.zeros((2, 2, 2)), np.zeros((4, 0))):
        with pytest.raises(ValueError, match="points"):
            hypervolume_curve(bad)
    with pytest.raises(ValueError, match="finite"):
        hypervolume_curve(np.array([[1.0, np.nan]]))
    for every in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="every"):
            hypervolume_curve(np.ones((3, 2)), every=every)
    with pytest.raises(ValueError, match="ref"):
        hypervolume_curve(np.empty((0, 2)), ref=[0.0, 0.0, 0.0])
