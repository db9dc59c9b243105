"""Evaluation dispatch: how the search gets reward vectors for designs.

Algorithms only see the :class:`Evaluator` interface: give it a request (rule
sequence, key, one seed per objective), get an outcome. Backends decide
where the work runs: :class:`TaskEvaluator` scores a design as ``moghs evaluate``
does, with the planner tasks in worker processes that live as long as the search;
:class:`MockEvaluator` is a cheap deterministic stand-in for tests and speed
measurements. Where the work runs is an executor's business
(:mod:`moghs.search.executors`): this machine's worker processes by default, or a
Ray cluster; each evaluation's work there is keyed by (run, episode, slot), which the
episode loop passes as ``ids``.

A batched episode (``--batch B``) hands its B requests to :meth:`Evaluator.evaluate_many`
at once, so a backend may score them concurrently. Every outcome depends on its request
alone (its design and seeds), never on what else is in flight or in which order work
finishes; the outcomes come back in request order, and ``on_outcome`` hears of each one
as it finishes, so the episode loop commits it at once and a run killed mid-batch keeps
the evaluations already done.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import time
from typing import Callable, Protocol, Sequence

import numpy as np

from moghs.control.config import PlannerConfig


@dataclasses.dataclass(frozen=True)
class EvalRequest:
    key: str
    rules: tuple[int, ...]
    seeds: tuple[int, ...]  # one planner seed per objective


@dataclasses.dataclass
class EvalOutcome:
    rewards: list[float | None]  # per objective; None where that objective is invalid
    reasons: list[str | None]
    seconds: float
    physics_steps: int = 0

    @property
    def valid(self) -> bool:
        return all(r is not None for r in self.rewards)

    def vector(self, invalid_reward: float) -> np.ndarray:
        """The reward vector the search learns from: invalid objectives get the sentinel."""
        return np.array([invalid_reward if r is None else r for r in self.rewards], dtype=float)


OnOutcome = Callable[[int, EvalOutcome], None]  # (index of the request, its outcome)
Ids = Sequence[tuple[int, int]]  # (episode, slot) of each request


class Evaluator(Protocol):
    objectives: tuple[str, ...]

    def evaluate(self, request: EvalRequest) -> EvalOutcome: ...

    def evaluate_many(self, requests: Sequence[EvalRequest], on_outcome: OnOutcome | None = None,
                      ids: Ids | None = None) -> list[EvalOutcome]:
        """The outcomes of ``requests``, in their order. This default scores them one after
        the other; a backend with spare workers overrides it to score them concurrently.
        ``ids``: each request's (episode, slot), the key of its work on an executor (None
        from callers outside a run: each call's work is then keyed afresh)."""
        out = []
        for i, request in enumerate(requests):
            out.append(self.evaluate(request))
            if on_outcome is not None:
                on_outcome(i, out[-1])
        return out

    def close(self) -> None: ...


class _Keyed:
    """Keys for the work of requests that come without ids (a caller outside a run): a run
    name of their own and a fresh pseudo-episode per call, so no two calls share a key."""

    def __init__(self, run: str):
        self.run, self._calls = run, 0

    def keys(self, n: int, ids: Ids | None) -> tuple[str, list[tuple[int, int]]]:
        if ids is not None:
            return self.run, [(int(e), int(s)) for e, s in ids]
        self._calls += 1
        return self.run + "#direct", [(self._calls, i) for i in range(n)]


