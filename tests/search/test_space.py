"""The design space as the search sees it (src/moghs/search/space.py).

* ``steps_to_complete`` is an admissible bound (never above the rules actually still
  needed) on random complete derivations of the five reference grammars and the
  built-in one;
* the per-key memo of ``applicable`` agrees with the grammar;
* ``children(graph)`` is exactly "apply each applicable rule to this very graph";
* the key/node-order subtlety: two graphs with one key can have different children
  under the same rule, and each gets its own.
"""

from __future__ import annotations

import random

import pytest

from moghs.grammar import design_key, initial_graph, load_grammar
from moghs.search.space import DesignSpace

from conftest import REFERENCE_GRAMMARS, reference_grammar_path

GRAMMARS = ["terrestrial"] + sorted(REFERENCE_GRAMMARS)


def grammar_named(name):
    if name == "terrestrial":
        return load_grammar("terrestrial")
    return load_grammar(reference_grammar_path(name))


def signature(g):
    """The graph exactly, node and edge order included."""
    return (tuple((n.name, n.attrs.as_tuple()) for n in g.nodes),
            tuple((e.tail, e.head, e.attrs.as_tuple()) for e in g.edges))


def random_derivation(grammar, space, rng, max_len=70, finish_after=None):
    """(states, rules) of one random derivation: states[i] = (key, graph) after i rules.

    With ``finish_after`` = L the first L choices are uniform and the rest minimise the
    child's bound (random ties), which gives short, nearly tight completions, where an
    inadmissible bound would show.
    """
    g, rules = initial_graph(), []
    states = [(design_key(g), g)]
    for step in range(max_len):
        options = grammar.applicable(g)
        if not options:
            break
        if finish_after is None or step < finish_after:
            rule = rng.choice(options)
            child = grammar.try_apply(g, rule)
        else:
            best = None
            for a in options:
                c = grammar.try_apply(g, a)
                k = design_key(c)
                space.remember(k, c, tuple(rules) + (a,))
                cand = (space.steps_to_complete(k), rng.random(), a, c)
                if best is None or cand[:2] < best[:2]:
                    best = cand
            _, _, rule, child = best
        rules.append(rule)
        g = child
        key = design_key(g)
        space.remember(key, g, tuple(rules))
        states.append((key, g))
    return states, rules


@pytest.mark.parametrize("name", GRAMMARS)
def test_steps_to_complete_is_admissible(name):
    grammar = grammar_named(name)
    space = DesignSpace(grammar)
    rng = random.Random(hash(name) % 1000)
    complete = checked = tight = 0
    for trial in range(160):
        finish = None if trial % 2 == 0 else rng.randrange(0, 25)
        states, rules = random_derivation(grammar, space, rng, finish_after=finish)
        if not states[-1][1].is_terminal:
            continue  # dead end or too long: no actual completion to compare with
        complete += 1
        for i, (key, g) in enumerate(states):
            bound = space.steps_to_complete(key)
            remaining = len(rules) - i
            assert bound <= remaining, (
                f"{name}: after rules {rules[:i]} the bound is {bound} but {rules[i:]} "
                f"completes the design in {remaining}")
            checked += 1
            tight += bound == remaining
        assert space.steps_to_complete(states[-1][0]) == 0
    assert complete >= 10, f"{name}: only {complete} complete random derivations"
    assert tight > 0  # the bound is not trivially 0


def test_steps_to_complete_positive_for_unfinished_states(terrestrial):
    space = DesignSpace(terrestrial)
    rng = random.Random(3)
    for _ in range(40):
        states, _ = random_derivation(terrestrial, space, rng, max_len=30)
        for key, g in states:
            if not g.is_terminal:
                assert space.steps_to_complete(key) >= 1
    assert space.steps_to_complete(space.initial) >= 1


@pytest.mark.parametrize("name", GRAMMARS)
def test_applicable_per_key_equals_grammar(name):
    grammar = grammar_named(name)
    space = DesignSpace(grammar)
    rng = random.Random(11)
    by_key = {}
    for _ in range(60):
        states, _ = random_derivation(grammar, space, rng, max_len=30)
        for key, g in states:
            expected = tuple(grammar.applicable(g))
            assert space.applicable(key, g) == expected
            # memoised per key: every graph with this key has the same applicable rules
            by_key.setdefault(key, expected)
            assert by_key[key] == expected
            assert space.is_terminal(key) == g.is_terminal == (not g.has_nonterminals())


@pytest.mark.parametrize("name", ["terrestrial", "apr30_wheel"])
def test_children_equal_applying_each_rule_to_that_graph(name):
    grammar = grammar_named(name)
    space = DesignSpace(grammar)
    rng = random.Random(5)
    for _ in range(8):
        states, rules = random_derivation(grammar, space, rng, max_len=20)
        for i, (key, g) in enumerate(states):
            kids = space.children(g, tuple(rules[:i]), key)
            assert list(kids) == sorted(kids) == grammar.applicable(g)
            for rule, (ckey, cg) in kids.items():
                expected = grammar.try_apply(g, rule)
                assert signature(cg) == signature(expected)
                assert ckey == design_key(expected)
                # the child is known by the rule sequence that reached it
                assert design_key(grammar.derive(space.derivation(ckey))) == ckey


