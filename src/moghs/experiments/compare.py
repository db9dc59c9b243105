"""The paper's comparison protocol: every algorithm × seed on one task combination.

An experiment directory holds ``compare.json`` (what to run), one ordinary run
directory per algorithm and seed under ``runs/`` (each resumable on its own
with ``moghs resume``), and the results: ``metrics.json``, ``table.md``,
``table.csv`` and ``plots/``. Metrics (spec search.md §6) compare each run's
Pareto front with the reference set R = the non-dominated points of the union
of all runs' fronts, all algorithms and seeds together, so R is only final
when every run is; :func:`compute_metrics` says which runs are incomplete.
"""

from __future__ import annotations

from moghs.errors import MoghsError
import csv
import dataclasses
import json
import math
from pathlib import Path
from typing import Callable

import numpy as np

from moghs.search import SearchSettings

from . import metrics as M
from .runs import RunSummary, drive, hypervolume_after_each, open_or_create, read_run
from .store import RunBusyError, RunError

SPEC_NAME = "compare.json"
METRIC_NAMES = ("hv", "gd", "igd", "igd_plus")
LOWER_IS_BETTER = {"hv": False, "hv_min_ref": False, "gd": True, "igd": True, "igd_plus": True}
LABELS = {"hv": "HV ↑", "hv_min_ref": "HV (min ref) ↑", "gd": "GD ↓", "igd": "IGD ↓",
          "igd_plus": "IGD+ ↓"}
REFERENCE_RULE = (
    "All objectives are maximised. HV: hypervolume with the reference point at the origin; "
    "points are clipped at the reference point first (max(p, 0) per coordinate), so a point "
    "with a coordinate at or below 0 adds no volume. GD, IGD, IGD+: Euclidean distances in the "
    "raw objective space to/from the reference set R, the non-dominated points of the union of "
    "all runs' Pareto fronts (every algorithm and seed). A design evaluated more than once "
    "counts with the component-wise best of its evaluations. Mean ± sample standard deviation "
    "over seeds.")


class ExperimentError(MoghsError, ValueError):
    """An experiment directory that cannot be created or read as asked."""


@dataclasses.dataclass
class CompareSpec:
    combo: str
    tasks: list[str]
    algos: list[str]
    seeds: list[int]
    episodes: int
    preset: str = "paper"
    workers: int = 0
    grammar: str = "terrestrial"
    planner_overrides: dict = dataclasses.field(default_factory=dict)
    # Applied to every algorithm whose config has the field (e.g. opt_iter: not random's).
    algo_overrides: dict = dataclasses.field(default_factory=dict)
    evaluator: str = "tasks"  # "mock" for tests and speed checks

    def skipped(self) -> dict[str, str]:
        """Algorithms the protocol leaves out for this combination, with the reason."""
        out = {}
        if "dweights" in self.algos and len(self.tasks) != 2:
            out["dweights"] = (f"discrete weights is defined for two objectives "
                               f"({len(self.tasks)} here), as in the paper")
        return out

    def planned(self) -> list[tuple[str, int]]:
        """(algorithm, seed) of every run, seed-major so partial results cover all algorithms."""
        skip = self.skipped()
        return [(a, s) for s in self.seeds for a in self.algos if a not in skip]

    def settings(self, algo: str, seed: int) -> SearchSettings:
        from moghs.search import algorithm_class
        fields = {f.name for f in dataclasses.fields(algorithm_class(algo).config_class)}
        overrides = {k: v for k, v in self.algo_overrides.items() if k in fields}
        return SearchSettings(algo=algo, tasks=list(self.tasks), episodes=self.episodes, seed=seed,
                              grammar=self.grammar, preset=self.preset,
                              planner_overrides=dict(self.planner_overrides),
                              algo_overrides=overrides, workers=self.workers,
                              evaluator=self.evaluator)

    def validate(self) -> None:
        from moghs.config import ConfigError
        if self.episodes < 1:
            raise ConfigError(f"episodes must be at least 1, got {self.episodes}")
        if len(self.tasks) < 2:  # fronts, their metrics and plots need two objectives
            raise ConfigError(f"a combination needs at least two tasks, got "
                              f"{', '.join(self.tasks) or 'none'}")
        if not self.seeds:
            raise ConfigError("at least one seed is needed")
        if not self.algos:
            raise ConfigError("at least one algorithm is needed")
        if len(set(self.algos)) != len(self.algos):
            raise ConfigError("an algorithm is named twice")
        if not self.planned():
            raise ConfigError("nothing to run: " + "; ".join(self.skipped().values()))
        from moghs.search import algorithm_class
        known = {f.name for a in self.algos
                 for f in dataclasses.fields(algorithm_class(a).config_class)}
        unknown = sorted(set(self.algo_overrides) - known)
        if unknown:
            raise ConfigError(f"no algorithm of {', '.join(self.algos)} has the setting "
                              f"{', '.join(unknown)}")
        for algo, seed in self.planned():
            self.settings(algo, seed).validate()


