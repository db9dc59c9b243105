"""The design phase shared by GHS and MOGHS: K rollouts advanced in lockstep.

A recorded deviation from RoboGrammar: a child whose design provably cannot
be completed within the remaining depth (a lower bound on the rules it still
needs, from :meth:`DesignSpace.steps_to_complete`) is never chosen. The
original would take it and fail the whole rollout at depth 40; with an
untrained or greedy heuristic that repeats hundreds of times per episode.

Each step gathers the children of every rollout that chose the greedy move
and scores them in one batched network call, instead of one call per rollout
(spec search.md §7). A state with a single applicable rule needs no scoring.
Random draws happen in rollout order, so a run is reproducible from its seed.

A batched episode calls this once per slot (and again when a round finds no new
design); an :class:`EpisodeMemo` carries the rule applications across those
calls, since the grammar's children of a graph never change, and the scores of
one slot's rounds, whose network and weight are the same. It holds what one
episode visits, and is dropped with the episode.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from moghs.grammar import Graph

from ..space import DesignSpace
from .base import SearchError


@dataclasses.dataclass
class Candidate:
    key: str
    rules: list[int]
    path: list[str]


@dataclasses.dataclass
class RolloutHooks:
    """What an algorithm learns from rollouts (MOGHS's DAG); all optional."""
    # kids map rule -> (child key, child graph)
    child_filter: Callable[[str, dict], dict] | None = None
    on_expand: Callable[[str, dict], None] | None = None
    on_transition: Callable[[str, str, int], None] | None = None
    on_fail: Callable[[str, str], None] | None = None  # (state key, reason)
    exhausted: Callable[[], bool] | None = None


class EpisodeMemo:
    """Children per graph object, kept by identity (the memo holds the graphs, so
    ids stay unique), for the design-phase calls of one episode."""
    __slots__ = ("expanded",)

    def __init__(self):
        self.expanded: dict[int, tuple[Graph, dict[int, tuple[str, Graph]]]] = {}


class _Rollout:
    __slots__ = ("key", "graph", "rules", "path", "trials")

    def __init__(self, space: DesignSpace):
        self.trials = 0
        self.restart(space)

    def restart(self, space: DesignSpace):
        self.key, self.graph = space.initial, space.initial_graph
        self.rules, self.path = [], [space.initial]


def lockstep_rollouts(space: DesignSpace, rng: np.random.Generator, k: int, depth: int, eps: float,
                      score: Callable[[list[str]], np.ndarray], max_trials: int,
                      hooks: RolloutHooks = RolloutHooks(), stats: dict | None = None,
                      memo: EpisodeMemo | None = None, values: dict[str, float] | None = None
                      ) -> list[Candidate]:
    """K valid complete designs, each by ε-greedy rule choices (greedy = highest score).

    ``memo``: the episode's rule applications, shared with its other calls;
    ``values``: scores already computed by this same ``score`` (filled in here).
    """
    active = [_Rollout(space) for _ in range(k)]
    expanded = (memo if memo is not None else EpisodeMemo()).expanded
    # The network is frozen during the design phase: a state's score is computed
    # once per episode, so restarted rollouts re-walk known states for free.
    values = values if values is not None else {}
    done: dict[int, Candidate] = {}
    stats = stats if stats is not None else {}

    def fail(i: int, r: _Rollout, reason: str):
        stats[reason] = stats.get(reason, 0) + 1
        if hooks.on_fail is not None:
            hooks.on_fail(r.key, reason)
        if hooks.exhausted is not None and hooks.exhausted():
            raise SearchError("every design state is marked invalid: the design space is exhausted")
        r.trials += 1
        if r.trials >= max_trials:
            raise SearchError(f"no valid design after {max_trials} rollouts ({reason})")
        r.restart(space)

    while len(done) < k:
        moves: dict[int, dict[int, str]] = {}
        greedy: dict[int, dict[int, str]] = {}
        for i, r in enumerate(active):
            if i in done:
                continue
            entry = expanded.get(id(r.graph))
            if entry is None:
                entry = expanded[id(r.graph)] = (r.graph, space.children(r.graph, tuple(r.rules), r.key))
            kids = entry[1]
            if hooks.on_expand is not None:
                hooks.on_expand(r.key, kids)
            if hooks.child_filter is not None:
                kids = hooks.child_filter(r.key, kids)
            # children that provably cannot be completed within the depth limit
            left = depth - len(r.rules) - 1
            kids = {a: c for a, c in kids.items() if space.steps_to_complete(*c) <= left}
            if not kids:
                fail(i, r, "no_action")
                continue
            if len(kids) == 1 or rng.random() < eps:
                rules = list(kids)
                rule = rules[int(rng.integers(len(rules)))] if len(rules) > 1 else rules[0]
                moves[i] = {rule: kids[rule]}
            else:
                greedy[i] = kids
        if greedy:
            batch = [c for c in dict.fromkeys(c for kids in greedy.values() for c, _ in kids.values())
                     if c not in values]
            if batch:
                values.update(zip(batch, np.asarray(score(batch), dtype=float)))
            for i, kids in greedy.items():
                rules = list(kids)
                best = int(np.argmax([values[kids[a][0]] for a in rules]))  # ties: lowest rule
                moves[i] = {rules[best]: kids[rules[best]]}
        for i in sorted(moves):
            r = active[i]
            (rule, (child, graph)), = moves[i].items()
            r.rules.append(rule)
            r.path.append(child)
            if hooks.on_transition is not None:
                hooks.on_transition(r.key, child, len(r.rules))
            r.key, r.graph = child, graph
            if space.is_terminal(child):
                if space.self_collides(child):
                    fail(i, r, "self_collision")
                else:
                    done[i] = Candidate(child, list(r.rules), list(r.path))
            elif len(r.rules) >= depth:
                fail(i, r, "step_exceeded")
    return [done[i] for i in range(k)]
