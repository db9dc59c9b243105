"""``moghs compare`` and ``moghs metrics``: the paper's comparison protocol and its table."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import (UserError, add_grammar_option, add_registry_help, add_setting_options,
                     algorithms_help, combos_help, print_json)
from .progress import ProgressBar
from .search_cmd import add_batch_option, add_executor_options, executor_from_args, parse_batch


def register(sub) -> None:
    p = sub.add_parser(
        "compare", help="run algorithms x seeds on a task combination and tabulate the metrics",
        description="The paper's protocol in one command: every algorithm runs with every seed on "
                    "the same budget (each an ordinary resumable run under OUT/runs/), then each "
                    "run's Pareto front is scored (HV, GD, IGD, IGD+) against the Pareto front of "
                    "the union of all runs, and table.md, table.csv, metrics.json and plots/ are "
                    "written. Interrupt it at any time and continue with --resume OUT; "
                    "--resume OUT with --seeds or --algos adds runs to it.",
        add_help=False)
    add_registry_help(p)
    combo_text = "a registered combo, or tasks separated by commas (e.g. flat,gap)"
    combo = p.add_argument("--combo", metavar="NAME",
                           help=combo_text + " (--help lists the registered ones)")
    combo.registry_help = lambda: combos_help(combo_text)
    algos_text = ("algorithms (default moghs,dweights,random); one that does not fit the "
                  "combination, or that its protocol leaves out, is skipped with the reason")
    # the defaults are None so that --resume can tell an option given from one left out
    algos = p.add_argument("--algos", default=None, metavar="A,B",
                           help=algos_text + "; with --resume: algorithms to add")
    algos.registry_help = lambda: algorithms_help(algos_text)
    p.add_argument("--seeds", default=None, metavar="N|S,S",
                   help="a count N (seeds 0..N-1, default 3) or a list of seeds; with --resume: "
                        "seeds to add")
    p.add_argument("--episodes", type=int, default=None, help="budget per run (default 2000)")
    p.add_argument("--preset", default=None, help="planner preset: paper (default, the original's MPPI), fast (1/8 of its physics), quick (demos) or tiny (smoke tests)")
    p.add_argument("--workers", type=int, default=None,
                   help="cores for each run's evaluations (default: all)")
    p.add_argument("--out", metavar="DIR", help="experiment directory (default exp/COMBO)")
    p.add_argument("--resume", metavar="DIR",
                   help="continue the experiment in DIR as it was started; with --seeds or "
                        "--algos, add those runs to it (nothing else can change)")
    add_setting_options(p, "algorithm setting for every algorithm that has it, e.g. --set opt_iter=5")
    add_batch_option(p, "; an algorithm that takes no batch is skipped with the reason",
                     default=None)
    add_executor_options(p, "; on a cluster every run goes at once, from this process")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    add_grammar_option(p)
    p.set_defaults(func=run_compare_cmd)

    m = sub.add_parser("metrics", help="recompute an experiment's metrics table from its runs",
                       description="Read every run of an experiment directory, recompute the "
                                   "reference front and each run's HV, GD, IGD and IGD+, rewrite "
                                   "table.md, table.csv, metrics.json and the plots, and print "
                                   "the table. Works on an unfinished experiment (marked "
                                   "preliminary).")
    m.add_argument("experiment", metavar="DIR")
    m.add_argument("--json", action="store_true", help="print metrics.json instead of the table")
    m.add_argument("--no-plots", action="store_true", help="skip the plots")
    m.add_argument("--upto", type=int, metavar="K",
                   help="compare every run as it stood after K episodes (equal budgets for an "
                        "unfinished experiment); written to DIR/upto-K/")
    m.add_argument("--complete-only", action="store_true",
                   help="leave out the runs that have not finished (with --upto: that have not "
                        "reached K episodes); the table names them")
    m.set_defaults(func=run_metrics_cmd)


def _seeds(text: str) -> list[int]:
    try:
        parts = [int(t) for t in text.replace(" ", "").split(",") if t]
    except ValueError:
        raise UserError(f"--seeds: expected a count or seeds separated by commas, got {text!r}") from None
    if len(parts) == 1 and "," not in text:
        if parts[0] < 1:
            raise UserError(f"--seeds: the count must be at least 1, got {parts[0]}")
        return list(range(parts[0]))
    if not parts or len(set(parts)) != len(parts):
        raise UserError(f"--seeds: give distinct seeds, got {text!r}")
    return parts


def _algos(text: str) -> list[str]:
    return [a.strip() for a in text.split(",") if a.strip()]


def _given(value, default):
    """An option's value, or its default where it was left out (None: not given)."""
    return default if value is None else value


def _fixed_options(args) -> list[tuple[str, bool]]:
    """(flag, whether given) of every option that makes an experiment and cannot change."""
    return [("--episodes", args.episodes is not None), ("--preset", args.preset is not None),
            ("--workers", args.workers is not None), ("--set", args.overrides is not None),
            ("--planner-set", args.planner_overrides is not None), ("--mock", args.mock),
            ("--batch", args.batch is not None), ("--grammar", args.grammar is not None)]


