"""``moghs search``, ``moghs resume`` and ``moghs runs show``."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from .common import (UserError, add_grammar_option, add_registry_help, add_setting_options,
                     algorithms_help, print_json)
from moghs.errors import MoghsError

from .progress import ProgressBar


def register(sub) -> None:
    p = sub.add_parser(
        "search", help="search the grammar for Pareto-optimal designs",
        description="Run a design search. Every evaluation is committed to the run's database "
                    "at once, so a killed run loses nothing: continue it with `moghs resume RUN`.",
        add_help=False)
    add_registry_help(p)
    algo = p.add_argument("--algo", default="moghs",
                          help="the algorithm (default moghs; --help lists the registered ones)")
    algo.registry_help = lambda: algorithms_help("the algorithm (default moghs)")
    p.add_argument("--tasks", required=True, metavar="NAME,NAME",
                   help="the objectives, e.g. flat,design (see `moghs tasks`)")
    p.add_argument("--episodes", type=int, default=2000, help="evaluation budget (default 2000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--preset", default="paper", help="planner preset: paper (default, the original's MPPI), fast (1/8 of its physics), quick (demos) or tiny (smoke tests)")
    p.add_argument("--workers", type=int, default=0,
                   help="cores for evaluations (default: all); planner tasks run in parallel")
    p.add_argument("--out", metavar="DIR", help="run directory (default runs/ALGO-TASKS-sSEED-TIME)")
    add_setting_options(p, "algorithm setting, e.g. --set num_samples=8, --set weight=0.5,0.5 "
                           "or --set objective_scales=1,10 (compare each objective in units "
                           "of its scale)")
    p.add_argument("--checkpoint-every", type=int, default=1, metavar="N",
                   help="checkpoint every N episodes (default 1: exact resume)")
    add_batch_option(p)
    add_executor_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_grammar_option(p)
    p.set_defaults(func=run_search_cmd)

    r = sub.add_parser("resume", help="continue an interrupted search",
                       description="Continue a search run from its last checkpoint. Completed "
                                   "evaluations are reused, never repeated.")
    r.add_argument("run", metavar="RUN", help="the run directory")
    add_executor_options(r, " (a run can be continued on another executor than it started on)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=run_resume_cmd)

    runs = sub.add_parser("runs", help="look at search runs")
    rsub = runs.add_subparsers(dest="runs_command", metavar="ACTION")
    rsub.required = True
    show = rsub.add_parser("show", help="a run's settings, progress and Pareto front")
    show.add_argument("run", metavar="RUN")
    show.add_argument("--json", action="store_true")
    show.set_defaults(func=run_show_cmd)
    compact = rsub.add_parser(
        "compact", help="shrink run databases to what metrics and reports read",
        description="Drop the checkpoints and per-episode search records that only a resume "
                    "needs. A complete run keeps its evaluations, episodes and front (metrics, "
                    "reports and exports are unchanged); an unfinished run keeps its latest "
                    "checkpoint, so `moghs resume` still continues it exactly.")
    compact.add_argument("run", metavar="RUN", nargs="+", help="run directories")
    compact.set_defaults(func=run_compact_cmd)


BATCH_HELP = ("designs per episode (default 1): proposed together, evaluated together (in "
              "parallel where planner tasks leave workers free), learnt from once; the budget "
              "is then EPISODES x B evaluations")


def add_batch_option(p, more: str = "", default: str | None = "1") -> None:
    # read as text, so that a bad value is a one-line moghs error, not argparse's usage block
    # (default None: the command tells "not given" from 1, see compare --resume)
    p.add_argument("--batch", default=default, metavar="B", help=BATCH_HELP + more)


def parse_batch(text: str) -> int:
    """``--batch``: a whole number (its range is checked with the settings)."""
    try:
        return int(text.strip())
    except ValueError:
        raise UserError(f"--batch: expected a whole number of designs per episode, got "
                        f"{text!r}") from None


def add_executor_options(p, more: str = "") -> None:
    p.add_argument("--executor", default="local", metavar="local|ray",
                   help="where evaluations run: local (default), worker processes on this "
                        "machine; ray, the nodes of a running Ray cluster, each planner task "
                        "a Ray task (needs pip install 'moghs[ray]')" + more)
    # None: not given (Ray's auto), so that an address given to the local executor is refused
    p.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="with --executor ray: the cluster's head, HOST:PORT (e.g. "
                        "127.0.0.1:6379), or auto (default): the cluster this machine is a "
                        "node of")


def executor_config(args):
    """The checked ``--executor`` options: None for this machine, else the config to join."""
    from moghs.config import ConfigError
    from moghs.search.executors import ExecutorConfig
    try:
        config = ExecutorConfig(kind=args.executor, ray_address=args.ray_address or "auto")
    except ConfigError as exc:
        raise UserError(f"--executor: {exc}") from None
    if config.kind == "local":
        if args.ray_address is not None:
            raise UserError("--ray-address is for --executor ray; the local executor runs "
                            "on this machine")
        return None
    return config


def executor_from_args(args):
    """None for this machine (the evaluator keeps its own worker pool), or the Ray executor
    joined to its cluster (a missing Ray or cluster is a one-line error, before any work)."""
    from moghs.search.executors import make_executor
    config = executor_config(args)
    return None if config is None else make_executor(config)


def _settings_from_args(args):
    from moghs.config import parse_overrides
    from moghs.search import SearchSettings
    from moghs.tasks import parse_task_list
    try:
        tasks = list(parse_task_list(args.tasks, known=not args.mock))
    except MoghsError as exc:
        raise UserError(f"--tasks: {exc}") from None
    return SearchSettings(
        algo=args.algo, tasks=tasks, episodes=args.episodes, seed=args.seed,
        grammar=args.grammar or "terrestrial", preset=args.preset,
        planner_overrides=parse_overrides(args.planner_overrides),
        algo_overrides=parse_overrides(args.overrides), workers=args.workers,
        evaluator="mock" if args.mock else "tasks", checkpoint_every=args.checkpoint_every,
        batch=parse_batch(args.batch))


def _validate(settings) -> None:
    from moghs.config import ConfigError
    from moghs.grammar import GrammarError
    from moghs.search import UnknownAlgorithmError
    from moghs.tasks import UnknownTaskError
    try:
        settings.validate()
        from moghs.grammar import load_grammar
        load_grammar(settings.grammar)
    except (ConfigError, UnknownAlgorithmError, UnknownTaskError, ValueError) as exc:
        if isinstance(exc, GrammarError):
            raise
        raise UserError(str(exc)) from None


def run_search_cmd(args) -> int:
    from moghs.experiments.store import RunError, RunStore
    settings = _settings_from_args(args)
    _validate(settings)
    out = Path(args.out) if args.out else Path("runs") / (
        f"{settings.algo}-{'-'.join(settings.tasks)}-s{settings.seed}-{time.strftime('%Y%m%d-%H%M%S')}")
    executor = executor_from_args(args)  # joins a cluster, before the run directory exists
    try:
        try:
            store = RunStore.create(out, settings.to_json())
        except RunError as exc:
            raise UserError(str(exc)) from None
        return _drive(store, settings, args.quiet, executor)
    finally:
        if executor is not None:
            executor.close()


def run_resume_cmd(args) -> int:
    from moghs.experiments.store import RunError, RunStore
    from moghs.search import SearchSettings
    try:
        store = RunStore.open(args.run)
        settings = SearchSettings.from_json(store.settings)
    except (RunError, TypeError) as exc:
        raise UserError(str(exc) if isinstance(exc, RunError) else
                        f"{args.run}: the run's settings are not readable by this version ({exc})") from None
    _validate(settings)
    executor_config(args)  # bad options fail even where nothing is left to run
    done = store.episodes_done()
    if done >= settings.episodes:
        print(f"{args.run}: the run is complete ({done} of {settings.episodes} episodes)")
        return 0
    executor = executor_from_args(args)
    try:
        return _drive(store, settings, args.quiet, executor)
    finally:
        if executor is not None:
            executor.close()


def _drive(store, settings, quiet: bool, executor=None) -> int:
    from moghs.experiments.runs import drive
    from moghs.experiments.store import RunError
    from moghs.search import SearchError
    bar = ProgressBar(settings.episodes * settings.batch, store.episodes_done() * settings.batch,
                      quiet)
    interrupted = False
    try:
        archive = drive(store, settings, bar, executor)
    except KeyboardInterrupt:
        interrupted = True
        archive = None
    except SearchError as exc:
        raise UserError(f"{store.path}: {exc}") from None
    except RunError as exc:  # another process is running it
        raise UserError(str(exc)) from None
    finally:
        bar.close()
    designs, pareto = store.path / "designs.csv", store.path / "pareto.csv"
    done = store.episodes_done()
    if interrupted:
        print(f"interrupted after {done} of {settings.episodes} episodes; continue with "
              f"`moghs resume {store.path}`", file=sys.stderr)
        return 130
    evals = f" ({done * settings.batch} evaluations)" if settings.batch > 1 else ""
    print(f"{store.path}: {done} episodes{evals}, Pareto front of {len(archive)} designs; "
          f"wrote {designs.name} and {pareto.name}")
    _print_front(store.pareto_members(), settings.tasks)
    return 0


def _planner_line(store, settings: dict) -> str:
    """The planner the run recorded, as its differences from the original's (empty when it
    recorded none), and whether its preset still means that planner."""
    from moghs.config import ConfigError
    from moghs.experiments.runs import planner_differences, planner_fields, recorded_planner
    from moghs.search import SearchSettings
    recorded = recorded_planner(store)
    if recorded is None:
        return ""
    diff = [f"{k} {_field_text(v)}" for k, v in planner_differences(recorded)]
    line = ", ".join(diff) + " (the original's otherwise)" if diff else "the original's"
    try:
        now = planner_fields(SearchSettings.from_json(settings))
    except (ConfigError, TypeError, ValueError, KeyError):
        now = None
    if now is not None and now != recorded:
        line += (f"; preset '{settings['preset']}' now means another planner, so this run is "
                 "not continued")
    return line


def _batch_learning(store, settings: dict) -> tuple[float, str] | None:
    """``(rate, line)``: the rate Adam runs at in a batched learning run, and why; None for
    B = 1 (which learns at lr under any rule) and for algorithms that do not learn."""
    from moghs.config import ConfigError
    from moghs.experiments.runs import with_made_defaults
    from moghs.search import SearchSettings
    try:
        made = SearchSettings.from_json(settings)
        if made.batch == 1:
            return None
        pinned = with_made_defaults(store, made)
        config = pinned.algorithm_config()
    except (ConfigError, TypeError, ValueError, KeyError):
        return None
    if not hasattr(config, "adam_lr"):
        return None
    if config.batch_lr == "linear":
        why = f"lr {config.lr:g} x {made.batch} designs per episode: batch_lr linear"
    else:
        old = (", the run made before the default became linear" if pinned is not made else "")
        why = f"lr {config.lr:g} at any batch: batch_lr fixed{old}"
    return config.adam_lr, f"Adam at {config.adam_lr:g} ({why})"


def _field_text(value) -> str:
    """A planner field as a user writes it with ``--set``: a task's own settings as
    ``spin:1.5``, not as a Python dict."""
    if isinstance(value, dict):
        return ",".join(f"{k}:{v:g}" for k, v in value.items())
    return str(value)


def _print_front(members, tasks) -> None:
    if not members:
        return
    header = "  ".join(f"{t:>10}" for t in tasks)
    print(f"{header}  rules")
    for key, rules, vec in sorted(members, key=lambda m: m[2], reverse=True):
        print("  ".join(f"{v:>10.4f}" for v in vec) + "  " + ", ".join(map(str, rules)))


def run_compact_cmd(args) -> int:
    from moghs.experiments.store import RunError, RunStore
    stores = []
    try:
        for path in args.run:  # open them all first: a bad path touches nothing
            stores.append(RunStore.open(path))
        for store in stores:
            before, after = store.compact()
            state = ("complete" if store.is_complete()
                     else f"unfinished, resumable from episode {store.episodes_done()}")
            print(f"{store.path}: {before / 1e6:.1f} MB -> {after / 1e6:.1f} MB ({state})")
    except RunError as exc:
        raise UserError(str(exc)) from None
    finally:
        for store in stores:
            store.close()
    return 0


def run_show_cmd(args) -> int:
    import numpy as np

    from moghs.experiments.metrics import hypervolume
    from moghs.experiments.results import WORLD_VERSION_WHY
    from moghs.experiments.runs import recorded_planner, uses_world
    from moghs.experiments.store import RunError, RunStore, current_world_version
    try:
        store = RunStore.open(args.run, readonly=True)
    except RunError as exc:
        raise UserError(str(exc)) from None
    settings = store.settings
    world, current = store.world_version, current_world_version()
    done = store.episodes_done()
    members = store.pareto_members()
    points = np.array([m[2] for m in members]) if members else np.zeros((0, len(settings["tasks"])))
    hv = hypervolume(points) if len(points) else 0.0
    infos = store.episode_infos()
    secs = {k: float(np.sum([t.get(k, 0.0) for _, _, t in infos]))
            for k in ("design", "evaluate", "learn", "design_ahead")}
    ahead = secs.pop("design_ahead")  # the design thread's own seconds, beside the driver's wait
    if ahead:
        secs["design_ahead"] = ahead
    learning = _batch_learning(store, settings)
    if args.json:
        print_json({"run": str(store.path), "settings": settings, "episodes_done": done,
                    "evaluations_done": len(store.evaluations()),
                    "world_version": world, "current_world_version": current,
                    "planner": recorded_planner(store),
                    "adam_lr": learning[0] if learning else None,
                    "hypervolume": hv, "seconds": secs,
                    "pareto": [{"design_key": k, "rules": r, "rewards": v} for k, r, v in members]})
        return 0
    print(f"run        {store.path}")
    print(f"algorithm  {settings['algo']}   tasks {','.join(settings['tasks'])}   seed {settings['seed']}"
          f"   preset {settings['preset']}   evaluator {settings['evaluator']}")
    if not uses_world(settings):
        why = " (unused: the mock evaluator simulates nothing)"
    elif world != current:
        why = f" (this moghs simulates version {current}: {WORLD_VERSION_WHY})"
    else:
        why = ""
    print(f"world      version {world}{why}")
    planner = _planner_line(store, settings)
    if planner:
        print(f"planner    {planner}")
    state = "complete" if store.is_complete() else "in progress or interrupted"
    batch = int(settings.get("batch", 1))
    per = f", {batch} designs per episode: {len(store.evaluations())} evaluations" if batch > 1 else ""
    print(f"progress   {done} / {settings['episodes']} episodes ({state}{per})")
    if learning:
        print(f"learning   {learning[1]}")
    aside = (f" (designed ahead beside the evaluations: {ahead:.1f} s; design is what the "
             "driver waited for)" if ahead else "")
    print(f"time       design {secs['design']:.1f} s, evaluation {secs['evaluate']:.1f} s, "
          f"learning {secs['learn']:.1f} s{aside}")
    print(f"front      {len(members)} designs, hypervolume {hv:.4f} (reference point: origin)")
    _print_front(members, settings["tasks"])
    return 0
