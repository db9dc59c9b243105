"""Score one design on several tasks: validity checks, then one run per task.

The tasks of one design are independent (the paper runs "MPC in parallel for
each task"), so planner tasks run in separate processes and share the cores;
design-only tasks are computed in-process.
"""

from __future__ import annotations

import concurrent.futures as futures
from concurrent.futures.process import BrokenProcessPool
import contextlib
import multiprocessing
import os
import threading
import time
from typing import Any, Mapping, NamedTuple, Sequence, Union

import numpy as np

from moghs.config import check_parallelism, check_seed
from moghs.control.config import PlannerConfig
from moghs.control.mppi import default_threads
from moghs.errors import MoghsError
from moghs.grammar import MAX_NODES, MAX_RULES, Grammar, load_grammar
from moghs.robot.links import build_normalized_robot
from moghs.robot.presim import presimulate

from . import catalog  # noqa: F401  (registers the built-in tasks)
from .base import TaskResult, check_planner_tasks, get_task


Inputs = Union[np.ndarray, str, os.PathLike]  # an array, or the path of a .npy file


class InputsError(MoghsError, ValueError):
    """Saved planner inputs that cannot be replayed: the file, or its shape for this design."""


class WorkerDied(MoghsError, RuntimeError):
    """A planner task's worker process was killed before it finished."""


def open_inputs(path: str | os.PathLike) -> np.ndarray:
    """A saved-inputs ``.npy`` file, memory-mapped: the checks that need no design.

    Mapped rather than read so that a huge or wrong file costs nothing before
    its shape is checked against the design (:func:`check_inputs`); pickles are
    refused, since a replay file is data and must not run code.
    """
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except OSError as exc:
        raise InputsError(f"cannot read saved inputs {path}: {exc.strerror or exc}") from None
    except (ValueError, EOFError):
        raise InputsError(f"saved inputs {path} are not a .npy file of numbers (expected a file "
                          "written by `moghs evaluate --save-inputs`; pickled data is not "
                          "loaded)") from None
    if not isinstance(arr, np.ndarray):
        arr.close()
        raise InputsError(f"saved inputs {path} are an .npz archive; expected a .npy array file "
                          "(as written by `moghs evaluate --save-inputs`)")
    _check_dtype(arr, f"saved inputs {path}")
    return arr


def _check_dtype(inputs: np.ndarray, source: str) -> None:
    # bool, complex, strings, records and objects are not controls
    if not (np.issubdtype(inputs.dtype, np.integer) or np.issubdtype(inputs.dtype, np.floating)):
        raise InputsError(f"{source} hold {inputs.dtype} values; expected real numbers")


def check_inputs(inputs: np.ndarray, dof: int, steps: int | tuple[int, int],
                 source: str) -> np.ndarray:
    """Inputs to replay on a design with ``dof`` joints, as a float array [steps, dof].

    ``steps`` is the exact number of control steps (an evaluation: the reward is
    a mean over the episode, so a shorter or longer replay scores something
    else, and an empty one scored NaN as valid), or an inclusive (least, most)
    range (a video). One column per joint; a 1-D array is one joint's column.
    Values must be finite: a NaN or infinite control is a corrupt file, not a
    motion to score. ``source`` names the inputs in errors ("saved inputs FILE").
    """
    inputs = np.asarray(inputs)
    _check_dtype(inputs, source)
    shape = list(inputs.shape)
    if inputs.ndim == 1 and dof == 1:
        inputs = inputs[:, None]
    if isinstance(steps, tuple):
        least, most = steps
        rows_ok = inputs.ndim == 2 and least <= inputs.shape[0] <= most
        want = (f"[steps, {dof}]: {least} to {most} rows, one per control step, and one column "
                f"per joint of this design")
    else:
        rows_ok = inputs.ndim == 2 and inputs.shape[0] == steps
        want = (f"[{steps}, {dof}]: one row per control step of the planner's episode "
                f"(episode_len {steps}; replay with the --preset and --set the inputs were "
                f"planned with) and one column per joint of this design")
    if inputs.ndim != 2 or inputs.shape[1] != dof or not rows_ok:
        raise InputsError(f"{source} have shape {shape}; expected {want}")
    out = np.array(inputs, dtype=float)
    bad = ~np.isfinite(out)
    if bad.any():
        row, col = (int(i) for i in np.argwhere(bad)[0])
        raise InputsError(f"{source} hold a non-finite value ({out[row, col]}) at row {row}, "
                          f"column {col}; expected finite numbers")
    return out


