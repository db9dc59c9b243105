"""The per-graph and per-rule memos of rewriting are exact.

``first_applicable_match`` is memoised on the graph per matching plan, and one
plan serves every rule of one LHS signature; ``apply_rule`` reuses updated
common nodes and unmoved edges. Here the memoised results are compared with
the same computations on an identical graph that has no memo yet, on random
derivations of the built-in grammar.
"""

from __future__ import annotations

import random

from moghs.grammar import (Graph, design_key, find_matches, first_applicable_match,
                           initial_graph, is_applicable, load_grammar)
from moghs.grammar.rewrite import lhs_signature


def fresh(g: Graph) -> Graph:
    """The same nodes and edges in a new graph object: no index, key or match memo."""
    return Graph(g.nodes, g.edges, g.name)


def snapshot(g: Graph):
    return ([(n.name, n.attrs.as_tuple()) for n in g.nodes],
            [(e.tail, e.head, e.attrs.as_tuple()) for e in g.edges])


def derivation_states(grammar, count=25, depth=30, seed=0):
    rng = random.Random(seed)
    for _ in range(count):
        g = initial_graph()
        for _ in range(rng.randint(1, depth)):
            app = grammar.applicable(g)
            if not app:
                break
            g = grammar.try_apply(g, rng.choice(app))
            yield g


def test_memoised_first_match_is_the_first_applicable_match():
    grammar = load_grammar()
    for g in derivation_states(grammar):
        grammar.applicable(g)  # fills the memo
        for rule in grammar.rules:
            plain = fresh(g)
            expected = next((m for m in find_matches(rule, plain) if is_applicable(rule, plain, m)),
                            None)
            assert first_applicable_match(rule, g) == expected


def test_rules_of_one_signature_share_their_matches():
    grammar = load_grammar()
    groups: dict[tuple, list] = {}
    for rule in grammar.rules:
        groups.setdefault(lhs_signature(rule), []).append(rule)
    assert any(len(rules) > 1 for rules in groups.values())  # the joint rules
    for g in derivation_states(grammar, seed=1):
        for rules in groups.values():
            matches = {first_applicable_match(r, fresh(g)) for r in rules}
            assert len(matches) == 1


def test_rewriting_with_warm_memos_equals_rewriting_a_fresh_graph():
    grammar = load_grammar()
    for g in derivation_states(grammar, seed=2):
        for i in grammar.applicable(g):
            warm = grammar.try_apply(g, i)
            again = grammar.try_apply(g, i)  # memo hits, shared nodes
            cold = grammar.try_apply(fresh(g), i)
            assert snapshot(warm) == snapshot(again) == snapshot(cold)
            assert design_key(warm) == design_key(again) == design_key(fresh(cold))
