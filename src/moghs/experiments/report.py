"""A static HTML report of a run or an experiment: table, plots, one card per Pareto design.

The page is meant to be opened straight from the file system, mailed as a zip
or put on any static host, so it loads nothing from a server or the network:
styles are inline, images and files sit beside ``index.html`` and are linked
by relative paths.

Motion videos replay planner inputs. Runs store rewards, not inputs, so the
report plans each design's motion again with the seed and planner preset the
run used for that evaluation; the planner is deterministic, so this is the
motion that earned the stored reward (each card shows both numbers, and a
difference is flagged).
"""

from __future__ import annotations

import dataclasses
import html
import json
import math
import shutil
from pathlib import Path
from typing import Callable

import numpy as np

from moghs.errors import MoghsError
from . import metrics as M
from .plots import Plot, plot_comparison
from .results import (LABELS, METRIC_NAMES, RUN_RULE, SHORT_LABELS, MetricsResult, compute_metrics,
                      world_version_note)
from .runs import RunSummary, hypervolume_after_each, invalid_reward, read_run
from .store import RunError, RunStore, current_world_version

VIDEO_EVERY = 16  # physics steps per video frame: 240 Hz / 16 = 15 frames per second of motion
VIDEO_FPS = 15
STILL_SIZE = (480, 360)
VIDEO_SIZE = (320, 240)
MIN_CARDS = 6


class ReportError(MoghsError, ValueError):
    pass


@dataclasses.dataclass
class Card:
    key: str
    rules: list[int]
    rewards: list[float]
    seeds: list[int]  # per objective, the planner seed of the evaluation that scored `rewards`
    found_by: list[str]
    settings: dict  # the settings of the run the seeds come from
    files: dict = dataclasses.field(default_factory=dict)  # name -> relative path
    replayed: dict = dataclasses.field(default_factory=dict)  # task -> reward of the re-planned motion
    notes: list[str] = dataclasses.field(default_factory=list)


def _best_evaluations(path: Path) -> dict[str, tuple[np.ndarray, list[int], list[int], bool]]:
    """Per design: (best vector, seed per objective, rules, valid) over the run's evaluations.

    A re-evaluated design's stored vector is the component-wise best of its
    evaluations, so objective i is re-planned with the seed that earned value i
    (the first such evaluation on ties).
    """
    store = RunStore.open(path, readonly=True)
    try:
        sentinel = invalid_reward(store.settings)
        best: dict[str, tuple[np.ndarray, list[int], list[int], bool]] = {}
        for ev in store.evaluations():
            v = ev.outcome.vector(sentinel)
            if ev.key not in best:
                best[ev.key] = (v, list(ev.seeds), list(ev.rules), ev.outcome.valid)
                continue
            old, seeds, rules, valid = best[ev.key]
            best[ev.key] = (np.maximum(old, v),
                            [new if better else s for new, s, better in zip(ev.seeds, seeds, v > old)],
                            rules, valid or ev.outcome.valid)
        return best
    finally:
        store.close()


def _best_seeds(path: Path) -> dict[str, list[int]]:
    return {k: seeds for k, (_, seeds, _, _) in _best_evaluations(path).items()}


def _runner_up_cards(runs: list[tuple[str, RunSummary]], exclude: set[str], n: int) -> list[Card]:
    """The best designs off the front: the next non-dominated layers of all valid designs.

    A short run's front can hold one or two designs, too few to see what the
    search found; the layers behind it show the runners-up in the same order
    of merit.
    """
    import moocore
    pool: dict[str, Card] = {}
    for label, s in runs:
        for key, (vec, seeds, rules, valid) in _best_evaluations(s.path).items():
            if not valid or key in exclude:
                continue
            if key in pool:
                pool[key].found_by.append(label)
            else:
                pool[key] = Card(key, rules, [float(x) for x in vec], seeds, [label], s.settings)
    keys, out = list(pool), []
    while keys and len(out) < n:
        pts = np.array([pool[k].rewards for k in keys])
        nd = moocore.is_nondominated(pts, maximise=True, keep_weakly=True)
        layer = sorted((pool[k] for k, f in zip(keys, nd) if f), key=lambda c: [-v for v in c.rewards])
        out += layer[:n - len(out)]
        keys = [k for k, f in zip(keys, nd) if not f]
    return out


