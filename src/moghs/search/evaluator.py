"""Evaluation dispatch: how the search gets reward vectors for designs.

Algorithms only see the :class:`Evaluator` interface: give it a request (rule
sequence, key, one seed per objective), get an outcome. Backends decide
where the work runs: :class:`TaskEvaluator` scores a design as ``moghs evaluate``
does, with the planner tasks in worker processes that live as long as the search;
:class:`MockEvaluator` is a cheap deterministic stand-in for tests and speed
measurements. A distributed backend (Ray) implements the same two methods.
"""

from __future__ import annotations

import dataclasses
import hashlib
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


class TaskEvaluator:
    """The real objectives: registered tasks, scored by the same code path as
    ``moghs evaluate`` (:func:`moghs.tasks.evaluate_design`), with planner tasks in
    worker processes that live as long as the search."""

    def __init__(self, objectives: Sequence[str], grammar_source: str | None = None,
                 planner: PlannerConfig = PlannerConfig(), workers: int = 0):
        from moghs.grammar import load_grammar
        from moghs.tasks import get_task
        from moghs.tasks.evaluate import TaskPool
        self.objectives = tuple(objectives)
        self.tasks = [get_task(n) for n in self.objectives]
        self.grammar_source = grammar_source or "terrestrial"
        self.grammar = load_grammar(self.grammar_source)
        self.planner = planner
        self.workers = workers if workers > 0 else (os.cpu_count() or 1)
        planned = sum(1 for t in self.tasks if t.kind == "mpc")
        self._pool = TaskPool(min(self.workers, planned)) if planned else None

    def evaluate(self, request: EvalRequest) -> EvalOutcome:
        from moghs.tasks import evaluate_design
        start = time.perf_counter()
        results = evaluate_design(request.rules, self.objectives, self.grammar, request.seeds,
                                  self.planner, self.workers,
                                  pool=self._pool.executor() if self._pool else None)
        return EvalOutcome([r.reward if r.valid else None for r in results],
                           [r.reason for r in results], time.perf_counter() - start,
                           sum(r.physics_steps for r in results))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()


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
