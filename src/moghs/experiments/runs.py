"""Running a search into a run directory, and reading a finished run back.

``moghs search``, ``moghs resume`` and ``moghs compare`` all go through
:func:`drive`, so a run started by one can be continued by another.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from pathlib import Path
from typing import Callable

import numpy as np

from moghs.control import PlannerConfig, planner_preset
from moghs.search import ParetoArchive, SearchSettings, build, run_search
from moghs.search.checkpoint import CheckpointError
from moghs.tasks import TASKS

from .store import (UNRECORDED_WORLD_VERSION, RunError, RunStore, RunWriteError,
                    current_world_version)

# The settings that make two runs the same experiment; the rest (workers, torch
# threads, checkpoint spacing) only decide how fast it runs.
IDENTITY_FIELDS = ("algo", "tasks", "episodes", "seed", "grammar", "preset", "planner_overrides",
                   "evaluator", "batch")
# What a setting that a run stored before the setting existed means (a run without batch: 1).
IDENTITY_DEFAULTS = {"batch": 1}
EXECUTION_OVERRIDES = ("torch_threads",)
# Algorithm settings whose default changed after runs were made with the old one, with that
# old default. A run records the defaults it was made under (the MADE_DEFAULTS meta row); one
# made before the row existed continues at the old defaults, as its first episodes ran
# (with_made_defaults): a checkpointed optimiser keeps its rate anyway, but a discrete-weights
# sub-run that starts after a resume builds a new one.
CHANGED_DEFAULTS = {"batch_lr": "fixed"}
MADE_DEFAULTS_META = "made_defaults"
# Evaluators whose rewards come from no simulation (a change of the world changes nothing).
WORLDLESS_EVALUATORS = ("mock",)


def uses_world(settings: SearchSettings | dict) -> bool:
    """Whether a run's rewards come from the simulated world: the mock evaluator's do not."""
    data = settings.to_json() if isinstance(settings, SearchSettings) else settings
    return data.get("evaluator", "tasks") not in WORLDLESS_EVALUATORS


def identity(settings: SearchSettings | dict) -> dict:
    data = settings.to_json() if isinstance(settings, SearchSettings) else dict(settings)
    ident = {k: data.get(k, IDENTITY_DEFAULTS.get(k)) for k in IDENTITY_FIELDS}
    ident["tasks"] = list(ident["tasks"] or [])
    ident["algo_overrides"] = {k: v for k, v in (data.get("algo_overrides") or {}).items()
                               if k not in EXECUTION_OVERRIDES}
    return ident


def open_or_create(path: str | Path, settings: SearchSettings) -> RunStore:
    """The run at ``path``: created with ``settings``, or reopened if it is the same experiment."""
    path = Path(path)
    try:
        store = RunStore.open(path)
    except RunError:
        if (path / "run.sqlite").exists():
            raise
        return RunStore.create(path, settings.to_json())
    if identity(store.settings) != identity(settings):
        mine, theirs = identity(settings), identity(store.settings)
        diff = ", ".join(f"{k}: {theirs[k]!r} there, {mine[k]!r} asked" for k in mine
                         if mine[k] != theirs[k])
        store.close()
        raise RunError(f"{path} holds a different run ({diff})")
    return store


def drive(store: RunStore, settings: SearchSettings, on_progress: Callable | None = None,
          executor=None, made: dict | None = None) -> ParetoArchive:
    """Run or continue the search to its budget, then export designs.csv and pareto.csv.

    ``executor`` (:mod:`moghs.search.executors`, owned by the caller): where the
    evaluations run, this machine's worker processes when None; the run's directory names
    its work there. ``made``: the defaults a new run records (record_made_defaults), where
    its experiment was made under older ones. A KeyboardInterrupt propagates after the
    exports, so what was done is on disk. Raises :class:`RunBusyError` when another
    process is driving the run.
    """
    store.lock()
    check_world_version(store, settings)
    check_planner(store, settings)
    record_made_defaults(store, made)
    settings = with_made_defaults(store, settings)
    if executor is None:
        return _drive(store, settings, on_progress, None)
    # where runs share this process (compare on a cluster), the run's turn at the driver
    # covers building its algorithm too, as that seeds torch's generator
    with executor.driving(getattr(settings.algorithm_config(), "torch_threads", 0)):
        return _drive(store, settings, on_progress, executor)


def _drive(store, settings, on_progress, executor) -> ParetoArchive:
    algo, evaluator = build(settings, executor, run=str(store.path))
    try:
        archive = run_search(algo, evaluator, store, checkpoint_every=settings.checkpoint_every,
                             on_progress=on_progress)
    except BaseException as exc:
        evaluator.close()
        # export what is there, but never let a failing export (a full disk) hide the
        # error that stopped the search
        with contextlib.suppress(RunWriteError):
            store.export_csv(settings.tasks, algo.config.invalid_reward)
        if isinstance(exc, CheckpointError):
            raise RunError(f"{store.path}: {exc}") from None
        raise
    evaluator.close()
    store.export_csv(settings.tasks, algo.config.invalid_reward)
    return archive


def _config_defaults(algo: str) -> dict:
    from moghs.search.algorithms import algorithm_class
    return {f.name: f.default for f in dataclasses.fields(algorithm_class(algo).config_class)}


def current_defaults() -> dict:
    """This moghs's defaults of CHANGED_DEFAULTS (as the registered algorithms that have
    them define them): what a run or an experiment made now records."""
    from moghs.search.algorithms import ALGORITHMS
    out = {}
    for algo in sorted(ALGORITHMS):
        defaults = _config_defaults(algo)
        out.update({k: defaults[k] for k in CHANGED_DEFAULTS if k in defaults and k not in out})
    return out


def record_made_defaults(store: RunStore, made: dict | None = None) -> None:
    """A run with nothing evaluated yet records the defaults it is made under: ``made``
    where its experiment was made under older ones, this moghs's otherwise. A run that
    recorded them keeps what it recorded."""
    if store.meta(MADE_DEFAULTS_META) is None and _nothing_evaluated(store):
        store.set_meta(MADE_DEFAULTS_META, json.dumps(
            current_defaults() if made is None else made, sort_keys=True))


def made_defaults(store: RunStore) -> dict:
    """The defaults of CHANGED_DEFAULTS the run was made under (the old ones for a run made
    before runs recorded them, and for a default that changed after the run was made)."""
    text = store.meta(MADE_DEFAULTS_META)
    return {**CHANGED_DEFAULTS, **(json.loads(text) if text is not None else {})}


def with_made_defaults(store: RunStore, settings: SearchSettings) -> SearchSettings:
    """The settings with each changed default the run did not set itself pinned to the one it
    was made under, so that it continues as it began; unchanged where the algorithm has no
    such field or the run was made under today's defaults."""
    fields = _config_defaults(settings.algo)
    pins = {k: v for k, v in made_defaults(store).items()
            if k in fields and k not in settings.algo_overrides and fields[k] != v}
    if not pins:
        return settings
    return dataclasses.replace(settings, algo_overrides={**settings.algo_overrides, **pins})


