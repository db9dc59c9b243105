"""Figures for comparing search algorithms: Pareto fronts and hypervolume curves.

Every objective is maximised (spec search.md §4). Figures are built on
:class:`matplotlib.figure.Figure` with an Agg canvas instead of ``pyplot``, so
plotting from a worker or a test never changes the process-wide backend and
keeps no global figure state. Each figure is written twice: PNG (120 dpi) for
quick looks and SVG for the report.

An algorithm keeps its colour and marker across figures when its label is one
of the common names (``moghs``, ``dweights``, ``random``, ``ghs``, compared
case-insensitively); other labels take the remaining default-cycle colours in
the order they appear in one figure.

With more than three objectives no single view shows a front: the front
figure becomes a scatter matrix of every pair of objectives, and a
parallel-coordinates figure shows each point across all of them at once
(:func:`plot_comparison` writes both).
"""

from __future__ import annotations

import dataclasses
import itertools
import textwrap
from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from moghs.experiments.metrics import hypervolume
from moghs.search.pareto import merge_front, non_dominated

__all__ = ["plot_fronts", "plot_parallel", "plot_hypervolume", "plot_comparison", "Plot",
           "hypervolume_curve", "HV_LABEL"]

DPI = 120
HV_LABEL = "hypervolume (reference point: origin)"
_WRAP = 28  # characters per line of a legend entry or axis label

# Fixed styles, so one algorithm looks the same in every figure of a report.
_FIXED = {"moghs": ("C0", "o"), "dweights": ("C1", "s"), "ghs": ("C2", "^"), "random": ("C7", "x")}
_FREE_COLOURS = ["C3", "C4", "C5", "C6", "C8", "C9"]
_FREE_MARKERS = ["D", "v", "P", "*", "<", ">", "h"]


def _styles(labels: Sequence[str]) -> dict[str, tuple[str, str]]:
    """(colour, marker) per label: fixed for the common names, the free cycle for the rest."""
    free = zip(itertools.cycle(_FREE_COLOURS), itertools.cycle(_FREE_MARKERS))
    return {lab: _FIXED.get(lab.strip().lower()) or next(free) for lab in labels}


def _wrap(text: str) -> str:
    return textwrap.fill(str(text), _WRAP, break_long_words=True) if text else ""


def _points(arr: object, m: int, name: str) -> np.ndarray:
    """``arr`` as float [n, m]; empty is fine (an algorithm without a valid design), a flat vector is not."""
    a = np.asarray(arr, dtype=np.float64)
    if a.size == 0:
        return np.empty((0, m))
    if a.ndim != 2 or a.shape[1] != m:
        raise ValueError(f"{name}: expected points of shape [n, {m}] (one column per objective), "
                         f"got shape {a.shape}")
    return a


def _save(fig: Figure, out_stem: str | Path) -> list[Path]:
    stem = Path(out_stem)
    if stem.suffix.lower() in (".png", ".svg"):  # tolerate a stem given as a file name
        stem = stem.with_suffix("")
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [Path(f"{stem}.png"), Path(f"{stem}.svg")]
    FigureCanvasAgg(fig)
    # A fixed hash salt and no date keep the SVG byte-identical between reruns.
    with matplotlib.rc_context({"svg.hashsalt": "moghs"}):
        fig.savefig(paths[0], dpi=DPI)
        fig.savefig(paths[1], metadata={"Date": None})
    return paths


def _staircase(ax, ref2: np.ndarray) -> None:
    """The attainment boundary of ``ref2`` [r, 2], drawn out to the current axis limits.

    For maximisation the region the front dominates is ``{z : some r >= z}``;
    its upper-right boundary runs left-to-right through the non-dominated
    points sorted by x, dropping to the next point's y at each x.
    """
    if len(ref2) == 0:
        return
    nd = ref2[non_dominated(ref2)]
    nd = nd[np.argsort(nd[:, 0], kind="stable")]
    xlim, ylim = ax.get_xlim(), ax.get_ylim()
    xs = np.concatenate([[xlim[0]], np.repeat(nd[:, 0], 2)])
    ys = np.concatenate([np.repeat(nd[:, 1], 2), [ylim[0]]])
    ax.plot(xs, ys, color="k", lw=1.0, alpha=0.7, zorder=1)
    ax.set_xlim(xlim)
    ax.set_ylim(ylim)