class Experiment:
    def __init__(self, root: Path, spec: CompareSpec):
        self.root, self.spec = Path(root), spec

    @classmethod
    def create(cls, root: str | Path, spec: CompareSpec) -> "Experiment":
        root = Path(root)
        if (root / SPEC_NAME).exists():
            raise ExperimentError(f"{root} already holds an experiment; continue it with "
                                  f"`moghs compare --resume {root}`")
        if root.exists() and (not root.is_dir() or any(root.iterdir())):
            raise ExperimentError(f"{root} exists and is not an empty directory; choose another --out")
        spec.validate()
        root.mkdir(parents=True, exist_ok=True)
        (root / SPEC_NAME).write_text(json.dumps(dataclasses.asdict(spec), indent=2) + "\n")
        return cls(root, spec)

    @classmethod
    def open(cls, root: str | Path) -> "Experiment":
        root = Path(root)
        path = root / SPEC_NAME
        if not path.is_file():
            raise ExperimentError(f"{root} is not an experiment directory (no {SPEC_NAME})")
        try:
            spec = CompareSpec(**json.loads(path.read_text()))
        except (json.JSONDecodeError, TypeError) as exc:
            raise ExperimentError(f"{path} is not readable by this version of moghs ({exc})") from None
        return cls(root, spec)

    def run_dir(self, algo: str, seed: int) -> Path:
        return self.root / "runs" / f"{algo}-s{seed}"

    def status(self) -> list[tuple[str, int, Path, int]]:
        """(algo, seed, run dir, episodes done) of every planned run."""
        from .store import RunStore
        out = []
        for algo, seed in self.spec.planned():
            path, done = self.run_dir(algo, seed), 0
            if (path / "run.sqlite").exists():
                store = RunStore.open(path)
                done = store.episodes_done()
                store.close()
            out.append((algo, seed, path, done))
        return out

    def run(self, on_start: Callable[[int, int, str, int, int], Callable | None] | None = None,
            on_wait: Callable[[str, int, str], None] | None = None) -> None:
        """Run or continue every planned run in turn; finished runs are skipped.

        ``on_start(k, n, algo, seed, done)`` is called before each run and may
        return a progress callback for it. Runs that another process holds are
        skipped at first and waited for at the end (``on_wait`` says which).
        """
        plan = self.spec.planned()
        busy = []
        for k, (algo, seed) in enumerate(plan):
            if not self._run_one(k, len(plan), algo, seed, on_start, wait=False):
                busy.append((k, algo, seed))
        # Runs another process holds (a second `moghs compare --resume` on the same
        # experiment): wait for each, then finish it here if that process stopped early.
        for k, algo, seed in busy:
            if on_wait is not None:
                on_wait(algo, seed, str(self.run_dir(algo, seed)))
            self._run_one(k, len(plan), algo, seed, on_start, wait=True)

    def _run_one(self, k, n, algo, seed, on_start, wait: bool) -> bool:
        """Drive one run to its budget; False if another process holds it (and not ``wait``)."""
        settings = self.spec.settings(algo, seed)
        store = open_or_create(self.run_dir(algo, seed), settings)
        try:
            try:
                store.lock(wait=wait)
            except RunBusyError:
                return False
            done = store.episodes_done()
            progress = on_start(k, n, algo, seed, done) if on_start else None
            if done < settings.episodes:
                drive(store, settings, progress)
            return True
        finally:
            store.close()

    # -- results -------------------------------------------------------------
    def summaries(self) -> list[tuple[str, int, RunSummary]]:
        out = []
        for algo, seed, path, _ in self.status():
            if (path / "run.sqlite").exists():
                out.append((algo, seed, read_run(path)))
        return out