def _cards_from_runs(runs: list[tuple[str, RunSummary]], front: np.ndarray) -> list[Card]:
    """Designs on ``front``, one card per design key, with who found them."""
    cards: dict[str, Card] = {}
    on_front = {tuple(np.round(p, 12)) for p in front}
    for label, s in runs:
        store = RunStore.open(s.path, readonly=True)
        try:
            members = store.pareto_members()
        finally:
            store.close()
        seeds = _best_seeds(s.path)
        for key, rules, vec in members:
            if tuple(np.round(np.asarray(vec, dtype=float), 12)) not in on_front:
                continue
            if key in cards:  # the rewards, seeds and settings stay those of the first run
                cards[key].found_by.append(label)
                continue
            cards[key] = Card(key, list(rules), list(vec), seeds.get(key, []), [label], s.settings)
    return sorted(cards.values(), key=lambda c: [-v for v in c.rewards])


def _spread(cards: list[Card], n: int) -> list[Card]:
    """At most n cards, spread evenly along the (sorted) front, keeping both ends."""
    if len(cards) <= n:
        return cards
    idx = np.unique(np.round(np.linspace(0, len(cards) - 1, n)).astype(int))
    return [cards[i] for i in idx]


def _render_card(card: Card, out: Path, videos: bool, threads: int,
                 log: Callable[[str], None]) -> None:
    from moghs.control.config import planner_preset
    from moghs.control.trajectory import replay_states
    from moghs.grammar import load_grammar
    from moghs.robot import build_normalized_robot, export_mjcf, presimulate
    from moghs.sim.render import RenderError, render_frames, render_still, write_video
    from moghs.sim.world import build_world
    from moghs.tasks import TASKS, get_task

    d = out / "designs" / card.key
    d.mkdir(parents=True, exist_ok=True)
    settings = card.settings
    robot = build_normalized_robot(load_grammar(settings.get("grammar", "terrestrial")).derive(card.rules))
    pre = presimulate(robot)
    export_mjcf(robot, d / "robot.xml", spawn=pre.spawn)
    card.files["mjcf"] = f"designs/{card.key}/robot.xml"
    # Mock objectives (tests) are not registered tasks: they get a still, no motion.
    tasks = [get_task(t) if t in TASKS else None for t in settings["tasks"]]
    mpc = [(i, t) for i, t in enumerate(tasks) if t is not None and t.kind == "mpc"]
    try:
        world = mpc[0][1].build_world(robot, pre) if mpc else build_world(robot, "flat", presim=pre)
        render_still(world, d / "design.png", *STILL_SIZE)
        card.files["still"] = f"designs/{card.key}/design.png"
    except RenderError as exc:
        card.notes.append(f"no render: {exc}")
        return
    if not videos:
        return
    planner = planner_preset(settings.get("preset", "paper"), settings.get("planner_overrides") or {})
    for i, task in mpc:
        if i >= len(card.seeds):
            continue
        log(f"  {card.key}: planning {task.name} (seed {card.seeds[i]})")
        result = task.evaluate(robot, pre, card.seeds[i], planner, threads)
        if result.inputs is None or len(result.inputs) == 0:
            card.notes.append(f"{task.name}: no motion ({result.reason or 'nothing planned'})")
            continue
        card.replayed[task.name] = result.reward
        world = task.build_world(robot, pre)
        states = replay_states(world, result.inputs, planner.interval, every=1)
        frames = render_frames(world, states, every=VIDEO_EVERY, width=VIDEO_SIZE[0],
                               height=VIDEO_SIZE[1])
        write_video(frames, d / f"{task.name}.gif", fps=VIDEO_FPS)
        card.files[f"video:{task.name}"] = f"designs/{card.key}/{task.name}.gif"
        stored = card.rewards[i]
        if result.reward is None or not math.isclose(result.reward, stored, rel_tol=1e-6, abs_tol=1e-9):
            card.notes.append(f"{task.name}: the re-planned motion scores "
                              f"{'invalid' if result.reward is None else f'{result.reward:.4f}'}, "
                              f"the run recorded {stored:.4f} (a different machine or library "
                              "version?)")