def _experiment(args):
    from moghs.config import ConfigError
    from moghs.experiments.combos import UnknownComboError, resolve_combo
    from moghs.experiments.compare import CompareSpec, Experiment, ExperimentError
    from moghs.search import UnknownAlgorithmError
    from moghs.tasks import UnknownTaskError
    try:
        if args.resume:
            if args.combo or args.out:
                raise UserError("--resume DIR continues an experiment as it was started; "
                                "leave out --combo and --out")
            fixed = [flag for flag, given in _fixed_options(args) if given]
            if fixed:  # refused, not ignored: the runs were made with the experiment's values
                raise UserError(f"--resume DIR continues an experiment as it was started, so "
                                f"{', '.join(fixed)} cannot be given (only --seeds and --algos, "
                                f"which add runs); start another experiment with --out")
            exp = Experiment.open(args.resume)
            added = exp.extend(_algos(_given(args.algos, "")),
                               [] if args.seeds is None else _seeds(args.seeds))
            if added:
                print(f"{exp.root}: added {added}", file=sys.stderr)
            return exp, True
        if not args.combo:
            raise UserError("give --combo NAME (or --resume DIR)")
        from moghs.config import parse_overrides
        combo = resolve_combo(args.combo, known_tasks=not args.mock)
        name = combo.name
        spec = CompareSpec(combo=name, tasks=list(combo.tasks),
                           algos=_algos(_given(args.algos, "moghs,dweights,random")),
                           seeds=_seeds(_given(args.seeds, "3")),
                           episodes=_given(args.episodes, 2000),
                           preset=_given(args.preset, "paper"),
                           workers=_given(args.workers, 0), grammar=args.grammar or "terrestrial",
                           planner_overrides=parse_overrides(args.planner_overrides),
                           algo_overrides=parse_overrides(args.overrides),
                           evaluator="mock" if args.mock else "tasks",
                           batch=parse_batch(_given(args.batch, "1")))
        return Experiment.create(Path(args.out or Path("exp") / name), spec), False
    except (ConfigError, UnknownComboError, UnknownAlgorithmError, UnknownTaskError,
            ExperimentError) as exc:
        raise UserError(str(exc)) from None


def run_compare_cmd(args) -> int:
    executor = executor_from_args(args)  # joins a cluster before the experiment is written
    try:
        return _compare(args, executor)
    finally:
        if executor is not None:
            executor.close()


def _compare(args, executor) -> int:
    from moghs.experiments.compare import compute_metrics, table_markdown, write_results
    from moghs.experiments.store import RunError
    from moghs.search import SearchError
    exp, resumed = _experiment(args)
    spec = exp.spec
    together = executor is not None  # on a cluster: every run at once, a bar each
    for algo, why in spec.skipped().items():
        print(f"moghs: note: {algo} skipped: {why}", file=sys.stderr)
    plan = spec.planned()
    per = f" of {spec.batch} designs" if spec.batch > 1 else ""
    print(f"{exp.root}: {spec.combo} ({','.join(spec.tasks)}), {len(plan)} runs of "
          f"{spec.episodes} episodes{per}{' (resumed)' if resumed else ''}", file=sys.stderr)
    bars = []

    def on_start(k, n, algo, seed, done):
        if not together:
            for b in bars:
                b.close()
            bars.clear()
        if done >= spec.episodes:
            print(f"[{k + 1}/{n}] {algo} seed {seed}: complete", file=sys.stderr)
            return None
        bar = ProgressBar(spec.episodes * spec.batch, done * spec.batch, args.quiet,
                          desc=f"[{k + 1}/{n}] {algo} s{seed}", position=k if together else None)
        bars.append(bar)
        return bar

    def on_wait(algo, seed, path):
        if not together:
            for b in bars:
                b.close()
            bars.clear()
        print(f"waiting for {path}: another process is running it", file=sys.stderr)

    try:
        exp.run(on_start, on_wait, executor)
    except KeyboardInterrupt:
        for b in bars:
            b.close()
        print(f"interrupted; continue with `moghs compare --resume {exp.root}`", file=sys.stderr)
        return 130
    except (RunError, SearchError) as exc:
        raise UserError(str(exc)) from None
    finally:
        for b in bars:
            b.close()
    res = compute_metrics(exp)
    paths = write_results(exp, res)
    print(table_markdown(res))
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def run_metrics_cmd(args) -> int:
    from moghs.experiments.compare import (Experiment, ExperimentError, compute_metrics, json_safe,
                                           table_markdown, write_results)
    from moghs.experiments.store import RunError
    try:
        exp = Experiment.open(args.experiment)
        res = compute_metrics(exp, upto=args.upto, complete_only=args.complete_only)
    except (ExperimentError, RunError) as exc:
        raise UserError(str(exc)) from None
    write_results(exp, res, plots=not args.no_plots)
    if args.json:
        print_json(json_safe(res))
    else:
        print(table_markdown(res))
    return 0