def _scatter(ax, fronts, reference, styles, dims, objectives) -> None:
    for label, pts in fronts.items():
        colour, marker = styles[label]
        ax.scatter(*pts[:, dims].T, color=colour, marker=marker, s=22, alpha=0.8,
                   label=_front_label(label, pts), zorder=3)
    ax.scatter(*reference[:, dims].T, facecolors="none", edgecolors="k", s=70, lw=1.0,
               label=_wrap(f"reference front ({len(reference)})"), zorder=2)
    size = "small" if len(dims) == 3 else None
    ax.set_xlabel(_wrap(objectives[dims[0]]), fontsize=size)
    ax.set_ylabel(_wrap(objectives[dims[1]]), fontsize=size)
    if len(dims) == 3:
        ax.set_zlabel(_wrap(objectives[dims[2]]), fontsize=size)
    else:
        _staircase(ax, reference[:, dims])
        ax.grid(alpha=0.3)


def _inputs(fronts, reference, objectives) -> tuple[list[str], np.ndarray, dict[str, np.ndarray]]:
    """(objective names, reference [r, m], fronts [n, m] by label), checked against each other."""
    objectives = [str(o) for o in objectives]
    m = len(objectives)
    if m < 2:
        raise ValueError(f"objectives: need at least 2 objective names, got {m}")
    ref = _points(reference, m, "reference")
    return objectives, ref, {str(k): _points(v, m, f"fronts[{k!r}]") for k, v in fronts.items()}


def _front_label(label: str, pts: np.ndarray) -> str:
    return _wrap(f"{label} ({len(pts)})" if len(pts) else f"{label} (no valid design)")


def _scatter_matrix(pts, ref, styles, objectives, title) -> Figure:
    """Objective j (column) against each later objective i (row): the lower triangle of all pairs.

    The panels of a column share their x axis and those of a row their y
    axis, so a design can be followed across panels by eye; the empty upper
    triangle holds the legend. Staircases are drawn after every point, when
    the shared limits are final (a staircase runs out to the axis limits).
    """
    k = len(objectives) - 1
    fig = Figure(figsize=(2.7 * k + 0.8, 2.5 * k + 0.8), layout="constrained")
    grid = fig.add_gridspec(k, k)
    axes = {}
    for r in range(k):  # row r: objective r + 1 on y
        for c in range(r + 1):  # column c: objective c on x
            ax = fig.add_subplot(grid[r, c], sharex=axes.get((c, c)), sharey=axes.get((r, 0)))
            axes[(r, c)] = ax
            for label, p in pts.items():
                colour, marker = styles[label]
                ax.scatter(p[:, c], p[:, r + 1], color=colour, marker=marker, s=14, alpha=0.8,
                           label=_front_label(label, p), zorder=3)
            ax.scatter(ref[:, c], ref[:, r + 1], facecolors="none", edgecolors="k", s=45, lw=0.8,
                       label=_wrap(f"reference front ({len(ref)})"), zorder=2)
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize="x-small")
            if r == k - 1:
                ax.set_xlabel(_wrap(objectives[c]), fontsize="small")
            else:
                ax.tick_params(labelbottom=False)
            if c == 0:
                ax.set_ylabel(_wrap(objectives[r + 1]), fontsize="small")
            else:
                ax.tick_params(labelleft=False)
    for (r, c), ax in axes.items():
        _staircase(ax, ref[:, [c, r + 1]])
    handles, labels = axes[(0, 0)].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper right", fontsize="small")
    fig.suptitle(textwrap.fill(title or "Pareto fronts", 80))
    return fig


