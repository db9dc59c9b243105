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
    _inputs,
    _parallel_figure,
    _scatter_matrix,
    _staircase,
    _styles,
    hypervolume_curve,
    plot_comparison,
    plot_fronts,
    plot_hypervolume,
    plot_parallel,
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


@pytest.mark.parametrize("m", [2, 3, 4, 5, 6])
def test_plot_fronts_writes_png_and_svg(tmp_path, m):
    rng = np.random.default_rng(m)
    stem = tmp_path / "figs" / f"front_m{m}"
    objectives = [f"objective {i}: distance travelled per episode" for i in range(m)]
    paths = plot_fronts(some_fronts(m, rng), rng.random((8, m)) + 0.5, objectives, stem,
                        title="Flat terrain " * 12)
    assert_images(paths, stem)


@pytest.mark.parametrize("m", [4, 5, 6])
def test_plot_parallel_writes_png_and_svg(tmp_path, m):
    rng = np.random.default_rng(10 + m)
    stem = tmp_path / f"parallel_m{m}"
    objectives = [f"objective {i}: distance travelled per episode" for i in range(m)]
    assert_images(plot_parallel(some_fronts(m, rng), rng.random((8, m)) + 0.5, objectives, stem,
                                title="Flat terrain " * 12), stem)


@pytest.mark.parametrize("m", [4, 6])
def test_scatter_matrix_is_every_pair_with_shared_axes(m):
    rng = np.random.default_rng(m)
    objectives, ref, pts = _inputs(some_fronts(m, rng), rng.random((8, m)) + 0.5,
                                   [f"o{i}" for i in range(m)])
    fig = _scatter_matrix(pts, ref, _styles(list(pts)), objectives, "t")
    axes = fig.axes
    assert len(axes) == m * (m - 1) // 2
    pairs = []
    for ax in axes:
        x = np.concatenate([c.get_offsets()[:, 0] for c in ax.collections])
        y = np.concatenate([c.get_offsets()[:, 1] for c in ax.collections])
        every = np.vstack([ref, *pts.values()])
        (i,) = [i for i in range(m) if np.array_equal(np.sort(every[:, i]), np.sort(x))]
        (j,) = [j for j in range(m) if np.array_equal(np.sort(every[:, j]), np.sort(y))]
        assert i < j
        pairs.append((i, j))
        # the staircase of the reference front in this projection, out to the axis limits
        (line,) = ax.get_lines()
        assert line.get_xdata()[0] == ax.get_xlim()[0] and line.get_ydata()[-1] == ax.get_ylim()[0]
        # the limits hold every point (shared axes, staircases drawn last)
        lo_x, hi_x = ax.get_xlim()
        lo_y, hi_y = ax.get_ylim()
        assert lo_x < x.min() and x.max() < hi_x and lo_y < y.min() and y.max() < hi_y
    assert sorted(pairs) == [(i, j) for i in range(m) for j in range(i + 1, m)]
    # one objective per column and per row: the same limits down a column and along a row
    by_x: dict[int, set] = {}
    for ax, (i, _) in zip(axes, pairs):
        by_x.setdefault(i, set()).add(ax.get_xlim())
    assert all(len(lims) == 1 for lims in by_x.values())
    labels = fig.legends[0].get_texts()
    assert [t.get_text().replace("\n", " ").split(" (")[0] for t in labels] == [*pts, "reference front"]


def test_parallel_axes_run_from_minimum_to_maximum():
    ref = np.array([[1.0, 10.0, 5.0, 2.0], [3.0, 0.0, 5.0, 1.0]])
    fronts = {"moghs": np.array([[2.0, 5.0, 5.0, 1.5]]), "random": np.empty((0, 4))}
    objectives, r, pts = _inputs(fronts, ref, ["a", "b", "c", "d"])
    ax = _parallel_figure(objectives, r, pts, "t").axes[0]
    drawn = [ln for ln in ax.get_lines() if len(ln.get_ydata()) == 4]
    ys = sorted(tuple(np.round(ln.get_ydata(), 12)) for ln in drawn)
    # a: 1..3, b: 0..10, c constant (mid-height), d: 1..2
    assert ys == sorted([(0.0, 1.0, 0.5, 1.0), (1.0, 0.0, 0.5, 0.0), (0.5, 0.5, 0.5, 0.5)])
    texts = {t.get_text() for t in ax.texts}
    assert {"1", "3", "0", "10", "5", "2"} <= texts  # each axis' minimum and maximum
    assert [t.get_text() for t in ax.get_xticklabels()] == ["a", "b", "c", "d"]
    legend = [t.get_text() for t in ax.figure.legends[0].get_texts()]
    assert legend == ["moghs (1)", "random (no valid design)", "reference front (2)"]


@pytest.mark.parametrize("m, keys", [(2, ["front", "hv"]), (3, ["front", "hv"]),
                                     (4, ["front", "parallel", "hv"]),
                                     (6, ["front", "parallel", "hv"])])
def test_plot_comparison_draws_parallel_coordinates_from_four_objectives(tmp_path, m, keys):
    rng = np.random.default_rng(m)
    curves = {"moghs": [np.cumsum(rng.random(10))], "random": [np.cumsum(rng.random(10))]}
    figures = plot_comparison(some_fronts(m, rng), rng.random((6, m)) + 0.5,
                              [f"o{i}" for i in range(m)], curves, tmp_path / "plots", title="t")
    assert [f.key for f in figures] == keys
    stems = {"front": "front", "parallel": "parallel", "hv": "hypervolume"}
    for f in figures:
        assert f.paths == [tmp_path / "plots" / f"{stems[f.key]}.png",
                           tmp_path / "plots" / f"{stems[f.key]}.svg"]
        assert_images(f.paths, tmp_path / "plots" / stems[f.key])
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == sorted(
        p.name for f in figures for p in f.paths)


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
    for plot in (plot_fronts, plot_parallel):
        with pytest.raises(ValueError, match=match):
            plot(fronts, reference, objectives, tmp_path / "bad")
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


def test_a_curve_that_jumps_to_near_its_end_is_drawn_zoomed():
    """flat-design's curves jump from 0 to 40 in a few evaluations and then differ by 1:
    the y range leaves the climb out; curves that climb all along keep their full range."""
    from moghs.experiments.plots import zoomed_limits

    jump = np.concatenate([[0.0, 20.0], np.linspace(40.0, 41.0, 98)])
    other = np.concatenate([[5.0], np.linspace(40.2, 40.6, 99)])
    (lo, hi), skip, first = zoomed_limits([jump, other])
    assert skip == 5 and first == 0.0
    assert 39.0 < lo < jump[5] and 41.0 < hi < 41.2
    assert zoomed_limits([np.linspace(0.0, 10.0, 100)]) is None  # a steady climb: no zoom
    assert zoomed_limits([np.full(50, 3.0)]) is None  # nothing to spread over
    assert zoomed_limits([np.array([1.0])]) is None and zoomed_limits([]) is None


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
