"""The design space as the search sees it: graphs, their keys, and what is memoised per key.

One subtlety decides what may be cached by key. A key identifies a graph up
to the order of its nodes and edges, but a rule applies at its *first*
match, which depends on that order: two graphs with one key can have
different children under the same rule (legs on a different segment).
Transitions are therefore always computed from the actual graph a rollout
holds. What is invariant under reordering is memoised per key: which rules
apply, completeness, the self-collision test, the lower bound on the steps
still needed, and (in the heuristic) the features.
"""

from __future__ import annotations

import math
from collections import OrderedDict

from moghs.grammar import Grammar, Graph, JointType, LinkShape, design_key, initial_graph
from moghs.robot.links import build_normalized_robot
from moghs.robot.presim import self_collisions


def max_reductions(grammar: Grammar) -> tuple[int, int]:
    """The most nonterminal nodes, and edges, that one rule application can remove.

    A rule removes a nonterminal node by deleting it or by giving a common node
    a shape, and creates one per new shapeless node; likewise for edges without
    a joint type (an LHS edge counted once even if it matches parallel edges).
    """
    best_nodes = best_edges = 0
    for r in grammar.rules:
        common_l = {l for l, _ in r.common_nodes}
        common_r = {rr for _, rr in r.common_nodes}
        shaped = sum(1 for _, rr in r.common_nodes if r.rhs.nodes[rr].attrs.shape != LinkShape.NONE)
        deleted = len(r.lhs.nodes) - len(common_l)
        created = sum(1 for i, n in enumerate(r.rhs.nodes)
                      if i not in common_r and n.attrs.shape == LinkShape.NONE)
        best_nodes = max(best_nodes, shaped + deleted - created)
        common_el = {l for l, _ in r.common_edges}
        common_er = {rr for _, rr in r.common_edges}
        e_deleted = len(r.lhs.edges) - len(common_el)
        e_created = sum(1 for i, e in enumerate(r.rhs.edges)
                        if i not in common_er and e.attrs.joint_type == JointType.NONE)
        best_edges = max(best_edges, e_deleted - e_created)
    return best_nodes, best_edges


def deletion_credits(grammar: Grammar) -> dict[str, int]:
    """Label -> how many incident edges a rule deleting such a node removes with it
    (key "" for rules that delete a node of any label)."""
    credits: dict[str, int] = {}
    for r in grammar.rules:
        common = {l for l, _ in r.common_nodes}
        for i, node in enumerate(r.lhs.nodes):
            if i in common:
                continue
            k = sum(1 for e in r.lhs.edges if i in (e.tail, e.head))
            label = node.attrs.require_label
            credits[label] = max(credits.get(label, 0), k)
    return credits


