"""``moghs evaluate`` and ``moghs tasks``: score one design, list the objectives."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from .common import (UserError, add_grammar_option, add_rules_option, load_grammar_arg,
                     print_json, rules_arg)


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
    add_grammar_option(p)
    p.add_argument("--seed", type=int, default=0, help="planner seed (default 0)")
    p.add_argument("--preset", default="paper", help="planner preset: paper (default) or quick")
    p.add_argument("--set", "--planner-set", dest="overrides", action="append",
                   metavar="FIELD=VALUE",
                   help="override one planner setting, e.g. --set samples=32 (repeatable; "
                        "--planner-set is the same, as in search and compare)")
    p.add_argument("--threads", type=int, default=0,
                   help="threads for the planner's rollouts, shared by the tasks (default: all cores)")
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


def run_evaluate(args) -> int:
    from moghs.config import ConfigError, parse_overrides
    from moghs.control.config import planner_preset
    from moghs.tasks import TASKS, UnknownTaskError, evaluate_design, get_task

    names = [n.strip() for n in args.tasks.split(",") if n.strip()]
    if not names:
        raise UserError("--task needs at least one task name")
    for n in names:
        if n not in TASKS:
            raise UserError(str(UnknownTaskError(n)))
    if len(set(names)) != len(names):
        raise UserError("a task is named twice in --task")
    try:
        planner = planner_preset(args.preset, parse_overrides(args.overrides))
    except ConfigError as exc:
        raise UserError(str(exc)) from None
    if args.threads < 0:
        raise UserError("--threads must be 0 (all cores) or more")
    grammar = load_grammar_arg(args)
    rules = rules_arg(args)
    several = len(names) > 1
    inputs = None
    if args.replay:
        inputs = {}
        for n in names:
            if get_task(n).kind != "mpc":
                continue
            path = _per_task_path(args.replay, n, several)
            try:
                inputs[n] = np.load(path)
            except (OSError, ValueError) as exc:
                raise UserError(f"cannot read saved inputs {path}: {exc}") from None
    results = evaluate_design(rules, names, grammar, seed=args.seed, planner=planner,
                              threads=args.threads, inputs=inputs)
    if args.save_inputs:
        for r in results:
            if r.inputs is not None:
                np.save(_per_task_path(args.save_inputs, r.task, several), r.inputs)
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
