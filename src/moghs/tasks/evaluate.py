"""Score one design on several tasks: validity checks, then one run per task.

The tasks of one design are independent (the paper runs "MPC in parallel for
each task"), so planner tasks run in separate processes and share the cores;
design-only tasks are computed in-process.
"""

from __future__ import annotations

import concurrent.futures as futures
import multiprocessing
import time
from typing import Sequence

import numpy as np

from moghs.control.config import PlannerConfig
from moghs.control.mppi import default_threads
from moghs.grammar import Grammar, load_grammar
from moghs.robot.links import build_normalized_robot
from moghs.robot.presim import presimulate

from . import catalog  # noqa: F401  (registers the built-in tasks)
from .base import TaskResult, get_task


def invalid_results(task_names: Sequence[str], reason: str, seconds: float = 0.0) -> list[TaskResult]:
    return [TaskResult(n, None, False, reason, seconds, 0) for n in task_names]


def _run_one(args) -> TaskResult:
    name, overrides, robot, pre, seed, planner, threads, inputs = args
    task = get_task(name, **overrides)
    return task.evaluate(robot, pre, seed, planner, threads, inputs)


def evaluate_design(rules: Sequence[int], task_names: Sequence[str], grammar: Grammar | None = None,
                    seed: int = 0, planner: PlannerConfig = PlannerConfig(), threads: int = 0,
                    task_overrides: dict[str, dict] | None = None,
                    inputs: dict[str, np.ndarray] | None = None,
                    parallel: bool = True) -> list[TaskResult]:
    """Evaluate a rule sequence on each task, in the order given.

    An incomplete or self-colliding design is invalid for every task (no
    exception: invalid designs are an ordinary outcome of a search).
    ``inputs`` maps task names to saved planner inputs to replay instead of planning.
    """
    start = time.perf_counter()
    grammar = grammar or load_grammar()
    for name in task_names:  # fail fast on names before any work
        get_task(name, **(task_overrides or {}).get(name, {}))
    graph = grammar.derive(rules)
    if not graph.is_terminal:
        return invalid_results(task_names, "the design is not complete (rules still applicable: "
                               f"{grammar.applicable(graph)})", time.perf_counter() - start)
    robot = build_normalized_robot(graph)
    pre = presimulate(robot)
    if pre.self_collision:
        pairs = ", ".join(f"{a}-{b}" for a, b in pre.colliding_links)
        return invalid_results(task_names, f"self-collision (links {pairs})", time.perf_counter() - start)
    return evaluate_robot(robot, pre, task_names, seed, planner, threads, task_overrides, inputs,
                          parallel)


def evaluate_robot(robot, pre, task_names, seed=0, planner=PlannerConfig(), threads=0,
                   task_overrides=None, inputs=None, parallel=True) -> list[TaskResult]:
    task_overrides = task_overrides or {}
    inputs = inputs or {}
    kinds = {n: get_task(n, **task_overrides.get(n, {})).kind for n in task_names}
    planned = [n for n in task_names if kinds[n] == "mpc"]
    total = default_threads(threads or planner.threads)
    per_task = max(1, total // max(1, len(planned)))
    jobs = {n: (n, task_overrides.get(n, {}), robot, pre, seed, planner,
                per_task if n in planned else 1, inputs.get(n)) for n in task_names}
    results: dict[str, TaskResult] = {}
    if parallel and len(planned) > 1:
        ctx = multiprocessing.get_context("spawn")
        with futures.ProcessPoolExecutor(max_workers=len(planned), mp_context=ctx) as pool:
            running = {n: pool.submit(_run_one, jobs[n]) for n in planned}
            for n in task_names:
                if n not in running:
                    results[n] = _run_one(jobs[n])
            for n, fut in running.items():
                results[n] = fut.result()
    else:
        for n in task_names:
            results[n] = _run_one(jobs[n])
    return [results[n] for n in task_names]