def check_world_version(store: RunStore, settings: SearchSettings) -> None:
    """Refuse to continue a run in other physics than those that scored its first episodes.

    A run's rewards are only comparable among themselves when one world version
    measured them all, and the run records one version. A run with nothing
    evaluated yet takes this moghs's version; a complete run has nothing left to
    score. Mock runs simulate nothing, so any version continues them.
    """
    recorded, current = store.world_version, current_world_version()
    if recorded == current or not uses_world(settings) or store.is_complete():
        return
    done = store.episodes_done()
    if _nothing_evaluated(store):
        store.set_meta("world_version", str(current))
        return
    raise RunError(f"{store.path} was made with world version {recorded} and this moghs simulates "
                   f"version {current}: its remaining episodes would be scored in other physics "
                   f"than its first {done}, so it is not continued; start a new run (this one "
                   "stays readable by runs show, metrics and report)")


def _nothing_evaluated(store: RunStore) -> bool:
    """No episode and no evaluation yet: the run may still take this moghs's world and planner."""
    return store.episodes_done() == 0 and not store.evaluations()


# Planner fields that decide how fast a run goes, not its rewards (planning is deterministic
# for any thread count).
PLANNER_EXECUTION_FIELDS = ("threads",)
PLANNER_META = "planner"


def planner_fields(settings: SearchSettings) -> dict | None:
    """The planner settings a run's rewards come from, resolved from its preset name and
    overrides; None when none of its tasks plans (mock runs, design and height).

    A run stores the preset by name, and a later moghs may define that preset otherwise
    (the presets are chosen from measurements that are redone); the resolved fields are
    what the rewards depend on."""
    if not uses_world(settings) or not any(
            getattr(TASKS.get(t), "kind", None) == "mpc" for t in settings.tasks):
        return None
    return _reward_fields(planner_preset(settings.preset, settings.planner_overrides),
                          settings.tasks)


