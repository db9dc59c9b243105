"""Evaluation dispatch: how the search gets reward vectors for designs.

Algorithms only see the :class:`Evaluator` interface: give it a request (rule
sequence, key, one seed per objective), get an outcome. Backends decide
where the work runs: :class:`TaskEvaluator` runs the planner tasks of one
design in parallel worker processes that live as long as the search (spawning
a process per evaluation would cost more than a design-only evaluation);
:class:`MockEvaluator` is a cheap deterministic stand-in for tests and speed
measurements. A distributed backend (Ray) implements the same two methods.
"""

from __future__ import annotations

import concurrent.futures as futures
import dataclasses
import hashlib
import multiprocessing
import os
import time
from typing import Protocol, Sequence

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


class Evaluator(Protocol):
    objectives: tuple[str, ...]

    def evaluate(self, request: EvalRequest) -> EvalOutcome: ...

    def close(self) -> None: ...


def _evaluate_task(args):
    from moghs.grammar import load_grammar
    from moghs.robot.links import build_normalized_robot
    from moghs.robot.presim import presimulate
    from moghs.tasks import get_task
    grammar_source, rules, task_name, seed, planner, threads = args
    robot = build_normalized_robot(load_grammar(grammar_source).derive(rules))
    result = get_task(task_name).evaluate(robot, presimulate(robot), seed, planner, threads)
    return result.reward, result.reason, result.seconds, result.physics_steps


class TaskEvaluator:
    """The real objectives: registered tasks, planner tasks in worker processes."""

    def __init__(self, objectives: Sequence[str], grammar_source: str | None = None,
                 planner: PlannerConfig = PlannerConfig(), workers: int = 0):
        from moghs.tasks import get_task
        self.objectives = tuple(objectives)
        self.tasks = [get_task(n) for n in self.objectives]
        self.grammar_source = grammar_source or "terrestrial"
        self.planner = planner
        self.workers = workers if workers > 0 else (os.cpu_count() or 1)
        self._planned = [i for i, t in enumerate(self.tasks) if t.kind == "mpc"]
        self._pool = None

    def _executor(self):
        if self._pool is None and self._planned:
            n = max(1, min(self.workers, len(self._planned)))
            self._pool = futures.ProcessPoolExecutor(max_workers=n,
                                                     mp_context=multiprocessing.get_context("spawn"))
        return self._pool

    def evaluate(self, request: EvalRequest) -> EvalOutcome:
        from moghs.grammar import load_grammar
        from moghs.robot.links import build_normalized_robot
        from moghs.robot.presim import presimulate
        start = time.perf_counter()
        threads = max(1, self.workers // max(1, len(self._planned)))
        rewards: list = [None] * len(self.tasks)
        reasons: list = [None] * len(self.tasks)
        steps = 0
        pending = {}
        if self._planned:
            pool = self._executor()
            for i in self._planned:
                args = (self.grammar_source, tuple(request.rules), self.objectives[i],
                        request.seeds[i], self.planner, threads)
                pending[i] = pool.submit(_evaluate_task, args)
        others = [i for i in range(len(self.tasks)) if i not in pending]
        if others:
            robot = build_normalized_robot(load_grammar(self.grammar_source).derive(request.rules))
            pre = presimulate(robot)
            for i in others:
                r = self.tasks[i].evaluate(robot, pre, request.seeds[i], self.planner, 1)
                rewards[i], reasons[i] = r.reward, r.reason
                steps += r.physics_steps
        for i, fut in pending.items():
            rewards[i], reasons[i], _, s = fut.result()
            steps += s
        return EvalOutcome(rewards, reasons, time.perf_counter() - start, steps)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


class MockEvaluator:
    """Deterministic, structured stand-in: objectives are cheap functions of the morphology.

    Objective i scores a different trade-off (more legs, fewer links, more
    hinges, ...) plus a small seed-dependent term, so fronts are non-trivial
    and repeated evaluations differ like a noisy planner's would.
    """

    def __init__(self, objectives: Sequence[str] = ("mock_a", "mock_b"), grammar_source: str | None = None,
                 noise: float = 0.05):
        self.objectives = tuple(objectives)
        self.grammar_source = grammar_source or "terrestrial"
        self.noise = noise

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
