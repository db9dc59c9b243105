"""Property tests (hypothesis): random derivations over the five reference grammars.

* choosing any rule from ``applicable`` always rewrites (``try_apply`` never
  returns None) and never raises;
* arbitrary rule indices raise only the documented errors (GrammarError
  subclasses) and ``try_apply``/``derive`` agree with ``applicable``;
* for apr30, apr30_asym and apr30_wheel a design where no rule applies is
  complete (apr24/jan21 have dead ends, spec §7.2);
* rewriting never changes its input graph, and ``derive`` reproduces the
  step-by-step result.

Sized to run in well under 30 s on two cores.
"""

from __future__ import annotations

import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from moghs.grammar import (GrammarError, Graph, RuleNotApplicableError, UnknownRuleError,
                           design_key, initial_graph, load_grammar)

from conftest import REFERENCE_GRAMMARS, reference_grammar_path

NAMES = sorted(REFERENCE_GRAMMARS)
NO_DEAD_ENDS = {"apr30", "apr30_asym", "apr30_wheel"}
DEPTH = 40
# About 11 s for the whole file on one core (measured on a 2-core CI-class machine).
SETTINGS = settings(max_examples=100, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def grammar(name):
    return load_grammar(reference_grammar_path(name))


def snapshot(g: Graph):
    return ([(n.name, n.attrs.as_tuple()) for n in g.nodes],
            [(e.tail, e.head, e.attrs.as_tuple()) for e in g.edges])


def check_well_formed(g: Graph) -> None:
    n = len(g.nodes)
    assert all(0 <= e.tail < n and 0 <= e.head < n for e in g.edges)
    assert g.name == ""


@pytest.mark.parametrize("name", NAMES)
@SETTINGS
@given(choices=st.lists(st.integers(min_value=0, max_value=2**16), min_size=DEPTH, max_size=DEPTH))
def test_random_derivation_from_applicable(name, choices):
    G = grammar(name)
    g, seq = initial_graph(), []
    app = G.applicable(g)
    for c in choices:
        if not app:
            break
        assert app == sorted(set(app)) and all(0 <= i < len(G.rules) for i in app)
        assert sorted(G.count_matches(g)) == app
        i = app[c % len(app)]
        before = snapshot(g)
        out = G.try_apply(g, i)
        assert out is not None, f"rule {i} listed as applicable but did not apply after {seq}"
        assert snapshot(g) == before, "rewriting changed its input"
        check_well_formed(out)
        seq.append(i)
        g = out
        app = G.applicable(g)

    if not app and name in NO_DEAD_ENDS:
        assert g.is_terminal, f"{name}: no rule applies but the design is incomplete: {seq}"
    if g.is_terminal:
        assert app == [], f"{name}: complete design with applicable rules {app}: {seq}"
    assert design_key(G.derive(seq)) == design_key(g)


@pytest.mark.parametrize("name", NAMES)
@SETTINGS
@given(data=st.data())
def test_arbitrary_actions_raise_only_documented_errors(name, data):
    G = grammar(name)
    n_rules = len(G.rules)
    n_steps = data.draw(st.integers(min_value=0, max_value=DEPTH))
    g = initial_graph()
    actions = []
    for _ in range(n_steps):
        app = G.applicable(g)
        # Mostly an applicable rule (to get deep), sometimes any index at all.
        if app and data.draw(st.booleans()):
            a = data.draw(st.sampled_from(app))
        else:
            a = data.draw(st.integers(min_value=-2, max_value=n_rules + 2))
        actions.append(a)
        try:
            out = G.try_apply(g, a)
        except UnknownRuleError:
            assert not 0 <= a < n_rules
            continue
        assert 0 <= a < n_rules
        if out is None:
            assert a not in G.applicable(g)
        else:
            assert a in G.applicable(g)
            g = out

    # derive() on the raw sequence: succeeds, or names the first failing step.
    try:
        result = G.derive(actions)
    except RuleNotApplicableError as err:
        assert actions[err.step] == err.rule_index
        prefix = G.derive(actions[:err.step])
        assert err.applicable == G.applicable(prefix)
        assert err.rule_index not in err.applicable
        assert isinstance(err, GrammarError)
    except UnknownRuleError as err:
        assert isinstance(err, GrammarError)
        assert any(not 0 <= a < n_rules for a in actions)
    else:
        assert len(G.derivation(actions)) == len(actions) + 1
        assert design_key(G.derivation(actions)[-1]) == design_key(result)


# -- terminal designs -> MuJoCo --------------------------------------------------------

def random_terminal_designs(grammar_obj, seed: int, count: int, depth: int = DEPTH):
    """Complete designs from uniform random derivations (for tests of later layers)."""
    rng = random.Random(seed)
    found, attempts = [], 0
    while len(found) < count and attempts < 50 * count:
        attempts += 1
        g, seq = initial_graph(), []
        for _ in range(depth):
            app = grammar_obj.applicable(g)
            if not app:
                break
            seq.append(rng.choice(app))
            g = grammar_obj.try_apply(g, seq[-1])
        if g.is_terminal:
            found.append((seq, g))
    return found


def test_random_terminal_designs_helper():
    designs = random_terminal_designs(grammar("apr30"), seed=0, count=5)
    assert len(designs) == 5 and all(g.is_terminal for _, g in designs)


@pytest.mark.parametrize("name", NAMES)
def test_terminal_designs_build_mujoco_models(name):
    """Every terminal design of random derivations builds a robot whose MuJoCo model compiles."""
    from moghs.robot import build_normalized_robot, compile_robot
    designs = random_terminal_designs(grammar(name), seed=3, count=15)
    assert len(designs) >= 10
    for seq, g in designs:
        robot = build_normalized_robot(g)
        model, names = compile_robot(robot)
        assert model.nbody == len(robot.links) + 1, seq
        assert model.njnt == 1 + robot.dof, seq