def _reward_fields(config: PlannerConfig, tasks=None) -> dict:
    """The fields as JSON keeps them. A task's own settings count only for the run's tasks
    (``tasks``; all when None): a preset that gives spin its own noise plans a flat-design
    run exactly as before, so that run's recorded planner, and its resume, are unchanged."""
    fields = {k: v for k, v in dataclasses.asdict(config).items()
              if k not in PLANNER_EXECUTION_FIELDS}
    fields["task_warm_start_std"] = {t: std for t, std in config.task_warm_start_std
                                     if tasks is None or t in tasks}
    return fields


def planner_differences(recorded: dict) -> list[tuple[str, object]]:
    """The recorded planner fields that differ from the original's (``paper``), in the
    config's field order: how a run's planner is described in one line."""
    original = _reward_fields(PlannerConfig())
    order = [k for k in original if k in recorded] + [k for k in recorded if k not in original]
    return [(k, recorded[k]) for k in order if original.get(k) != recorded[k]]


def recorded_planner(store: RunStore) -> dict | None:
    """The planner fields the run recorded (:func:`planner_fields` when it was made); None
    for a run without planner tasks or made before runs recorded them.

    A field the run did not record is an option added to moghs later, which that moghs
    ran at the option's default (the original's behaviour): it is filled in as such, so
    a new option at its default neither stops a resume nor reads as another planner."""
    text = store.meta(PLANNER_META)
    if text is None:
        return None
    return {**_reward_fields(PlannerConfig()), **json.loads(text)}


def check_planner(store: RunStore, settings: SearchSettings) -> None:
    """Refuse to continue a run with another planner than the one that scored its first
    episodes (as :func:`check_world_version` for the world). A run with nothing evaluated
    yet records this moghs's; a run made before runs recorded it is not checked."""
    fields = planner_fields(settings)
    if fields is None or store.is_complete():
        return
    before = recorded_planner(store)
    if before is None:
        if _nothing_evaluated(store):
            store.set_meta(PLANNER_META, json.dumps(fields, sort_keys=True))
        return
    if before == fields:
        return
    diff = ", ".join(f"{k} {before.get(k)!r} then, {fields.get(k)!r} now"
                     for k in sorted(set(before) | set(fields)) if before.get(k) != fields.get(k))
    raise RunError(f"{store.path} was planned with other planner settings than preset "
                   f"'{settings.preset}' gives in this moghs ({diff}): its remaining episodes "
                   f"would be scored by another planner than its first {store.episodes_done()}, "
                   "so it is not continued; start a new run (this one stays readable by "
                   "runs show, metrics and report)")


