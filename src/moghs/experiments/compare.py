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

import dataclasses
import json
import os
from pathlib import Path
from typing import Callable

from moghs.errors import MoghsError
from moghs.search import SearchSettings

from .runs import CHANGED_DEFAULTS, RunSummary, current_defaults, drive, open_or_create, read_run
from .store import RunBusyError, RunError

SPEC_NAME = "compare.json"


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
    # designs per episode of every run (--batch); experiments from before batches have none: 1.
    # An algorithm that takes no batch says so in its check and is skipped with the reason.
    batch: int = 1
    # The defaults of runs.CHANGED_DEFAULTS the experiment was made under, which every run it
    # makes records, so that a run added later (a seed, a baseline, the next run of the plan)
    # is made as the first ones were; experiments from before the field have none: the old ones.
    made_defaults: dict | None = None

    def run_defaults(self) -> dict:
        return {**CHANGED_DEFAULTS, **(self.made_defaults or {})}

    def skipped(self) -> dict[str, str]:
        """Algorithms left out, with the reason: those the combination's protocol leaves out
        (combos.py), and those that say themselves they do not fit (``Algorithm.check``)."""
        from moghs.config import ConfigError
        from moghs.search import algorithm_class

        from .combos import COMBOS
        combo = COMBOS.get(self.combo)
        rules = combo.skipped() if combo is not None and combo.tasks == tuple(self.tasks) else {}
        out = {}
        for algo in self.algos:
            if algo in rules:
                out[algo] = rules[algo]
                continue
            fields = {f.name for f in dataclasses.fields(algorithm_class(algo).config_class)}
            if self.batch != 1 and "batch" not in fields:  # a config from before batches
                out[algo] = f"{algo} proposes one design per episode and takes no batch"
                continue
            config = self.settings(algo, self.seeds[0] if self.seeds else 0).algorithm_config()
            try:
                algorithm_class(algo).check(config, tuple(self.tasks))
            except ConfigError as exc:
                out[algo] = str(exc)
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
                              evaluator=self.evaluator, batch=self.batch)

    def validate(self) -> None:
        from moghs.config import ConfigError
        if self.episodes < 1:
            raise ConfigError(f"episodes must be at least 1, got {self.episodes}")
        from moghs.search.session import check_batch
        check_batch(self.batch)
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
        if spec.made_defaults is None:
            spec = dataclasses.replace(spec, made_defaults=current_defaults())
        root.mkdir(parents=True, exist_ok=True)
        exp = cls(root, spec)
        exp._write_spec()
        return exp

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

    def extend(self, algos: list[str], seeds: list[int]) -> str:
        """Add algorithms and seeds to the plan (``moghs compare --resume DIR --seeds/--algos``);
        what was added, in words ("" when nothing is new).

        A third seed, or a baseline run later, is the common growth of an experiment. Nothing
        is removed or changed: the runs so far keep their settings and their results, the new
        (algorithm, seed) runs join them with the same settings, and the reference front of
        the metrics becomes the union of all of them.
        """
        new_algos = [a for a in dict.fromkeys(algos) if a not in self.spec.algos]
        new_seeds = [s for s in dict.fromkeys(seeds) if s not in self.spec.seeds]
        if not new_algos and not new_seeds:
            return ""
        spec = dataclasses.replace(self.spec, algos=[*self.spec.algos, *new_algos],
                                   seeds=[*self.spec.seeds, *new_seeds])
        spec.validate()
        self.spec = spec
        self._write_spec()
        parts = ([f"algorithms {', '.join(new_algos)}"] if new_algos else []) + \
            ([f"seeds {', '.join(map(str, new_seeds))}"] if new_seeds else [])
        return " and ".join(parts)

    def _write_spec(self) -> None:
        """compare.json, replaced atomically: an interrupted write leaves the plan before it."""
        path = self.root / SPEC_NAME
        tmp = path.with_name(path.name + ".tmp")
        data = dataclasses.asdict(self.spec)
        if data["made_defaults"] is None:  # an experiment from before the field stays as it was
            del data["made_defaults"]
        tmp.write_text(json.dumps(data, indent=2) + "\n")
        os.replace(tmp, path)

    def run_dir(self, algo: str, seed: int) -> Path:
        return self.root / "runs" / f"{algo}-s{seed}"

    def status(self) -> list[tuple[str, int, Path, int]]:
        """(algo, seed, run dir, episodes done) of every planned run."""
        from .store import RunStore
        out = []
        for algo, seed in self.spec.planned():
            path, done = self.run_dir(algo, seed), 0
            if (path / "run.sqlite").exists():
                store = RunStore.open(path, readonly=True)
                done = store.episodes_done()
                store.close()
            out.append((algo, seed, path, done))
        return out

    def run(self, on_start: Callable[[int, int, str, int, int], Callable | None] | None = None,
            on_wait: Callable[[str, int, str], None] | None = None, executor=None) -> None:
        """Run or continue every planned run in turn; finished runs are skipped.

        ``on_start(k, n, algo, seed, done)`` is called before each run and may
        return a progress callback for it. Runs that another process holds are
        skipped at first and waited for at the end (``on_wait`` says which).
        On a cluster's ``executor`` (:mod:`moghs.search.executors`) every run goes at
        once instead (:meth:`run_together`).
        """
        if executor is not None and executor.kind != "local":
            return self.run_together(executor, on_start, on_wait)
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

    def run_together(self, executor, on_start=None, on_wait=None) -> None:
        """Every planned run at once from this process, a thread each, all of them sending
        their evaluations to one cluster: one run's batch alone seldom fills a cluster, and
        while one run proposes or learns the others' work keeps the nodes busy. The runs
        take turns at the driver's own work (:class:`moghs.search.executors.Turns`), so each
        is exactly the run it would be alone. A run another process holds is waited for in
        its thread. The first error, or an interrupt, stops them all (each resumable).
        """
        import threading

        from moghs.search.executors import Turns
        plan = self.spec.planned()
        errors: list[BaseException] = []

        def one(k, algo, seed):
            try:
                if not self._run_one(k, len(plan), algo, seed, on_start, False, executor):
                    if on_wait is not None:
                        on_wait(algo, seed, str(self.run_dir(algo, seed)))
                    self._run_one(k, len(plan), algo, seed, on_start, True, executor)
            except BaseException as exc:  # noqa: BLE001 - handed to the main thread
                errors.append(exc)
                executor.interrupt()  # the others stop at their next wait

        executor.turns = Turns()
        workers = [threading.Thread(target=one, args=(k, a, s), name=f"{a}-s{s}", daemon=True)
                   for k, (a, s) in enumerate(plan)]
        try:
            for w in workers:
                w.start()
            for w in workers:
                while w.is_alive():  # a join with a timeout, so that Ctrl-C reaches us
                    w.join(0.5)
        except KeyboardInterrupt:
            executor.interrupt()
            for w in workers:
                w.join()
            raise
        finally:
            executor.turns = None
            executor.clear_interrupt()  # every run has stopped: the executor may serve again
        first = next((e for e in errors if not isinstance(e, KeyboardInterrupt)), None)
        if first is not None:
            raise first
        if errors:
            raise errors[0]

    def _run_one(self, k, n, algo, seed, on_start, wait: bool, executor=None) -> bool:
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
                drive(store, settings, progress, executor, self.spec.run_defaults())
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


# The metrics, the tables and the plots live in results.py (one typed MetricsResult that every
# reader shares); their names stay importable from here for the callers that know them by it.
from .results import (  # noqa: E402
    LABELS,
    LOWER_IS_BETTER,
    METRIC_NAMES,
    REFERENCE_RULE,
    AlgorithmSummary,
    MetricsFileError,
    MetricsResult,
    RunMetrics,
    Stat,
    algorithm_fronts,
    compute_metrics,
    json_safe,
    results_dir,
    table_markdown,
    write_plots,
    write_results,
)

__all__ = ["json_safe", "CompareSpec", "Experiment", "ExperimentError", "RunError", "compute_metrics",
           "table_markdown", "write_results", "write_plots", "algorithm_fronts", "results_dir",
           "REFERENCE_RULE", "METRIC_NAMES", "LABELS", "LOWER_IS_BETTER", "MetricsResult", "RunMetrics", "AlgorithmSummary", "Stat",
           "MetricsFileError"]