def _stats(values: list[float]) -> dict:
    vals = [v for v in values if math.isfinite(v)]
    n = len(values)
    if not vals:
        return {"n": n, "mean": float("inf"), "std": 0.0, "min": float("inf"), "max": float("inf")}
    arr = np.array(vals)
    mean = float(arr.mean()) if len(vals) == n else float("inf")
    std = float(arr.std(ddof=1)) if len(vals) > 1 else 0.0
    return {"n": n, "mean": mean, "std": std, "min": float(arr.min()), "max": float(arr.max())}


def compute_metrics(exp: Experiment, upto: int | None = None) -> dict:
    """Per-run and per-algorithm metrics against the union reference front, and HV curves.

    ``upto = k`` compares every run as it stood after k episodes (an equal
    budget for an unfinished experiment); the reference front is then that
    of the truncated runs.
    """
    spec = exp.spec
    if upto is not None and not 1 <= upto <= spec.episodes:
        raise ExperimentError(f"upto must be between 1 and {spec.episodes}, got {upto}")
    summaries = exp.summaries()
    if upto is not None:
        summaries = [(a, s, summ.truncated(upto)) for a, s, summ in summaries]
    m = len(spec.tasks)
    if not summaries:
        raise ExperimentError(f"{exp.root}: no run has started yet")
    reference = M.reference_front([s.front for _, _, s in summaries])
    if len(reference) == 0:
        raise ExperimentError(f"{exp.root}: no run has a valid design yet")
    runs, curves = [], {}
    for algo, seed, s in summaries:
        vals = M.front_metrics(s.front, reference)
        curves.setdefault(algo, {})[str(seed)] = hypervolume_after_each(s)
        runs.append({"algo": algo, "seed": seed, "run": str(s.path.relative_to(exp.root)),
                     "episodes_done": s.episodes_done, "complete": s.complete,
                     "front_size": int(len(s.front)), **vals, "compute_s": s.compute_s,
                     "front": s.front.tolist()})
    summary = {}
    for algo in dict.fromkeys(r["algo"] for r in runs):
        mine = [r for r in runs if r["algo"] == algo]
        summary[algo] = {k: _stats([r[k] for r in mine]) for k in (*METRIC_NAMES, "hv_min_ref")}
        summary[algo]["runs"] = len(mine)
        summary[algo]["compute_s"] = _stats([r["compute_s"] for r in mine])
    best = {}
    for k in (*METRIC_NAMES, "hv_min_ref"):
        key = (lambda a: summary[a][k]["mean"]) if LOWER_IS_BETTER[k] else (
            lambda a: -summary[a][k]["mean"])
        best[k] = min(summary, key=key)
    incomplete = [r["run"] for r in runs if not r["complete"]]
    missing = [f"{a}-s{s}" for a, s in spec.planned()
               if not any(r["algo"] == a and r["seed"] == s for r in runs)]
    return {"combo": spec.combo, "objectives": list(spec.tasks),
            "episodes": spec.episodes if upto is None else upto,
            "seeds": list(spec.seeds), "preset": spec.preset, "upto": upto,
            "skipped": spec.skipped(), "reference_point": [0.0] * m,
            "reference_rule": REFERENCE_RULE, "reference_front": reference.tolist(),
            "runs": runs, "summary": summary, "best": best,
            "incomplete": incomplete, "missing": missing, "hv_curves": curves}