def invalid_results(task_names: Sequence[str], reason: str, seconds: float = 0.0) -> list[TaskResult]:
    return [TaskResult(n, None, False, reason, seconds, 0) for n in task_names]


class PlannerJob(NamedTuple):
    """One task of one built design: what a worker process (or a cluster node) needs to
    score it. Named, so that an executor can say which task a job is and give it the
    threads that it reserves for it (:mod:`moghs.search.executors`)."""
    name: str
    overrides: dict
    robot: Any
    pre: Any
    seed: int
    planner: PlannerConfig
    threads: int
    inputs: np.ndarray | None


def run_planner_job(job: PlannerJob) -> TaskResult:
    """Score one job (in a worker process, or here for design-only tasks)."""
    task = get_task(job.name, **job.overrides)
    return task.evaluate(job.robot, job.pre, job.seed, job.planner, job.threads, job.inputs)


def evaluate_design(rules: Sequence[int], task_names: Sequence[str], grammar: Grammar | None = None,
                    seed: int | Sequence[int] = 0, planner: PlannerConfig = PlannerConfig(),
                    threads: int = 0, task_overrides: dict[str, dict] | None = None,
                    inputs: Mapping[str, Inputs] | None = None,
                    parallel: bool = True, *, max_rules: int = MAX_RULES,
                    max_nodes: int = MAX_NODES,
                    pool: futures.Executor | None = None) -> list[TaskResult]:
    """Evaluate a rule sequence on each task, in the order given.

    An incomplete or self-colliding design is invalid for every task (no
    exception: invalid designs are an ordinary outcome of a search).
    ``inputs`` maps planner task names to saved inputs to replay instead of
    planning: arrays, or paths of ``.npy`` files (checked before any work, and
    named in errors). ``max_rules`` and ``max_nodes`` limit the design's size.
    """
    start = time.perf_counter()
    grammar = grammar or load_grammar()
    for s in ([seed] if isinstance(seed, (int, np.integer)) else seed):
        check_seed("seed", s)
    for name in task_names:  # fail fast on names before any work
        get_task(name, **(task_overrides or {}).get(name, {}))
    check_planner_tasks(planner)
    inputs = {n: _MappedInputs(v, open_inputs(v)) if isinstance(v, (str, os.PathLike)) else v
              for n, v in (inputs or {}).items()}
    graph = grammar.derive(rules, max_rules=max_rules, max_nodes=max_nodes)
    if not graph.is_terminal:
        return invalid_results(task_names, "the design is not complete (rules still applicable: "
                               f"{grammar.applicable(graph)})", time.perf_counter() - start)
    robot = build_normalized_robot(graph)
    pre = presimulate(robot)
    if pre.self_collision:
        pairs = ", ".join(f"{a}-{b}" for a, b in pre.colliding_links)
        return invalid_results(task_names, f"self-collision (links {pairs})", time.perf_counter() - start)
    return evaluate_robot(robot, pre, task_names, seed, planner, threads, task_overrides, inputs,
                          parallel, pool)