# -- sources -----------------------------------------------------------------
@dataclasses.dataclass
class Source:
    kind: str  # "experiment" or "run"
    title: str
    objectives: list[str]
    runs: list[tuple[str, RunSummary]]  # label -> summary
    metrics: MetricsResult | None  # experiments only
    reference: np.ndarray


def _load(path: Path) -> Source:
    from .compare import Experiment, ExperimentError
    if (path / "compare.json").is_file():
        try:
            exp = Experiment.open(path)
            res = compute_metrics(exp)
        except ExperimentError as exc:
            raise ReportError(str(exc)) from None
        runs = [(f"{a} s{s}", summ) for a, s, summ in exp.summaries()]
        return Source("experiment", f"{res.combo}: {', '.join(res.objectives)}",
                      list(res.objectives), runs, res, res.reference_front)
    try:
        s = read_run(path)
    except RunError as exc:
        raise ReportError(f"{path} is neither a run nor an experiment directory ({exc})") from None
    label = f"{s.settings['algo']} s{s.settings['seed']}"
    return Source("run", f"{label}: {', '.join(s.settings['tasks'])}", list(s.settings["tasks"]),
                  [(label, s)], None, s.front)


# -- plots -------------------------------------------------------------------
def _plots(src: Source, out: Path) -> list[Plot]:
    if src.metrics is not None:  # an experiment's metrics already hold its fronts and curves
        fronts, curves = src.metrics.algorithm_fronts(), src.metrics.curves()
    else:
        (_, s), = src.runs
        fronts = {s.settings["algo"]: s.front}
        curves = {s.settings["algo"]: [np.asarray(hypervolume_after_each(s), dtype=float)]}
    return plot_comparison(fronts, src.reference, src.objectives, curves, out / "plots",
                           title=src.title)


def _figures_html(plots: list[Plot], src: Source, out: Path) -> str:
    m = len(src.objectives)
    shape = {2: "", 3: ": a 3-D view and the three pairwise projections"}.get(
        m, f": every pair of the {m} objectives")
    what = (f"Pareto front per algorithm (union over seeds) and the reference front "
            f"({len(src.reference)} designs)" if src.kind == "experiment"
            else f"The run's Pareto front ({len(src.reference)} designs)")
    captions = {
        "front": (f"{what}{shape}; the staircase is the boundary of what the "
                  f"{'reference ' if src.kind == 'experiment' else ''}front attains.",
                  "Pareto fronts"),
        "parallel": (f"The same fronts in parallel coordinates: one line per design across all "
                     f"{m} objectives, each axis from its minimum to its maximum.",
                     "Pareto fronts in parallel coordinates"),
        "hv": ("Hypervolume (reference point: origin) after each evaluation (each episode where "
               "a run evaluates one design per episode): mean and min–max over seeds.",
               "hypervolume against evaluations"),
    }
    html_ = []
    for fig in plots:
        caption, alt = captions[fig.key]
        png, svg = (p.relative_to(out).as_posix() for p in fig.paths)
        html_.append(f'<figure><a href="{_e(svg)}"><img id="{fig.key}-plot" src="{_e(png)}" '
                     f'alt="{_e(alt)}"></a><figcaption>{_e(caption)}</figcaption></figure>')
    return "\n".join(html_)


