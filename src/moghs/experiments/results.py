"""An experiment's metrics as one typed result, and every file written from it.

:func:`compute_metrics` scores each run of an experiment against the reference
set R (the Pareto front of the union of all runs, spec search.md §6) and
returns a :class:`MetricsResult`. Everything that shows those numbers reads
that one object: ``table.md``, ``table.csv``, ``metrics.json``, the plots and
the HTML report (``report.py``), so no reader can pick a different key or
recompute a statistic its own way. ``metrics.json`` is
:meth:`MetricsResult.to_json`, and :meth:`MetricsResult.from_json` reads it
back into the same object, so a table made from the file equals the table made
from the computation.

World versions: every run records the world version its rewards were measured
in (``moghs.sim.world.WORLD_VERSION``; runs that record none are version 1).
A change of the world changes every planner reward and the passive height
reward, so ``table.md`` and the report say which version made the table, and
warn when its runs mix versions or are not of the version this moghs simulates.
Runs of the mock evaluator simulate nothing and carry no version.
``metrics.json`` records each run's version, their set and the version of the
moghs that computed it (a metrics.json without them predates world versions: 1).

One run per algorithm: a sample standard deviation of one value is undefined.
``table.md`` and the report then show the value alone; ``metrics.json`` and
``table.csv`` keep ``std = 0`` so every cell stays a number (``n`` says there
was one run).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from moghs.errors import MoghsError

from . import metrics as M
from .store import UNRECORDED_WORLD_VERSION  # also that of a metrics.json made before them

if TYPE_CHECKING:  # compare.py re-exports this module's names, so it cannot be imported here
    from .compare import Experiment

METRIC_NAMES = ("hv", "gd", "igd", "igd_plus")
ALL_METRICS = (*METRIC_NAMES, "hv_min_ref")  # the order of metrics.json's summary and best
LOWER_IS_BETTER = {"hv": False, "hv_min_ref": False, "gd": True, "igd": True, "igd_plus": True}
LABELS = {"hv": "HV ↑", "hv_min_ref": "HV (min ref) ↑", "gd": "GD ↓", "igd": "IGD ↓",
          "igd_plus": "IGD+ ↓"}
SHORT_LABELS = {"hv": "HV", "gd": "GD", "igd": "IGD", "igd_plus": "IGD+"}

# The conventions behind the numbers, one sentence each: a single run's report
# states only the first two (it has no reference set and no seeds).
RULE_MAXIMISED = "All objectives are maximised."
RULE_HV = ("HV: hypervolume with the reference point at the origin; points are clipped at the "
           "reference point first (max(p, 0) per coordinate), so a point with a coordinate at or "
           "below 0 adds no volume.")
RULE_DISTANCES = ("GD, IGD, IGD+: Euclidean distances in the raw objective space to/from the "
                  "reference set R, the non-dominated points of the union of all runs' Pareto "
                  "fronts (every algorithm and seed).")
RULE_REEVALUATED = ("A design evaluated more than once counts with the component-wise best of "
                    "its evaluations.")
RULE_SPREAD = "Mean ± sample standard deviation over seeds."
RULE_ONE_SEED = "One seed: each value is that of the algorithm's run."
REFERENCE_RULE = " ".join((RULE_MAXIMISED, RULE_HV, RULE_DISTANCES, RULE_REEVALUATED, RULE_SPREAD))
REFERENCE_RULE_ONE_SEED = " ".join((RULE_MAXIMISED, RULE_HV, RULE_DISTANCES, RULE_REEVALUATED,
                                    RULE_ONE_SEED))
RUN_RULE = " ".join((RULE_MAXIMISED, RULE_HV))

MOCK_EVALUATOR = "mock"
WORLD_VERSION_WHY = "planner and height rewards differ between versions"


def world_version_note(versions: Mapping[str, int], current: int) -> tuple[bool, str] | None:
    """What a table says of its runs' world versions: ``(warn, text)``, or None if no run has one.

    ``versions`` maps each run that uses the world to the version it was made
    with; ``current`` is the version this moghs simulates. All runs current:
    ``(False, "World version 2.")``. Otherwise ``warn`` is True and the text
    names the versions (and, when they are mixed, which runs used which).
    """
    if not versions:
        return None
    by_version: dict[int, list[str]] = {}
    for run, v in versions.items():
        by_version.setdefault(int(v), []).append(run)
    if set(by_version) == {current}:
        return False, f"World version {current}."
    if len(by_version) == 1:
        (v,) = by_version
        return True, (f"made with world version {v}; this moghs simulates version {current} — "
                      f"{WORLD_VERSION_WHY}, so rerun before comparing with new results.")
    parts = [f"{v} ({', '.join(runs)})" for v, runs in sorted(by_version.items())]
    listed = ", ".join(parts[:-1]) + " and " + parts[-1]
    return True, (f"made with world versions {listed}; this moghs simulates version {current} — "
                  f"{WORLD_VERSION_WHY}, so these runs do not compare with one another: rerun "
                  f"those not made with version {current}.")


class MetricsFileError(MoghsError, ValueError):
    """A metrics.json that this version of moghs cannot read."""


def _number(value: Any) -> float:
    """A metric read from JSON: null stands for inf (an empty front's distances, see json_safe)."""
    return math.inf if value is None else float(value)


def json_safe(obj: Any) -> Any:
    """``obj`` with inf/NaN (an empty front's distances) as null: strict JSON for any reader.

    A :class:`MetricsResult` gives its metrics.json layout.
    """
    if isinstance(obj, MetricsResult):
        return obj.to_json()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


@dataclasses.dataclass(frozen=True)
class Stat:
    """One metric over an algorithm's seeds.

    ``mean`` is inf as soon as one of the ``n`` values is (an empty front has
    infinite distances, and averaging it away would flatter the algorithm);
    ``std``, ``min`` and ``max`` are over the finite values.
    """
    n: int
    mean: float
    std: float
    min: float
    max: float

    @classmethod
    def of(cls, values: Sequence[float]) -> "Stat":
        vals = [v for v in values if math.isfinite(v)]
        n = len(values)
        if not vals:
            return cls(n, math.inf, 0.0, math.inf, math.inf)
        arr = np.array(vals)
        mean = float(arr.mean()) if len(vals) == n else math.inf
        std = float(arr.std(ddof=1)) if len(vals) > 1 else 0.0
        return cls(n, mean, std, float(arr.min()), float(arr.max()))

    def text(self, fmt: Callable[[float], str]) -> str:
        """``mean ± std``, or the value alone for one run (no spread to show)."""
        return fmt(self.mean) if self.n == 1 else f"{fmt(self.mean)} ± {fmt(self.std)}"

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: Mapping) -> "Stat":
        return cls(int(data["n"]), *(_number(data[k]) for k in ("mean", "std", "min", "max")))