def evaluate_robot(robot, pre, task_names, seed: int | Sequence[int] = 0, planner=PlannerConfig(),
                   threads=0, task_overrides=None, inputs=None, parallel=True,
                   pool: futures.Executor | None = None) -> list[TaskResult]:
    """Score a built robot on each task; ``inputs`` as for :func:`evaluate_design`.

    ``seed`` is one seed for every task, or one per task (a search draws one per
    objective). Planner tasks run in ``pool`` when given (a search keeps one
    :class:`TaskPool` for its whole run, since starting processes per design would
    cost more than a design-only evaluation), else in a pool made for this call when
    there are several, else here; the threads are shared out among them. ``pool`` is
    anything with ``submit(run_planner_job, job)`` returning a future: a process pool,
    or an executor's bound pool that sends each :class:`PlannerJob` to a cluster.
    """
    seeds = [seed] * len(task_names) if isinstance(seed, (int, np.integer)) else list(seed)
    if len(seeds) != len(task_names):
        raise ValueError(f"{len(seeds)} seeds for {len(task_names)} tasks")
    for s in seeds:
        check_seed("seed", s)
    check_planner_tasks(planner)
    task_overrides = task_overrides or {}
    kinds = {n: get_task(n, **task_overrides.get(n, {})).kind for n in task_names}
    planned = [n for n in task_names if kinds[n] == "mpc"]
    inputs = _replay_inputs(inputs or {}, robot.dof, planner.episode_len, planned)
    total = default_threads(check_parallelism("threads", threads) or planner.threads)
    per_task = max(1, total // max(1, len(planned)))
    jobs = {n: PlannerJob(n, task_overrides.get(n, {}), robot, pre, s, planner,
                          per_task if n in planned else 1, inputs.get(n))
            for n, s in zip(task_names, seeds)}
    results: dict[str, TaskResult] = {}
    if planned and (pool is not None or (parallel and len(planned) > 1)):
        with contextlib.ExitStack() as stack:
            own = pool is None
            if own:
                pool = stack.enter_context(futures.ProcessPoolExecutor(
                    max_workers=len(planned), mp_context=multiprocessing.get_context("spawn")))
            running = {n: pool.submit(run_planner_job, jobs[n]) for n in planned}
            for n in task_names:
                if n not in running:
                    results[n] = run_planner_job(jobs[n])
            for n, fut in running.items():
                try:
                    results[n] = fut.result()
                except BrokenProcessPool:
                    if not own:  # the caller's pool: the caller decides (a search retries)
                        raise
                    discard_pool(pool)  # before the `with` joins it
                    raise WorkerDied(f"the worker process that planned task '{n}' died "
                                     f"(killed, or out of memory?)") from None
    else:
        for n in task_names:
            results[n] = run_planner_job(jobs[n])
    return [results[n] for n in task_names]


def discard_pool(broken: futures.ProcessPoolExecutor) -> None:
    """Shut down a process pool that lost a worker, without waiting, and end the workers it
    has left. Python ends them itself as the pool breaks, but not one that the pool was
    starting at that moment (a unit submitted meanwhile): that one would wait for work for
    ever, and so would whoever joins the pool, Python's exit included."""
    # The pool's own table of workers (there is no public one before Python 3.14): a
    # submission that is starting a worker holds the lock that shutdown takes, so once
    # shutdown returns, that worker is in the table too.
    workers = getattr(broken, "_processes", None)
    broken.shutdown(wait=False, cancel_futures=True)
    for worker in list((workers or {}).values()):
        with contextlib.suppress(Exception):  # already ended
            worker.terminate()


class TaskPool:
    """Worker processes for the planner tasks of many designs, started once (``spawn``:
    MuJoCo and torch do not survive a fork) and shut down by :meth:`close`.

    A process pool that loses a worker process (the system's out-of-memory killer, a
    ``kill``) is broken for good: every unit in it fails and it takes no more work. So
    :meth:`replace` drops a broken pool, and the next :meth:`executor` starts a fresh one;
    whoever ran units in the broken one decides whether to run them again
    (:class:`moghs.search.executors.LocalExecutor` does)."""

    def __init__(self, workers: int):
        self.workers = max(1, workers)
        self._pool: futures.ProcessPoolExecutor | None = None
        self._lock = threading.Lock()  # units are submitted, and pools replaced, from threads
        self._closed = False

    def executor(self) -> futures.ProcessPoolExecutor:
        with self._lock:
            if self._closed:  # a unit run again as the search closes: no new processes
                raise RuntimeError("the task pool is closed")
            if self._pool is None:
                self._pool = futures.ProcessPoolExecutor(
                    max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"))
            return self._pool

    def replace(self, broken: futures.ProcessPoolExecutor) -> None:
        """Drop ``broken`` if it is still the current pool (several of its units fail at
        once, and only the first replaces it), so that the next unit starts a fresh one."""
        with self._lock:
            if self._pool is broken:
                self._pool = None
        discard_pool(broken)

    def close(self) -> None:
        with self._lock:
            pool, self._pool, self._closed = self._pool, None, True
        if pool is not None:
            pool.shutdown(cancel_futures=True)


class _MappedInputs:
    """A saved-inputs file opened early (so a bad path fails before any work), checked later."""

    def __init__(self, path, array: np.ndarray):
        self.path, self.array = path, array


def _replay_inputs(inputs: Mapping[str, Inputs], dof: int, episode_len: int,
                   planned: Sequence[str]) -> dict[str, np.ndarray]:
    """Every replay input checked against the robot; inputs for a task that is not
    planned here would be ignored, so they are an error instead."""
    out = {}
    for name, value in inputs.items():
        if name not in planned:
            raise InputsError(f"inputs are given for task '{name}', which is not one of the "
                              f"planner tasks evaluated here ({', '.join(planned) or 'none'})")
        if isinstance(value, (str, os.PathLike)):
            value = _MappedInputs(value, open_inputs(value))
        if isinstance(value, _MappedInputs):
            out[name] = check_inputs(value.array, dof, episode_len, f"saved inputs {value.path}")
        else:
            out[name] = check_inputs(value, dof, episode_len, f"the inputs for task '{name}'")
    return out