def plot_fronts(fronts: dict[str, np.ndarray], reference: np.ndarray, objectives: Sequence[str],
                out_stem: str | Path, title: str = "") -> list[Path]:
    """Scatter each algorithm's front against the reference front; returns [png, svg].

    With m = 2 one panel; m = 3 a 3-D view plus the three pairwise
    projections; m >= 4 a scatter matrix of every pair (:func:`_scatter_matrix`).
    In every 2-D panel the black staircase is the boundary of what the
    reference front attains in that projection (the projection of the
    dominated region is the region the projected points dominate, so the
    staircase is exact there too). Legend entries carry each front's size, so
    an empty front still shows up.
    """
    objectives, ref, pts = _inputs(fronts, reference, objectives)
    m = len(objectives)
    styles = _styles(list(pts))
    pairs = list(itertools.combinations(range(m), 2))

    if m >= 4:
        return _save(_scatter_matrix(pts, ref, styles, objectives, title), out_stem)
    if m == 2:
        fig = Figure(figsize=(7.5, 5.0), layout="constrained")
        axes = [fig.add_subplot(1, 1, 1)]
    else:
        fig = Figure(figsize=(11.0, 9.0), layout="constrained")
        ax3 = fig.add_subplot(2, 2, 1, projection="3d")
        ax3.set_box_aspect(None, zoom=0.8)  # room for the axis labels inside the grid cell
        _scatter(ax3, pts, ref, styles, (0, 1, 2), objectives)
        axes = [fig.add_subplot(2, 2, i) for i in (2, 3, 4)]
    for ax, dims in zip(axes, pairs):
        _scatter(ax, pts, ref, styles, dims, objectives)

    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right upper", fontsize="small")
    fig.suptitle(textwrap.fill(title or "Pareto fronts", 80))
    return _save(fig, out_stem)


def plot_parallel(fronts: dict[str, np.ndarray], reference: np.ndarray, objectives: Sequence[str],
                  out_stem: str | Path, title: str = "") -> list[Path]:
    """Parallel coordinates of each algorithm's front over the reference front; returns [png, svg].

    One vertical axis per objective and one polyline per point, so a
    trade-off among any number of objectives shows as crossing lines. Each
    axis runs from the smallest to the largest value of all points drawn in
    that objective (both printed at its ends): objectives of very different
    magnitudes share one figure, and a constant objective sits at mid-height.
    The reference front is drawn as broad pale lines underneath.
    """
    return _save(_parallel_figure(*_inputs(fronts, reference, objectives), title), out_stem)