class DesignSpace:
    def __init__(self, grammar: Grammar, graph_cache: int = 50_000):
        self.grammar = grammar
        self._reduce_nodes, self._reduce_edges = max_reductions(grammar)
        self._credits = deletion_credits(grammar)
        self.initial_graph = initial_graph()
        self.initial = design_key(self.initial_graph)
        # a representative graph per key (for features and the collision test),
        # bounded; any key can be rebuilt from the rule sequence that first reached it
        self._graphs: OrderedDict[str, Graph] = OrderedDict()
        self._capacity = graph_cache
        self._derivation: dict[str, tuple[int, ...]] = {self.initial: ()}
        self._applicable: dict[str, tuple[int, ...]] = {}
        self._terminal: dict[str, bool] = {}
        self._collides: dict[str, bool] = {}
        self._lower_bound: dict[str, float] = {}
        self._log: list[tuple[str, tuple[int, ...]]] = []
        self.remember(self.initial, self.initial_graph, ())
        self._log.clear()  # the initial state is known to every run

    # -- per-key memo ----------------------------------------------------------
    def remember(self, key: str, g: Graph, rules: tuple[int, ...]) -> None:
        """Make a key known, reached by ``rules`` as graph ``g``.

        The representative graph of a key is always the graph of its first
        derivation (``g`` is cached only when it came by that route): features
        depend on node order, so a key's graph must not depend on which route
        happened to refill the bounded cache, nor on whether the run was resumed.
        """
        rules = tuple(rules)
        first = self._derivation.get(key)
        if first is None:
            first = self._derivation[key] = rules
            self._log.append((key, rules))
        if key not in self._terminal:
            self._terminal[key] = g.is_terminal
        if key in self._graphs:
            self._graphs.move_to_end(key)
            return
        if first != rules:
            return
        self._graphs[key] = g
        if len(self._graphs) > self._capacity:
            self._graphs.popitem(last=False)

    def take_log(self) -> list[tuple[str, tuple[int, ...]]]:
        """The (key, first derivation) of every key made known since the last call.

        The search stores it with each episode and :meth:`replay_log` restores it on
        resume, so a resumed run knows every key by the route the uninterrupted run
        first reached it by, not only the keys on evaluated paths.
        """
        log, self._log = self._log, []
        return log

    def replay_log(self, log) -> None:
        for key, rules in log:
            self._derivation.setdefault(key, tuple(rules))

    def merge_log(self, log) -> None:
        """Take another copy's :meth:`take_log` (a forked design worker's) as if its keys had
        been made known here: a key new here gets that first derivation, and is logged."""
        for key, rules in log:
            if key not in self._derivation:
                self._derivation[key] = rules = tuple(rules)
                self._log.append((key, rules))

    def derivation(self, key: str) -> tuple[int, ...]:
        """The rule sequence that first reached this key (rebuilds its representative)."""
        return self._derivation[key]

    def register(self, key: str, rules) -> None:
        """Make a key known by its rule sequence (a resumed run's states)."""
        self._derivation.setdefault(key, tuple(rules))

    def graph(self, key: str) -> Graph:
        """The graph of the key's first derivation (the node order of that route)."""
        g = self._graphs.get(key)
        if g is None:
            rules = self._derivation.get(key)
            if rules is None:
                raise KeyError(f"unknown design state {key}")
            g = self.grammar.derive(rules)
            self.remember(key, g, rules)
        return g

    def applicable(self, key: str, g: Graph) -> tuple[int, ...]:
        rules = self._applicable.get(key)
        if rules is None:
            rules = self._applicable[key] = tuple(self.grammar.applicable(g))
        return rules

    def children(self, g: Graph, rules: tuple[int, ...], key: str | None = None
                 ) -> dict[int, tuple[str, Graph]]:
        """Rule -> (child key, child graph) of this very graph, ascending rule order."""
        key = key or design_key(g)
        out = {}
        for rule in self.applicable(key, g):
            child = self.grammar.try_apply(g, rule)
            ckey = design_key(child)
            self.remember(ckey, child, rules + (rule,))
            out[rule] = (ckey, child)
        return out

    def is_terminal(self, key: str) -> bool:
        return self._terminal[key]

    def self_collides(self, key: str) -> bool:
        hit = self._collides.get(key)
        if hit is None:
            hit = self._collides[key] = bool(self_collisions(build_normalized_robot(self.graph(key))))
        return hit

    def is_valid_design(self, key: str) -> bool:
        """Complete and free of self-collision: the designs that get evaluated."""
        return self.is_terminal(key) and not self.self_collides(key)

    def steps_to_complete(self, key: str, graph: Graph | None = None) -> float:
        """A lower bound on the rules still needed to complete the design (inf: never).

        Lets the search drop states that cannot be completed within its depth
        limit, instead of discovering that one 40-step rollout at a time.

        ``graph``: any graph of the key. The bound counts nodes, edges and labels, so
        every node order gives the same value, and a caller that holds a child graph
        spares the key's first derivation from being rebuilt when the bounded graph
        cache has dropped it: in a long batched run (B = 32, 4.6 million states) that
        rebuilding was a quarter of the design phase.
        """
        lb = self._lower_bound.get(key)
        if lb is None:
            lb = self._lower_bound[key] = self._bound(self.graph(key) if graph is None else graph)
        return lb

    def _bound(self, g: Graph) -> float:
        """max of: nonterminal nodes, nonterminal edges (each over the most one rule
        removes), and, where one rule removes at most one of each, nodes + edges
        less the edges that a node deletion (end_limb, end_tail, ...) takes along.
        tests/search checks on random derivations of every shipped grammar that
        no bound exceeds the steps actually needed."""
        nodes = [i for i, n in enumerate(g.nodes) if n.attrs.shape == LinkShape.NONE]
        open_edges = [e for e in g.edges if e.attrs.joint_type == JointType.NONE]
        lb = 0.0
        for count, per_rule in ((len(nodes), self._reduce_nodes), (len(open_edges), self._reduce_edges)):
            if count:
                lb = max(lb, math.inf if per_rule <= 0 else math.ceil(count / per_rule))
        if self._reduce_nodes == 1 and self._reduce_edges == 1 and self._credits:
            incident = [0] * len(g.nodes)
            for e in open_edges:
                incident[e.tail] += 1
                incident[e.head] += 1
            any_label = self._credits.get("", 0)
            credit = 0
            for i in nodes:
                k = max(self._credits.get(g.nodes[i].attrs.label, 0), any_label)
                credit += min(incident[i], k)
            lb = max(lb, len(nodes) + len(open_edges) - credit)
        return lb

    def __len__(self) -> int:
        return len(self._derivation)