class TaskEvaluator(Evaluator):
    """The real objectives: registered tasks, scored by the same code path as
    ``moghs evaluate`` (:func:`moghs.tasks.evaluate_design`), with planner tasks in
    worker processes that live as long as the search, or on the ``executor`` given
    (a Ray cluster; the caller then owns and closes it). ``run`` names the run in the
    keys of its work."""

    def __init__(self, objectives: Sequence[str], grammar_source: str | None = None,
                 planner: PlannerConfig = PlannerConfig(), workers: int = 0, batch: int = 1,
                 executor=None, run: str = ""):
        from moghs.grammar import load_grammar
        from moghs.tasks import get_task

        from .executors import LocalExecutor
        self.objectives = tuple(objectives)
        self.tasks = [get_task(n) for n in self.objectives]
        self.grammar_source = grammar_source or "terrestrial"
        self.grammar = load_grammar(self.grammar_source)
        self.planner = planner
        self.workers = workers if workers > 0 else (os.cpu_count() or 1)
        self.planned = sum(1 for t in self.tasks if t.kind == "mpc")
        # a batch of B designs has B x planned planner tasks that can run at once
        slots = min(self.workers, self.planned * max(1, batch))
        self._owns = executor is None
        self.executor = LocalExecutor(slots) if executor is None and self.planned else executor
        self._keyed = _Keyed(run)
        # threads of one evaluation (evaluate_design gives each planner task its share):
        # the cores, shared out among the planner tasks that run at the same time
        self._threads = (self.workers if slots <= self.planned
                         else max(1, self.workers // slots) * self.planned)

    def evaluate(self, request: EvalRequest) -> EvalOutcome:
        return self.evaluate_many([request])[0]

    def _evaluate(self, request: EvalRequest, threads: int, pool=None) -> EvalOutcome:
        from moghs.tasks import evaluate_design
        start = time.perf_counter()
        results = evaluate_design(request.rules, self.objectives, self.grammar, request.seeds,
                                  self.planner, threads, pool=pool)
        return EvalOutcome([r.reward if r.valid else None for r in results],
                           [r.reason for r in results], time.perf_counter() - start,
                           sum(r.physics_steps for r in results))

    def evaluate_many(self, requests, on_outcome=None, ids=None):
        """Every design's planner tasks go to the executor at once, each keyed by the
        design's (episode, slot) and its task; a thread per design does its in-process
        part (derivation, presimulation, design-only tasks) and waits for its planner
        tasks. Without planner tasks nothing would run in parallel, so the designs are
        scored in order. On this machine the threads of one evaluation are the cores
        shared out (all of them for a lone design); a cluster's executor gives each
        planner task its own count (:meth:`Executor.unit_threads`)."""
        if self.executor is None:  # design-only objectives: nothing to send anywhere
            return [self._evaluate_one(r, self.workers, None, i, on_outcome)
                    for i, r in enumerate(requests)]
        run, keys = self._keyed.keys(len(requests), ids)
        unit = self.executor.unit_threads(self.planner.threads, self.planned * len(requests))
        pools = [self.executor.bind(run, e, s, unit) for e, s in keys]
        if len(requests) < 2:
            with self.executor.waiting():
                return [self._evaluate_one(requests[0], self.workers, pools[0], 0, on_outcome)]
        import concurrent.futures as futures
        out: list[EvalOutcome | None] = [None] * len(requests)
        threads = futures.ThreadPoolExecutor(max_workers=len(requests))
        try:
            running = {threads.submit(self._evaluate, r, self._threads, pool): i
                       for i, (r, pool) in enumerate(zip(requests, pools))}
            with self.executor.waiting():  # other runs on a shared driver take turns meanwhile
                for fut in futures.as_completed(running):
                    i = running[fut]
                    out[i] = fut.result()
                    if on_outcome is not None:
                        on_outcome(i, out[i])
        except BaseException:
            # an interrupt or a failed commit: do not wait here for the designs in flight
            # (close() stops the worker pool they wait on)
            threads.shutdown(wait=False, cancel_futures=True)
            raise
        threads.shutdown()
        return out

    def _evaluate_one(self, request, threads, pool, i, on_outcome) -> EvalOutcome:
        outcome = self._evaluate(request, threads, pool)
        if on_outcome is not None:
            on_outcome(i, outcome)
        return outcome

    def close(self) -> None:
        if self._owns and self.executor is not None:
            self.executor.close()


class MockEvaluator(Evaluator):
    """Deterministic, structured stand-in: objectives are cheap functions of the morphology.

    Objective i scores a different trade-off (more legs, fewer links, more
    hinges, ...) plus a small seed-dependent term, so fronts are non-trivial
    and repeated evaluations differ like a noisy planner's would.
    """

    def __init__(self, objectives: Sequence[str] = ("mock_a", "mock_b"), grammar_source: str | None = None,
                 noise: float = 0.05, executor=None, run: str = ""):
        self.objectives = tuple(objectives)
        self.grammar_source = grammar_source or "terrestrial"
        self.noise = noise
        # On a cluster's executor each evaluation is one unit (the mock has no planner
        # tasks to split it into), so mock runs exercise the cluster path cheaply; on this
        # machine they stay in-process, microseconds each.
        self.executor = executor if executor is not None and executor.kind != "local" else None
        self._keyed = _Keyed(run)

    def __getstate__(self):  # what a cluster's worker gets: the mock without the executor
        return {**self.__dict__, "executor": None, "_keyed": None}

    def evaluate_many(self, requests, on_outcome=None, ids=None):
        if self.executor is None:
            return Evaluator.evaluate_many(self, requests, on_outcome)
        from .executors import gather, unit_key
        run, keys = self._keyed.keys(len(requests), ids)
        return gather(self.executor, [unit_key(run, e, s) for e, s in keys], _mock_evaluate,
                      [(self, r) for r in requests], on_outcome)

    def evaluate(self, request: EvalRequest) -> EvalOutcome:
        from moghs.grammar import load_grammar
        from moghs.robot.links import build_normalized_robot
        start = time.perf_counter()
        robot = build_normalized_robot(load_grammar(self.grammar_source).derive(request.rules))
        n = len(robot.links)
        features = np.array([n, robot.dof, sum(1 for l in robot.links if l.radius < 0.03),
                             sum(l.length for l in robot.links)], dtype=float)
        rewards = []
        for i, seed in enumerate(request.seeds):
            h = hashlib.blake2b(f"{request.key}|{i}".encode(), digest_size=8).digest()
            base = int.from_bytes(h, "little") / 2 ** 64  # fixed per design and objective
            jitter = np.random.default_rng([seed, i]).uniform(0.0, self.noise)
            shape = [10.0 / n, 0.5 * features[1] ** 0.5, 0.3 * features[2] ** 0.5, features[3]][i % 4]
            rewards.append(float(shape + base + jitter))
        return EvalOutcome(rewards, [None] * len(rewards), time.perf_counter() - start, 0)

    def close(self) -> None:
        pass


def _mock_evaluate(mock: MockEvaluator, request: EvalRequest) -> EvalOutcome:
    """One mock evaluation as a cluster's unit."""
    return mock.evaluate(request)
