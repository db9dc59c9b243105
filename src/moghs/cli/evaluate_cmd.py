"""``moghs evaluate`` and ``moghs tasks``: score one design, list the objectives."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

from .common import UserError, add_grammar_option, add_rules_option, load_grammar_arg, print_json
from .design_cmd import add_size_options, limited_rules


def register(sub) -> None:
    t = sub.add_parser("tasks", help="list the tasks (objectives) designs can be scored on",
                       description="List registered tasks: name, kind (mpc: planned with MPPI; "
                                   "passive: simulated without planning; design: a formula of "
                                   "the morphology) and a one-line description.")
    t.add_argument("--json", action="store_true", help="print JSON")
    t.set_defaults(func=run_tasks)

    p = sub.add_parser(
        "evaluate", help="score a design on one or more tasks",
        description="Derive a design from a rule sequence and score it on each task: MPPI "
                    "plans the motion for 'mpc' tasks (several tasks run in parallel "
                    "processes). Invalid designs (incomplete, self-colliding, blow-ups) are "
                    "reported with valid=false and a reason, exit code 0.")
    p.add_argument("--task", "--tasks", dest="tasks", required=True, metavar="NAME[,NAME...]",
                   help="task names (see `moghs tasks`)")
    add_rules_option(p)
    add_size_options(p)
    add_grammar_option(p)
    p.add_argument("--seed", type=int, default=0, help="planner seed, 0 to 2**63 - 1 (default 0)")
    p.add_argument("--preset", default="paper", help="planner preset: paper (default, the original's MPPI), fast (1/8 of its physics), quick (demos) or tiny (smoke tests)")
    p.add_argument("--set", "--planner-set", dest="overrides", action="append",
                   metavar="FIELD=VALUE",
                   help="override one planner setting, e.g. --set samples=32 (repeatable; "
                        "--planner-set is the same, as in search and compare)")
    p.add_argument("--threads", type=int, default=0,
                   help="threads for the planner's rollouts, shared by the tasks (default: all "
                        "cores; more than the cores are lowered to the core count)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--save-inputs", metavar="FILE.npy",
                   help="save the planned inputs (several tasks: FILE.<task>.npy)")
    p.add_argument("--replay", metavar="FILE.npy",
                   help="replay saved inputs instead of planning (several tasks: FILE.<task>.npy)")
    p.set_defaults(func=run_evaluate)


def run_tasks(args) -> int:
    from moghs.tasks import list_tasks
    rows = list_tasks()
    if args.json:
        print_json([{"name": n, "kind": k, "description": d} for n, k, d in rows])
        return 0
    width = max(len(n) for n, _, _ in rows)
    for n, k, d in rows:
        print(f"{n:<{width}}  {k:<7}  {d}")
    return 0


def _per_task_path(path: str, task: str, several: bool) -> Path:
    p = Path(path)
    return p.with_name(f"{p.stem}.{task}{p.suffix or '.npy'}") if several else p


def warnings_as_lines(fn, *args):
    """Call fn, printing each ParallelismWarning it raises as one ``moghs: warning:`` line
    (Python's default display adds the source line and file name of the warning)."""
    from moghs.config import ParallelismWarning
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ParallelismWarning)
        out = fn(*args)
    for w in caught:
        if issubclass(w.category, ParallelismWarning):
            print(f"moghs: warning: {w.message}", file=sys.stderr)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return out


def run_evaluate(args) -> int:
    from moghs.config import ConfigError, check_parallelism, check_seed, parse_overrides
    from moghs.control.config import planner_preset
    from moghs.errors import MoghsError
    from moghs.tasks import get_task, parse_task_list
    from moghs.tasks.evaluate import evaluate_design

    try:
        names = list(parse_task_list(args.tasks))
    except MoghsError as exc:
        raise UserError(f"--task: {exc}") from None
    check_seed("--seed", args.seed)
    try:
        planner = warnings_as_lines(planner_preset, args.preset, parse_overrides(args.overrides))
    except ConfigError as exc:
        raise UserError(str(exc)) from None
    threads = warnings_as_lines(check_parallelism, "--threads", args.threads)
    rules, limits = limited_rules(args)
    grammar = load_grammar_arg(args)
    several = len(names) > 1
    planned = [n for n in names if get_task(n).kind == "mpc"]
    for flag, value in (("--replay", args.replay), ("--save-inputs", args.save_inputs)):
        if value and not planned:
            raise UserError(f"{flag}: none of the tasks ({', '.join(names)}) is planned (kind "
                            "mpc), so there are no planner inputs to save or replay")
    if args.save_inputs:  # before minutes of planning, not after
        folder = _per_task_path(args.save_inputs, planned[0], several).parent
        if not folder.is_dir():
            raise UserError(f"--save-inputs: the folder {folder} does not exist")
    inputs = None
    if args.replay:  # paths: evaluate_design checks each file against the design it derives
        inputs = {n: _per_task_path(args.replay, n, several) for n in planned}
    results = evaluate_design(rules, names, grammar, seed=args.seed, planner=planner,
                              threads=threads, inputs=inputs, **limits)
    if args.save_inputs:
        for r in results:
            if r.inputs is not None:
                path = _per_task_path(args.save_inputs, r.task, several)
                try:
                    np.save(path, r.inputs)
                except OSError as exc:
                    raise UserError(f"cannot write the inputs of task '{r.task}' to {path}: "
                                    f"{exc.strerror or exc}") from None
    if args.json:
        print_json({"rules": rules, "seed": args.seed, "preset": args.preset,
                    "results": [r.as_dict() for r in results]})
        return 0
    print(f"{'task':<12} {'reward':>9} {'valid':<5} {'seconds':>8} {'physics_steps':>13}  reason")
    for r in results:
        reward = f"{r.reward:9.4f}" if r.reward is not None else f"{'-':>9}"
        print(f"{r.task:<12} {reward} {str(r.valid).lower():<5} {r.seconds:8.2f} "
              f"{r.physics_steps:>13}  {r.reason or ''}")
    sys.stdout.flush()
    return 0