def find_key_collision_with_different_children(grammar, rng, tries=3000):
    """Two graphs with one design key (node orders differ) and a rule under which
    their children differ, by random search."""
    seen: dict[str, dict] = {}
    for _ in range(tries):
        g, rules = initial_graph(), []
        for _ in range(20):
            options = grammar.applicable(g)
            if not options:
                break
            rule = rng.choice(options)
            g = grammar.try_apply(g, rule)
            rules.append(rule)
            key = design_key(g)
            variants = seen.setdefault(key, {})
            sig = signature(g)
            if sig in variants:
                continue
            for other_g, other_rules in variants.values():
                for a in grammar.applicable(g):
                    k1 = design_key(grammar.try_apply(g, a))
                    k2 = design_key(grammar.try_apply(other_g, a))
                    if k1 != k2:
                        return key, (g, tuple(rules)), (other_g, other_rules), a
            variants[sig] = (g, tuple(rules))
    return None


def test_same_key_different_children_each_graph_gets_its_own(terrestrial):
    found = find_key_collision_with_different_children(terrestrial, random.Random(0))
    assert found is not None, "no key with order-dependent children found"
    key, (g1, r1), (g2, r2), rule = found
    assert design_key(g1) == design_key(g2) == key
    assert signature(g1) != signature(g2)
    assert terrestrial.applicable(g1) == terrestrial.applicable(g2)

    space = DesignSpace(terrestrial)
    # the memo is warm for the key with the first graph before the second is asked
    kids1 = space.children(g1, r1, key)
    kids2 = space.children(g2, r2, key)
    again1 = space.children(g1, r1, key)
    for g, kids in ((g1, kids1), (g2, kids2), (g1, again1)):
        for a, (ckey, cg) in kids.items():
            expected = terrestrial.try_apply(g, a)
            assert ckey == design_key(expected)
            assert signature(cg) == signature(expected)
    assert kids1[rule][0] != kids2[rule][0]
    # and the rest of the derivation follows the graph that was actually held
    assert design_key(terrestrial.derive(list(r1) + [rule])) == kids1[rule][0]
    assert design_key(terrestrial.derive(list(r2) + [rule])) == kids2[rule][0]


def test_bound_is_the_same_for_every_node_order_of_a_key(terrestrial):
    """Rollouts pass the child graph they hold to steps_to_complete, which caches the bound
    per key: that is sound only if no node order of the key gives another value."""
    found = find_key_collision_with_different_children(terrestrial, random.Random(0))
    assert found is not None
    key, (g1, _), (g2, _), _ = found
    assert signature(g1) != signature(g2)
    assert DesignSpace(terrestrial)._bound(g1) == DesignSpace(terrestrial)._bound(g2)


def test_a_held_graph_spares_rebuilding_an_evicted_one(terrestrial, monkeypatch):
    space = DesignSpace(terrestrial, graph_cache=2)
    rng = random.Random(4)
    states, rules = random_derivation(terrestrial, space, rng, max_len=12)
    expected = [DesignSpace(terrestrial)._bound(g) for _, g in states]
    rebuilt = []
    derive = terrestrial.derive
    monkeypatch.setattr(terrestrial, "derive", lambda r: rebuilt.append(r) or derive(r))
    space._lower_bound.clear()
    assert [space.steps_to_complete(k, g) for k, g in states] == expected
    assert rebuilt == []  # every graph but the last two had left the cache
    space._lower_bound.clear()
    assert [space.steps_to_complete(k) for k, _ in states] == expected
    assert len(rebuilt) >= len(states) - 3  # without a graph, evicted ones are rebuilt


def test_different_rule_orders_share_a_key(terrestrial):
    """The DAG premise: the same graph reached by two rule orders gets one key."""
    k1 = design_key(terrestrial.derive([0, 11, 1]))
    k2 = design_key(terrestrial.derive([0, 1, 11]))
    assert k1 == k2


def test_graph_rebuilt_from_derivation(terrestrial):
    """A representative evicted from the bounded cache is rebuilt from its rule sequence."""
    space = DesignSpace(terrestrial, graph_cache=2)
    rng = random.Random(2)
    states, rules = random_derivation(terrestrial, space, rng, max_len=12)
    space.register(states[-1][0], rules)
    for i, (key, g) in enumerate(states):
        rebuilt = space.graph(key)
        assert design_key(rebuilt) == key
    with pytest.raises(KeyError):
        space.graph("no-such-key")


def test_valid_design_means_complete_and_collision_free(terrestrial):
    from moghs.robot.links import build_normalized_robot
    from moghs.robot.presim import self_collisions
    space = DesignSpace(terrestrial)
    rng = random.Random(9)
    seen = 0
    for _ in range(30):
        states, _ = random_derivation(terrestrial, space, rng, max_len=30)
        key, g = states[-1]
        if not g.is_terminal:
            assert not space.is_valid_design(key)
            continue
        seen += 1
        collides = bool(self_collisions(build_normalized_robot(g)))
        assert space.self_collides(key) == collides
        assert space.is_valid_design(key) == (not collides)
    assert seen > 0