@dataclasses.dataclass(frozen=True, eq=False)
class RunMetrics:
    """One run's front and its metrics against R; the field order is metrics.json's."""
    algo: str
    seed: int
    run: str  # the run directory, relative to the experiment
    episodes_done: int
    complete: bool
    front_size: int
    hv: float
    hv_min_ref: float
    gd: float
    igd: float
    igd_plus: float
    compute_s: float  # design + evaluation + learning seconds
    world_version: int | None  # the world its rewards come from; None for the mock evaluator
    front: np.ndarray  # [front_size, m]

    def metric(self, name: str) -> float:
        if name not in ALL_METRICS:
            raise KeyError(f"unknown metric {name!r}; known: {', '.join(ALL_METRICS)}")
        return getattr(self, name)

    def as_dict(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["front"] = self.front.tolist()
        return out

    @classmethod
    def from_json(cls, data: Mapping, m: int, world_version: int | None = None) -> "RunMetrics":
        """``world_version``: the run's version where ``data`` has none (an older metrics.json)."""
        version = data.get("world_version", world_version)
        return cls(str(data["algo"]), int(data["seed"]), str(data["run"]), int(data["episodes_done"]),
                   bool(data["complete"]), int(data["front_size"]),
                   *(_number(data[k]) for k in ("hv", "hv_min_ref", "gd", "igd", "igd_plus")),
                   float(data["compute_s"]), None if version is None else int(version),
                   np.asarray(data["front"], dtype=float).reshape(-1, m))


@dataclasses.dataclass(frozen=True)
class AlgorithmSummary:
    """An algorithm's runs in one row of the table: a :class:`Stat` per metric."""
    runs: int
    stats: dict[str, Stat]  # metric name (ALL_METRICS) -> over the seeds
    compute_s: Stat

    def as_dict(self) -> dict:
        return {**{k: self.stats[k].as_dict() for k in ALL_METRICS}, "runs": self.runs,
                "compute_s": self.compute_s.as_dict()}

    @classmethod
    def from_json(cls, data: Mapping) -> "AlgorithmSummary":
        return cls(int(data["runs"]), {k: Stat.from_json(data[k]) for k in ALL_METRICS},
                   Stat.from_json(data["compute_s"]))


@dataclasses.dataclass(frozen=True, eq=False)
class MetricsResult:
    """Every number an experiment reports, with what it was computed from.

    ``upto`` is set for an equal-budget cut (every run as it stood after that
    many episodes; ``episodes`` is then the cut). ``missing`` lists planned runs
    that have not started; ``incomplete`` (derived) those short of the budget;
    ``left_out`` the unfinished runs that a ``complete_only`` computation set aside.
    ``current_world_version`` is the world version of the moghs that computed
    the metrics; each run has its own (``RunMetrics.world_version``).
    """
    combo: str
    objectives: tuple[str, ...]
    episodes: int
    seeds: tuple[int, ...]
    preset: str
    upto: int | None
    skipped: dict[str, str]  # algorithm -> why the protocol leaves it out
    reference_point: np.ndarray  # [m], of HV
    reference_rule: str
    reference_front: np.ndarray  # [r, m], R
    runs: tuple[RunMetrics, ...]
    summary: dict[str, AlgorithmSummary]  # in the order of the experiment's algorithms
    missing: tuple[str, ...]
    hv_curves: dict[str, dict[int, np.ndarray]]  # algorithm -> seed -> HV after each evaluation
    evaluator: str = "tasks"
    current_world_version: int = UNRECORDED_WORLD_VERSION
    left_out: tuple[str, ...] = ()

    @property
    def m(self) -> int:
        return len(self.objectives)

    @property
    def incomplete(self) -> list[str]:
        return [r.run for r in self.runs if not r.complete]

    @property
    def preliminary(self) -> bool:
        return bool(self.incomplete or self.missing or self.left_out)

    @property
    def preliminary_note(self) -> str:
        """What makes the results preliminary, for every table and report to say alike
        ("" when nothing does): only the parts that apply, never an empty list."""
        parts = []
        if self.incomplete:
            parts.append("incomplete runs " + ", ".join(self.incomplete))
        if self.left_out:
            parts.append("unfinished runs left out " + ", ".join(self.left_out))
        if self.missing:
            parts.append("not started " + ", ".join(self.missing))
        return "; ".join(parts)

    @property
    def best(self) -> dict[str, str]:
        """Per metric, the algorithm with the best mean (the first one on ties)."""
        out = {}
        for k in ALL_METRICS:
            sign = 1.0 if LOWER_IS_BETTER[k] else -1.0
            out[k] = min(self.summary, key=lambda a: sign * self.summary[a].stats[k].mean)
        return out

    @property
    def world_versions(self) -> tuple[int, ...]:
        """The world versions of the runs that use the world (none for the mock evaluator)."""
        return tuple(sorted({r.world_version for r in self.runs if r.world_version is not None}))

    @property
    def world_note(self) -> tuple[bool, str] | None:
        """``(warn, text)`` on the runs' world versions (:func:`world_version_note`)."""
        return world_version_note({r.run: r.world_version for r in self.runs
                                   if r.world_version is not None}, self.current_world_version)

    @property
    def evaluated_by(self) -> str:
        """How the designs were scored, in words: the mock evaluator has no planner to name."""
        if self.evaluator == MOCK_EVALUATOR:
            return "mock evaluator"
        return f"planner preset `{self.preset}`"

    def algorithm_fronts(self) -> dict[str, np.ndarray]:
        """Each algorithm's front: the non-dominated points of the union of its seeds' fronts."""
        per: dict[str, list[np.ndarray]] = {}
        for r in self.runs:
            per.setdefault(r.algo, []).append(r.front)
        return {a: M.reference_front(fs) for a, fs in per.items()}

    def curves(self) -> dict[str, list[np.ndarray]]:
        """Per algorithm, the HV-after-each-episode curve of every seed (what the HV plot draws)."""
        return {a: list(per_seed.values()) for a, per_seed in self.hv_curves.items()}

    # -- metrics.json ----------------------------------------------------------
    def to_json(self) -> dict:
        """The metrics.json layout (strict JSON: inf is null).

        ``evaluator`` is written only when it is not the default, so results of
        real experiments keep the layout they were published with. The world
        versions are always written (a file without them predates them).
        """
        out: dict[str, Any] = {"combo": self.combo, "objectives": list(self.objectives),
                               "episodes": self.episodes, "seeds": list(self.seeds),
                               "preset": self.preset}
        if self.evaluator != "tasks":
            out["evaluator"] = self.evaluator
        out |= {"current_world_version": self.current_world_version,
                "world_versions": list(self.world_versions)}
        out |= {"upto": self.upto, "skipped": dict(self.skipped),
                "reference_point": self.reference_point.tolist(),
                "reference_rule": self.reference_rule,
                "reference_front": self.reference_front.tolist(),
                "runs": [r.as_dict() for r in self.runs],
                "summary": {a: s.as_dict() for a, s in self.summary.items()},
                "best": self.best, "incomplete": self.incomplete, "missing": list(self.missing),
                "hv_curves": {a: {str(seed): c.tolist() for seed, c in per.items()}
                              for a, per in self.hv_curves.items()}}
        if self.left_out:  # only then, so that other files keep the layout they were made with
            out["left_out"] = list(self.left_out)
        return json_safe(out)

    @classmethod
    def from_json(cls, data: Mapping) -> "MetricsResult":
        try:
            m = len(data["objectives"])
            evaluator = str(data.get("evaluator", "tasks"))
            # a file without world versions was made before they existed: version 1
            old = None if evaluator == MOCK_EVALUATOR else UNRECORDED_WORLD_VERSION
            return cls(
                combo=str(data["combo"]), objectives=tuple(data["objectives"]),
                episodes=int(data["episodes"]), seeds=tuple(int(s) for s in data["seeds"]),
                preset=str(data["preset"]), upto=data["upto"], skipped=dict(data["skipped"]),
                reference_point=np.asarray(data["reference_point"], dtype=float),
                reference_rule=str(data["reference_rule"]),
                reference_front=np.asarray(data["reference_front"], dtype=float).reshape(-1, m),
                runs=tuple(RunMetrics.from_json(r, m, old) for r in data["runs"]),
                summary={a: AlgorithmSummary.from_json(s) for a, s in data["summary"].items()},
                missing=tuple(data["missing"]),
                hv_curves={a: {int(seed): np.asarray(c, dtype=float) for seed, c in per.items()}
                           for a, per in data["hv_curves"].items()},
                evaluator=evaluator,
                current_world_version=int(data.get("current_world_version",
                                                   UNRECORDED_WORLD_VERSION)),
                left_out=tuple(str(r) for r in data.get("left_out", ())))
        except (KeyError, TypeError, ValueError) as exc:
            raise MetricsFileError(f"not a metrics.json of this version of moghs "
                                   f"({type(exc).__name__}: {exc})") from None

    @classmethod
    def read(cls, path: str | Path) -> "MetricsResult":
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise MetricsFileError(f"{path}: cannot read metrics ({exc})") from None
        try:
            return cls.from_json(data)
        except MetricsFileError as exc:
            raise MetricsFileError(f"{path}: {exc}") from None


def compute_metrics(exp: "Experiment", upto: int | None = None,
                    complete_only: bool = False) -> MetricsResult:
    """Per-run and per-algorithm metrics against the union reference front, and HV curves.

    ``upto = k`` compares every run as it stood after k episodes (an equal
    budget for an unfinished experiment); the reference front is then that
    of the truncated runs. ``complete_only`` sets aside the runs short of the
    budget (or of the cut), so that a run still going neither pulls a mean nor
    moves the reference front; the result names them.
    """
    from .compare import ExperimentError
    from .runs import hypervolume_after_each
    from .store import current_world_version
    spec = exp.spec
    if upto is not None and not 1 <= upto <= spec.episodes:
        raise ExperimentError(f"upto must be between 1 and {spec.episodes}, got {upto}")
    summaries = exp.summaries()
    if upto is not None:
        summaries = [(a, s, summ.truncated(upto)) for a, s, summ in summaries]
    if not summaries:
        raise ExperimentError(f"{exp.root}: no run has started yet")
    started = {(a, s) for a, s, _ in summaries}
    left_out: list[str] = []
    if complete_only:
        left_out = [f"{a}-s{s}" for a, s, summ in summaries if not summ.complete]
        summaries = [(a, s, summ) for a, s, summ in summaries if summ.complete]
        if not summaries:
            raise ExperimentError(f"{exp.root}: no run is complete yet "
                                  f"({', '.join(left_out)} still going)")
    reference = M.reference_front([s.front for _, _, s in summaries])
    if len(reference) == 0:
        raise ExperimentError(f"{exp.root}: no run has a valid design yet")
    runs, curves = [], {}
    for algo, seed, s in summaries:
        vals = M.front_metrics(s.front, reference)
        curves.setdefault(algo, {})[seed] = np.asarray(hypervolume_after_each(s), dtype=float)
        runs.append(RunMetrics(algo, seed, str(s.path.relative_to(exp.root)), s.episodes_done,
                               s.complete, int(len(s.front)), vals["hv"], vals["hv_min_ref"],
                               vals["gd"], vals["igd"], vals["igd_plus"], s.compute_s,
                               s.world_version if s.uses_world else None,
                               np.asarray(s.front, dtype=float).reshape(-1, len(spec.tasks))))
    summary = {}
    for algo in dict.fromkeys(r.algo for r in runs):
        mine = [r for r in runs if r.algo == algo]
        summary[algo] = AlgorithmSummary(len(mine),
                                         {k: Stat.of([r.metric(k) for r in mine]) for k in ALL_METRICS},
                                         Stat.of([r.compute_s for r in mine]))
    missing = [f"{a}-s{s}" for a, s in spec.planned() if (a, s) not in started]
    return MetricsResult(
        combo=spec.combo, objectives=tuple(spec.tasks),
        episodes=spec.episodes if upto is None else upto, seeds=tuple(spec.seeds),
        preset=spec.preset, upto=upto, skipped=spec.skipped(),
        reference_point=np.zeros(len(spec.tasks)),
        reference_rule=REFERENCE_RULE if len(spec.seeds) > 1 else REFERENCE_RULE_ONE_SEED,
        reference_front=reference, runs=tuple(runs), summary=summary, missing=tuple(missing),
        hv_curves=curves, evaluator=spec.evaluator, current_world_version=current_world_version(),
        left_out=tuple(left_out))


# -- table.md ------------------------------------------------------------------
def seeds_text(seeds: Sequence[int]) -> str:
    return f"seed{'s' if len(seeds) > 1 else ''} {', '.join(map(str, seeds))}"


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return "∞"
    return f"{v:.4g}" if abs(v) < 1000 else f"{v:.1f}"


def table_markdown(res: MetricsResult) -> str:
    algos = list(res.summary)
    best = res.best
    cut = "" if res.upto is None else " (each run cut at this budget)"
    lines = [f"# {res.combo}: {', '.join(res.objectives)}", "",
             f"{res.episodes} episodes per run{cut}, {seeds_text(res.seeds)}, "
             f"{res.evaluated_by}. Reference set: {len(res.reference_front)} "
             "designs (Pareto front of the union of all runs).", ""]
    note = res.world_note
    if note is not None:
        warn, text = note
        lines += [f"**World version**: {text}" if warn else text, ""]
    if res.preliminary:
        lines += [f"**Preliminary**: {res.preliminary_note}.", ""]
    cols = METRIC_NAMES
    lines.append("| algorithm | runs | " + " | ".join(LABELS[c] for c in cols) + " | compute / run |")
    lines.append("|---|---|" + "---|" * len(cols) + "---|")
    for a in algos:
        s = res.summary[a]
        cells = []
        for c in cols:
            text = s.stats[c].text(_fmt)
            cells.append(f"**{text}**" if best[c] == a and len(algos) > 1 else text)
        lines.append(f"| {a} | {s.runs} | " + " | ".join(cells)
                     + f" | {s.compute_s.mean / 60:.1f} min |")
    for a, why in res.skipped.items():
        lines.append(f"| {a} | 0 | skipped: {why} |" + " |" * len(cols))
    lines += ["", "Per run:", "",
              "| run | episodes | front | " + " | ".join(SHORT_LABELS[c] for c in cols) + " | compute |",
              "|---|---|---|" + "---|" * len(cols) + "---|"]
    for r in res.runs:
        lines.append(f"| {r.run} | {r.episodes_done} | {r.front_size} | "
                     + " | ".join(_fmt(r.metric(c)) for c in cols)
                     + f" | {r.compute_s / 60:.1f} min |")
    lines += ["", res.reference_rule, ""]
    return "\n".join(lines)


# -- files -------------------------------------------------------------------
def results_dir(exp: "Experiment", res: MetricsResult) -> Path:
    """Where a result set lives: the experiment itself, or ``upto-K/`` for an equal-budget cut."""
    return exp.root if res.upto is None else exp.root / f"upto-{res.upto}"


CSV_STATS = ("mean", "std", "min", "max")


def write_results(exp: "Experiment", res: MetricsResult, plots: bool = True) -> list[Path]:
    root = results_dir(exp, res)
    root.mkdir(parents=True, exist_ok=True)
    out = []
    (root / "metrics.json").write_text(json.dumps(res.to_json(), indent=1, allow_nan=False) + "\n")
    out.append(root / "metrics.json")
    (root / "table.md").write_text(table_markdown(res))
    out.append(root / "table.md")
    with (root / "table.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["algorithm", "runs"] + [f"{k}_{s}" for k in ALL_METRICS for s in CSV_STATS]
                   + ["compute_s_mean"])
        for a, s in res.summary.items():
            w.writerow([a, s.runs] + [getattr(s.stats[k], x) for k in ALL_METRICS for x in CSV_STATS]
                       + [s.compute_s.mean])
    out.append(root / "table.csv")
    if plots:
        out += write_plots(exp, res)
    return out


def algorithm_fronts(res: MetricsResult) -> dict[str, np.ndarray]:
    """Each algorithm's front: the non-dominated points of the union of its seeds' fronts."""
    return res.algorithm_fronts()


def write_plots(exp: "Experiment", res: MetricsResult) -> list[Path]:
    from .plots import plot_comparison
    title = f"{res.combo}: {res.episodes} episodes, {seeds_text(res.seeds)}"
    figures = plot_comparison(res.algorithm_fronts(), res.reference_front, res.objectives,
                              res.curves(), results_dir(exp, res) / "plots", title=title)
    return [p for fig in figures for p in fig.paths]


__all__ = ["METRIC_NAMES", "ALL_METRICS", "LOWER_IS_BETTER", "LABELS", "REFERENCE_RULE", "RUN_RULE",
           "REFERENCE_RULE_ONE_SEED", "RULE_MAXIMISED", "RULE_HV", "RULE_DISTANCES",
           "RULE_REEVALUATED", "RULE_SPREAD", "RULE_ONE_SEED", "world_version_note",
           "MetricsFileError", "Stat", "RunMetrics", "AlgorithmSummary", "MetricsResult",
           "compute_metrics", "json_safe", "table_markdown", "results_dir", "write_results",
           "algorithm_fronts", "write_plots"]