def json_safe(obj):
    """The metrics with inf/NaN (an empty front's distances) as null: strict JSON for any reader."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return "∞"
    return f"{v:.4g}" if abs(v) < 1000 else f"{v:.1f}"


def table_markdown(res: dict) -> str:
    algos = list(res["summary"])
    cut = "" if res.get("upto") is None else " (each run cut at this budget)"
    lines = [f"# {res['combo']}: {', '.join(res['objectives'])}", "",
             f"{res['episodes']} episodes per run{cut}, seeds {', '.join(map(str, res['seeds']))}, "
             f"planner preset `{res['preset']}`. Reference set: {len(res['reference_front'])} "
             "designs (Pareto front of the union of all runs).", ""]
    if res["incomplete"] or res["missing"]:
        lines += [f"**Preliminary**: incomplete runs {', '.join(res['incomplete']) or '-'}; "
                  f"not started {', '.join(res['missing']) or '-'}.", ""]
    cols = ["hv", "gd", "igd", "igd_plus"]
    lines.append("| algorithm | runs | " + " | ".join(LABELS[c] for c in cols) + " | compute / run |")
    lines.append("|---|---|" + "---|" * len(cols) + "---|")
    for a in algos:
        s = res["summary"][a]
        cells = []
        for c in cols:
            text = f"{_fmt(s[c]['mean'])} ± {_fmt(s[c]['std'])}"
            cells.append(f"**{text}**" if res["best"][c] == a and len(algos) > 1 else text)
        lines.append(f"| {a} | {s['runs']} | " + " | ".join(cells)
                     + f" | {s['compute_s']['mean'] / 60:.1f} min |")
    for a, why in res["skipped"].items():
        lines.append(f"| {a} | 0 | skipped: {why} |" + " |" * len(cols))
    lines += ["", "Per run:", "",
              "| run | episodes | front | HV | GD | IGD | IGD+ | compute |",
              "|---|---|---|---|---|---|---|---|"]
    for r in res["runs"]:
        lines.append(f"| {r['run']} | {r['episodes_done']} | {r['front_size']} | {_fmt(r['hv'])} | "
                     f"{_fmt(r['gd'])} | {_fmt(r['igd'])} | {_fmt(r['igd_plus'])} | "
                     f"{r['compute_s'] / 60:.1f} min |")
    lines += ["", res["reference_rule"], ""]
    return "\n".join(lines)


def results_dir(exp: Experiment, res: dict) -> Path:
    """Where a result set lives: the experiment itself, or ``upto-K/`` for an equal-budget cut."""
    return exp.root if res.get("upto") is None else exp.root / f"upto-{res['upto']}"


def write_results(exp: Experiment, res: dict, plots: bool = True) -> list[Path]:
    root = results_dir(exp, res)
    root.mkdir(parents=True, exist_ok=True)
    out = []
    (root / "metrics.json").write_text(json.dumps(json_safe(res), indent=1, allow_nan=False) + "\n")
    out.append(root / "metrics.json")
    (root / "table.md").write_text(table_markdown(res))
    out.append(root / "table.md")
    with (root / "table.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["algorithm", "runs"] + [f"{k}_{s}" for k in (*METRIC_NAMES, "hv_min_ref")
                                            for s in ("mean", "std", "min", "max")] + ["compute_s_mean"])
        for a, s in res["summary"].items():
            w.writerow([a, s["runs"]] + [s[k][x] for k in (*METRIC_NAMES, "hv_min_ref")
                                         for x in ("mean", "std", "min", "max")]
                       + [s["compute_s"]["mean"]])
    out.append(root / "table.csv")
    if plots:
        out += write_plots(exp, res)
    return out


def algorithm_fronts(res: dict) -> dict[str, np.ndarray]:
    """Each algorithm's front: the non-dominated points of the union of its seeds' fronts."""
    m = len(res["objectives"])
    per: dict[str, list[np.ndarray]] = {}
    for r in res["runs"]:
        per.setdefault(r["algo"], []).append(np.array(r["front"], dtype=float).reshape(-1, m))
    return {a: M.reference_front(fs) for a, fs in per.items()}


def write_plots(exp: Experiment, res: dict) -> list[Path]:
    from .plots import plot_fronts, plot_hypervolume
    d = results_dir(exp, res) / "plots"
    d.mkdir(exist_ok=True)
    reference = np.array(res["reference_front"], dtype=float)
    title = f"{res['combo']}: {res['episodes']} episodes, seeds {', '.join(map(str, res['seeds']))}"
    paths = plot_fronts(algorithm_fronts(res), reference, res["objectives"], d / "front", title=title)
    curves = {a: [np.asarray(c) for c in per_seed.values()] for a, per_seed in res["hv_curves"].items()}
    paths += plot_hypervolume(curves, d / "hypervolume", title=title,
                              ylabel="hypervolume (reference point: origin)")
    return paths


__all__ = ["json_safe", "CompareSpec", "Experiment", "ExperimentError", "RunError", "compute_metrics",
           "table_markdown", "write_results", "write_plots", "algorithm_fronts", "REFERENCE_RULE"]