@dataclasses.dataclass
class RunSummary:
    """What the metrics need of one run, read from its database."""
    path: Path
    settings: dict
    episodes_done: int
    front: np.ndarray  # [n, m] the run's Pareto front (archive vectors)
    # [evaluations, m] reward vector of each evaluation (episode, then slot), invalid = sentinel
    vectors: np.ndarray
    keys: list[str]
    compute_s: float  # design + evaluation + learning seconds over all episodes
    episode_seconds: list[float] = dataclasses.field(default_factory=list)
    budget: int | None = None  # episodes that count (default: the run's own budget)
    world_version: int = UNRECORDED_WORLD_VERSION  # as the run records it (store.world_version)

    @property
    def uses_world(self) -> bool:
        """Its rewards come from the simulated world (not from the mock evaluator)."""
        return uses_world(self.settings)

    @property
    def batch(self) -> int:
        """Evaluations per episode (runs from before batches: 1)."""
        return int(self.settings.get("batch", 1))

    @property
    def complete(self) -> bool:
        return self.episodes_done >= (self.budget or self.settings["episodes"])

    def truncated(self, upto: int) -> "RunSummary":
        """The run as it stood after its first ``upto`` episodes (for equal-budget comparisons),
        with every evaluation of those episodes."""
        n = min(upto, self.episodes_done, len(self.vectors) // self.batch)
        k = n * self.batch
        short = dataclasses.replace(self, episodes_done=n, vectors=self.vectors[:k],
                                    keys=self.keys[:k], episode_seconds=self.episode_seconds[:n],
                                    compute_s=float(sum(self.episode_seconds[:n])), budget=upto)
        _, fronts = front_after_each(short, every=max(1, k))
        short.front = fronts[-1] if fronts else np.zeros((0, self.vectors.shape[1]))
        return short


def invalid_reward(settings: dict) -> float:
    return SearchSettings.from_json(settings).algorithm_config().invalid_reward


def read_run(path: str | Path) -> RunSummary:
    store = RunStore.open(path, readonly=True)
    try:
        settings = store.settings
        m = len(settings["tasks"])
        sentinel = invalid_reward(settings)
        evals = store.evaluations()
        vectors = (np.array([ev.outcome.vector(sentinel) for ev in evals], dtype=float)
                   if evals else np.zeros((0, m)))
        members = store.pareto_members()
        front = np.array([v for _, _, v in members], dtype=float) if members else np.zeros((0, m))
        if len(front):  # the front as a set: designs with equal vectors count once
            _, first = np.unique(front, axis=0, return_index=True)
            front = front[np.sort(first)]
        seconds = [sum(t.get(k, 0.0) for k in ("design", "evaluate", "learn"))
                   for _, _, t in store.episode_infos()]
        return RunSummary(Path(path), settings, store.episodes_done(), front, vectors,
                          [ev.key for ev in evals], float(sum(seconds)), seconds,
                          world_version=store.world_version)
    finally:
        store.close()


def front_after_each(summary: RunSummary, every: int = 10):
    """``(evaluations, fronts)``: the run's Pareto front after every ``every``-th evaluation (and
    the last). An evaluation is an episode where the run has one design per episode (B = 1);
    a batched run's curve has B points per episode, so runs of any batch size compare at
    equal numbers of evaluations.

    Replays the archive (re-evaluated designs keep their component-wise best
    vector), so the last front equals the stored one.
    """
    archive = ParetoArchive(summary.vectors.shape[1])
    counts, fronts = [], []
    n = len(summary.vectors)
    for i, (key, v) in enumerate(zip(summary.keys, summary.vectors)):
        archive.insert(key, [], v)
        if (i + 1) % every == 0 or i + 1 == n:
            counts.append(i + 1)
            fronts.append(archive.points(unique=True) if len(archive) else np.zeros((0, len(v))))
    return counts, fronts


def hypervolume_after_each(summary: RunSummary) -> list[float]:
    """The hypervolume (origin reference) of the run's front after each evaluation (each
    episode where B = 1)."""
    from .metrics import hypervolume
    _, fronts = front_after_each(summary, every=1)
    return [hypervolume(f) if len(f) else 0.0 for f in fronts]