# -- HTML --------------------------------------------------------------------
_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;margin:2rem auto;max-width:72rem;
padding:0 1rem;color:#222;line-height:1.45}
h1{font-size:1.6rem;margin-bottom:.2rem} h2{margin-top:2rem;border-bottom:1px solid #ddd}
.sub{color:#666;margin-top:0} table{border-collapse:collapse;margin:.6rem 0}
th,td{border:1px solid #ccc;padding:.3rem .6rem;text-align:right} th{background:#f4f4f4}
td:first-child,th:first-child{text-align:left} .best{font-weight:bold;background:#eef7ee}
.plots{display:flex;flex-wrap:wrap;gap:1rem} .plots figure{margin:0;flex:1 1 30rem}
.plots img{width:100%;border:1px solid #eee}
.cards{display:grid;grid-template-columns:repeat(auto-fill,minmax(20rem,1fr));gap:1rem}
.card{border:1px solid #ccc;border-radius:6px;padding:.8rem;background:#fafafa}
.card img{width:100%;background:#fff;border:1px solid #eee}
.card code{display:block;font-size:.8rem;word-break:break-word;background:#fff;padding:.3rem}
.card table{width:100%;font-size:.9rem} .note{color:#a40;font-size:.85rem}
.rule{color:#555;font-size:.9rem}
"""


def _e(x) -> str:
    return html.escape(str(x))


def _num(v: float) -> str:
    if v is None or not math.isfinite(v):
        return "∞" if v is not None and v > 0 else "–"
    return f"{v:.4g}"


def _objectives_html(src: Source) -> str:
    """The best value each algorithm reached in every objective, and the reference front's.

    With four or more objectives the plots only show projections; this table
    states every objective's extreme outright.
    """
    fronts = src.metrics.algorithm_fronts() if src.metrics is not None else {}
    rows = [*fronts.items(), ("reference front", src.reference)]
    head = "".join(f"<th>best {_e(o)}</th>" for o in src.objectives)
    body = []
    for label, front in rows:
        best = front.max(axis=0) if len(front) else [None] * len(src.objectives)
        body.append(f"<tr><td>{_e(label)}</td><td>{len(front)}</td>"
                    + "".join(f"<td>{_num(b)}</td>" for b in best) + "</tr>")
    return (f"<table id='objectives'><tr><th>front</th><th>designs</th>{head}</tr>"
            f"{''.join(body)}</table>")


def _world_html(src: Source) -> str:
    """The world-version line of table.md: a warning where the runs are not all current."""
    if src.metrics is not None:
        note = src.metrics.world_note
    else:
        (label, s), = src.runs
        note = world_version_note({label: s.world_version} if s.uses_world else {},
                                  current_world_version())
    if note is None:  # the mock evaluator simulates no world
        return ""
    warn, text = note
    if warn:
        return f"<p class='note' id='world-version'><b>World version</b>: {_e(text)}</p>"
    return f"<p class='rule' id='world-version'>{_e(text)}</p>"


def _metrics_html(src: Source) -> str:
    if src.metrics is not None:
        res = src.metrics
        best = res.best
        several = len(res.summary) > 1
        rows = []
        for algo, s in res.summary.items():
            cells = "".join(
                f'<td class="{"best" if best[c] == algo and several else ""}">'
                f"{s.stats[c].text(_num)}</td>" for c in METRIC_NAMES)
            rows.append(f"<tr><td>{_e(algo)}</td><td>{s.runs}</td>{cells}"
                        f"<td>{s.compute_s.mean / 60:.1f} min</td></tr>")
        for algo, why in res.skipped.items():
            rows.append(f"<tr><td>{_e(algo)}</td><td>0</td>"
                        f"<td colspan='{len(METRIC_NAMES) + 1}'>skipped: {_e(why)}</td></tr>")
        head = "".join(f"<th>{_e(LABELS[c])}</th>" for c in METRIC_NAMES)
        prelim = ""
        if res.preliminary:
            prelim = f"<p class='note'>Preliminary: {_e(res.preliminary_note)}.</p>"
        per_run = "".join(
            f"<tr><td>{_e(r.run)}</td><td>{r.episodes_done}</td><td>{r.front_size}</td>"
            + "".join(f"<td>{_num(r.metric(c))}</td>" for c in METRIC_NAMES) + "</tr>"
            for r in res.runs)
        run_head = "".join(f"<th>{_e(SHORT_LABELS[c])}</th>" for c in METRIC_NAMES)
        return (f"{prelim}<table id='metrics'><tr><th>algorithm</th><th>runs</th>{head}"
                f"<th>compute / run</th></tr>{''.join(rows)}</table>"
                f"<details><summary>Per run</summary><table><tr><th>run</th><th>episodes</th>"
                f"<th>front</th>{run_head}</tr>{per_run}</table></details>"
                f"<h3>Best value per objective</h3>{_objectives_html(src)}"
                f"<p class='rule'>{_e(res.reference_rule)}</p>")
    (label, s), = src.runs
    best = s.front.max(axis=0) if len(s.front) else [float("nan")] * len(src.objectives)
    cells = "".join(f"<td>{_num(b)}</td>" for b in best)
    head = "".join(f"<th>best {_e(o)}</th>" for o in src.objectives)
    state = "complete" if s.complete else "in progress or interrupted"
    return (f"<table id='metrics'><tr><th>run</th><th>episodes</th><th>front</th><th>HV ↑</th>{head}"
            f"<th>compute</th></tr><tr><td>{_e(label)}</td>"
            f"<td>{s.episodes_done} / {s.settings['episodes']} ({state})</td><td>{len(s.front)}</td>"
            f"<td>{_num(M.hypervolume(s.front) if len(s.front) else 0.0)}</td>{cells}"
            f"<td>{s.compute_s / 60:.1f} min</td></tr></table>"
            f"<p class='rule'>{_e(RUN_RULE)}</p>")


def _card_html(card: Card, objectives: list[str], kind: str = "pareto") -> str:
    img = (f"<img src='{_e(card.files['still'])}' alt='render of design {_e(card.key)}'>"
           if "still" in card.files else "")
    rows = []
    for i, o in enumerate(objectives):
        extra = ""
        if o in card.replayed:
            r = card.replayed[o]
            extra = f" <small>(replayed: {_num(r) if r is not None else 'invalid'})</small>"
        rows.append(f"<tr><td>{_e(o)}</td><td>{_num(card.rewards[i])}{extra}</td></tr>")
    links = []
    if "mjcf" in card.files:
        links.append(f"<a href='{_e(card.files['mjcf'])}'>MJCF</a>")
    for name, rel in card.files.items():
        if name.startswith("video:"):
            links.append(f"<a href='{_e(rel)}'>motion on {_e(name[6:])}</a>")
    notes = "".join(f"<p class='note'>{_e(n)}</p>" for n in card.notes)
    return (f"<div class='card {kind}' id='d-{_e(card.key)}'>{img}<h3>{_e(card.key)}</h3>"
            f"<code>{_e(', '.join(map(str, card.rules)))}</code>"
            f"<table>{''.join(rows)}</table><p>found by {_e(', '.join(card.found_by))}</p>"
            f"<p>{' · '.join(links)}</p>{notes}</div>")


def _runner_up_html(cards: list[Card], objectives: list[str]) -> str:
    if not cards:
        return ""
    return ("<h2>Next best designs</h2><p class='rule'>The front is small, so the best designs "
            "behind it follow (the next non-dominated layers of all valid designs).</p>"
            f"<div class='cards'>{''.join(_card_html(c, objectives, 'runner-up') for c in cards)}</div>")


def write_report(source: str | Path, out: str | Path, videos: bool = True, max_cards: int = 12,
                 threads: int = 0, log: Callable[[str], None] = lambda s: None,
                 min_cards: int = MIN_CARDS) -> Path:
    """Write ``out/index.html`` (and its files) for a run or experiment directory.

    At most ``max_cards`` Pareto designs get a card; a front smaller than
    ``min_cards`` is followed by runners-up up to that number. A directory
    that cannot be written (read-only, full disk, a file in the way) is a
    :class:`ReportError` naming the path and the system's reason.
    """
    source, out = Path(source), Path(out)
    try:
        _check_out(out)
    except OSError as exc:
        raise ReportError(_write_error(out, exc)) from None
    src = _load(source)
    try:
        return _write(src, source, out, videos, max_cards, threads, log, min_cards)
    except OSError as exc:
        raise ReportError(_write_error(out, exc)) from None


def _check_out(out: Path) -> None:
    """Only a directory this module wrote (it holds report.json) is overwritten."""
    if not out.exists():
        return
    if not out.is_dir():
        raise ReportError(f"{out} is a file, not a directory; choose another -o")
    if not (out / "report.json").exists() and any(out.iterdir()):
        raise ReportError(f"{out} exists and is not a moghs report directory; choose another -o")


def _write_error(out: Path, exc: OSError) -> str:
    where = f" ({exc.filename})" if exc.filename and Path(exc.filename) != out else ""
    return f"cannot write the report to {out}: {exc.strerror or exc}{where}"


def _report_json(source: Path, src: Source, cards: list[Card], extra: list[Card]) -> str:
    return json.dumps(
        {"source": str(source), "kind": src.kind, "objectives": src.objectives,
         "cards": [dataclasses.asdict(c) | {"settings": None} for c in cards],
         "runners_up": [dataclasses.asdict(c) | {"settings": None} for c in extra]}, indent=1) + "\n"


def _write(src: Source, source: Path, out: Path, videos: bool, max_cards: int, threads: int,
           log: Callable[[str], None], min_cards: int) -> Path:
    if out.exists():  # an earlier report of the same kind: replace its files
        for sub in ("designs", "plots"):
            shutil.rmtree(out / sub, ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)
    # report.json first (without cards yet): a report cut short by a full disk or Ctrl-C is
    # still recognised as ours, so running the command again rewrites it in place.
    (out / "report.json").write_text(_report_json(source, src, [], []))
    log("plots")
    plots = _plots(src, out)
    candidates = _cards_from_runs(src.runs, src.reference)
    cards = _spread(candidates, max_cards)
    extra = _runner_up_cards(src.runs, {c.key for c in candidates},
                             max(0, min(min_cards, max_cards) - len(cards)))
    for k, card in enumerate(cards):
        log(f"design {k + 1}/{len(cards)}: {card.key}")
        _render_card(card, out, videos, threads, log)
    for k, card in enumerate(extra):
        log(f"runner-up {k + 1}/{len(extra)}: {card.key}")
        _render_card(card, out, videos, threads, log)
    settings = src.runs[0][1].settings
    scored = ("mock evaluator" if settings.get("evaluator") == "mock"
              else f"planner preset {settings.get('preset')}")
    subtitle = (f"{_e(src.kind)} <code>{_e(source)}</code> · grammar {_e(settings.get('grammar'))} · "
                f"{_e(scored)} · {len(src.runs)} run(s)")
    shown = "" if len(cards) == len(candidates) else f" ({len(cards)} of {len(candidates)} shown)"
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>moghs report: {_e(src.title)}</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<link rel="icon" href="data:,">
<style>{_CSS}</style></head><body>
<h1>{_e(src.title)}</h1><p class="sub">{subtitle}</p>{_world_html(src)}
<h2>Metrics</h2>{_metrics_html(src)}
<h2>Pareto fronts</h2><div class="plots">
{_figures_html(plots, src, out)}</div>
<h2>Pareto designs{shown}</h2><div class="cards">{''.join(_card_html(c, src.objectives) for c in cards)}</div>
{_runner_up_html(extra, src.objectives)}
<p class="rule">Generated by moghs. Motions are re-planned with each design's recorded seed and the run's planner preset, then replayed.</p>
</body></html>
"""
    (out / "index.html").write_text(page)
    (out / "report.json").write_text(_report_json(source, src, cards, extra))
    return out / "index.html"