def _parallel_figure(objectives: list[str], ref: np.ndarray, pts: dict[str, np.ndarray],
                     title: str) -> Figure:
    m = len(objectives)
    styles = _styles(list(pts))
    every = np.concatenate([ref, *pts.values()], axis=0)
    lo = every.min(axis=0) if len(every) else np.zeros(m)
    hi = every.max(axis=0) if len(every) else np.ones(m)
    span = hi - lo

    def scaled(a: np.ndarray) -> np.ndarray:
        out = np.full(a.shape, 0.5)
        varies = span > 0
        out[:, varies] = (a[:, varies] - lo[varies]) / span[varies]
        return out

    x = np.arange(m)
    fig = Figure(figsize=(max(7.5, 1.3 * m + 4.0), 5.0), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    for i in x:
        ax.axvline(i, color="0.55", lw=0.8, zorder=0)
    for label, p in pts.items():
        colour, marker = styles[label]
        if len(p):
            ax.plot(x, scaled(p).T, color=colour, marker=marker, ms=4, lw=1.0, alpha=0.75, zorder=3)
        ax.plot([], [], color=colour, marker=marker, ms=4, lw=1.0, label=_front_label(label, p))
    # a colour of no algorithm (random is grey), broad and pale so the fronts stay on top
    ref_style = {"color": "#e0a800", "lw": 4.0, "alpha": 0.35, "solid_capstyle": "round"}
    if len(ref):
        ax.plot(x, scaled(ref).T, zorder=1, **ref_style)
    ax.plot([], [], label=_wrap(f"reference front ({len(ref)})"), **ref_style)
    for i in x:
        ax.text(i, 1.03, f"{hi[i]:.4g}", ha="center", va="bottom", fontsize="x-small")
        ax.text(i, -0.03, f"{lo[i]:.4g}", ha="center", va="top", fontsize="x-small")
    ax.set_xticks(x, [_wrap(o) for o in objectives], fontsize="small")
    ax.set_xlim(-0.2, m - 0.8)
    ax.set_ylim(-0.12, 1.12)
    ax.set_yticks([])
    ax.set_ylabel(_wrap("each axis: minimum (bottom) to maximum (top)"), fontsize="small")
    for side in ("top", "right", "left"):
        ax.spines[side].set_visible(False)
    fig.legend(loc="outside right upper", fontsize="small")
    fig.suptitle(textwrap.fill(title or "Pareto fronts, parallel coordinates", 80))
    return fig


@dataclasses.dataclass(frozen=True)
class Plot:
    """One written figure; ``key`` says which (front, parallel, hv) to a page that shows it."""
    key: str
    png: Path
    svg: Path

    @property
    def paths(self) -> list[Path]:
        return [self.png, self.svg]


def plot_comparison(fronts: dict[str, np.ndarray], reference: np.ndarray, objectives: Sequence[str],
                    curves: dict[str, Sequence[np.ndarray]], out_dir: str | Path, title: str = "",
                    hv_label: str = HV_LABEL) -> list[Plot]:
    """Every figure of a comparison, in reading order: fronts, parallel coordinates (m >= 4), HV.

    ``moghs compare``/``metrics`` and the HTML report both call this, so they
    draw the same figures into the same files (``front``, ``parallel``,
    ``hypervolume``, each .png and .svg, in ``out_dir``).
    """
    out_dir = Path(out_dir)
    figures = [Plot("front", *plot_fronts(fronts, reference, objectives, out_dir / "front", title))]
    if len(objectives) >= 4:
        figures.append(Plot("parallel", *plot_parallel(fronts, reference, objectives,
                                                       out_dir / "parallel", title)))
    figures.append(Plot("hv", *plot_hypervolume(curves, out_dir / "hypervolume", title, hv_label)))
    return figures


def plot_hypervolume(curves: dict[str, Sequence[np.ndarray]], out_stem: str | Path,
                     title: str = "", ylabel: str = "hypervolume") -> list[Path]:
    """Hypervolume against evaluations per algorithm: the mean over seeds and a min–max band.

    The band is min..max over seeds rather than mean ± std: with the 3–5
    seeds of a comparison the std is a poor estimate, while the range shows
    exactly what the runs did (and collapses onto the line for one seed).
    Seeds of unequal length (a run still going, a crashed seed): mean and
    band cover only the episodes every seed reached, so no value is invented;
    the longer seeds' later episodes are drawn as thin lines of the same
    colour. Carrying the last value forward instead would bend the mean
    towards a stalled curve and look like stagnation.
    """
    data: dict[str, list[np.ndarray]] = {}
    for label, seeds in curves.items():
        arrs = [np.asarray(s, dtype=np.float64) for s in seeds]
        for i, a in enumerate(arrs):
            if a.ndim != 1:
                raise ValueError(f"curves[{label!r}][{i}]: expected a 1-D array (hypervolume "
                                 f"after each evaluation) per seed, got shape {a.shape}")
        data[str(label)] = [a for a in arrs if len(a)]
    styles = _styles(list(data))

    fig = Figure(figsize=(8.0, 5.0), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    drawn: list[np.ndarray] = []  # every series on the axes, for the zoom
    for label, arrs in data.items():
        colour = styles[label][0]
        if not arrs:
            ax.plot([], [], color=colour, label=_wrap(f"{label} (no data)"))
            continue
        common = min(len(a) for a in arrs)
        stack = np.stack([a[:common] for a in arrs])
        x = np.arange(1, common + 1)
        ax.plot(x, stack.mean(axis=0), color=colour, lw=1.8,
                label=_wrap(f"{label} ({len(arrs)} seed{'s' if len(arrs) > 1 else ''})"))
        drawn.append(stack.mean(axis=0))
        if len(arrs) > 1:
            ax.fill_between(x, stack.min(axis=0), stack.max(axis=0), color=colour, alpha=0.2, lw=0)
            drawn += [stack.min(axis=0), stack.max(axis=0)]
        for a in arrs:
            if len(a) > common:  # start at the last common episode so the line joins up
                ax.plot(np.arange(common, len(a) + 1), a[common - 1:], color=colour, lw=0.8, alpha=0.6)
                drawn.append(a)
    zoom = zoomed_limits(drawn)
    if zoom is not None:
        (lo, hi), skip, first = zoom
        ax.set_ylim(lo, hi)
        ax.text(0.99, 0.02, f"y axis zoomed: the curves rise from {first:.4g} over the first "
                f"{skip} evaluations", transform=ax.transAxes, ha="right", va="bottom",
                fontsize="x-small", color="0.35")
    ax.set_xlabel("evaluations (one per episode where --batch is 1)")
    ax.set_ylabel(_wrap(ylabel))
    ax.grid(alpha=0.3)
    fig.legend(loc="outside right upper", fontsize="small",
               title="line: mean\nband: min–max\nover common evaluations", title_fontsize="x-small")
    fig.suptitle(textwrap.fill(title or "Hypervolume", 80))
    return _save(fig, out_stem)


ZOOM_SKIP = 0.05  # the fraction of the evaluations left out of the zoomed y range


def zoomed_limits(series: Sequence[np.ndarray]) -> tuple[tuple[float, float], int, float] | None:
    """((low, high), skip, first): y limits that leave out the first ``skip`` evaluations'
    climb, and the lowest value it starts from; None when zooming would show no more.

    A hypervolume curve jumps in its first evaluations to near its final value (on
    flat-design the single-link robot alone gives 40 of 41), and an axis from 0 then
    draws every algorithm on one flat line: the differences a comparison is about are
    the last few per cent of the range. The zoom is taken only when that climb is more
    than the whole remaining spread, and the plot says so.
    """
    series = [np.asarray(a, dtype=np.float64) for a in series if len(a)]
    if not series:
        return None
    longest = max(len(a) for a in series)
    skip = max(1, int(np.ceil(ZOOM_SKIP * longest)))
    later = [a[skip:] for a in series if len(a) > skip]
    if not later:
        return None
    lo = min(float(a.min()) for a in later)
    hi = max(float(a.max()) for a in series)
    first = min(float(a.min()) for a in series)
    spread = hi - lo
    if spread <= 0 or lo - first <= spread:
        return None
    return (lo - 0.08 * spread, hi + 0.05 * spread), skip, first


def hypervolume_curve(points: np.ndarray, ref: np.ndarray | None = None, every: int = 1) -> np.ndarray:
    """``curve[k-1]`` = HV of the front of ``points[:k]`` [n, m] (maximisation), k = 1..n.

    The hypervolume is recomputed only when a point enters the running front,
    since a dominated or repeated point cannot change it. With ``every > 1``
    it is evaluated only after episodes ``every, 2·every, …`` and the last
    one, and each entry holds the value of the latest evaluation at or before
    it (0 before the first): a lower bound that is exact at those episodes,
    so the curve stays non-decreasing and always ends at the full front's HV.
    ``ref`` is the metrics module's reference point (default: the origin).
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] < 1:
        raise ValueError(f"points: expected an array [n, m] in evaluation order, got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("points must be finite")
    if isinstance(every, bool) or int(every) != every or every < 1:
        raise ValueError(f"every must be a positive integer, got {every!r}")
    every = int(every)
    n, m = p.shape
    # metrics.hypervolume checks ref only for a non-empty set: probe it once here.
    hypervolume(np.zeros((1, m)), ref)
    curve = np.zeros(n)
    front, hv, stale = np.empty((0, m)), 0.0, False
    for k in range(n):
        front, added = merge_front(front, p[k:k + 1])
        stale = stale or len(added) > 0
        if stale and ((k + 1) % every == 0 or k == n - 1):
            hv, stale = hypervolume(front, ref), False
        curve[k] = hv
    return curve
