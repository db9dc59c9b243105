"""Rule-sequence parsing and the design-size limits (max_rules, max_nodes).

A 10,000-rule sequence once ran for minutes into 24 GB; the limits must stop such input
before the work, and the parser must take only plain digits as rule indices.
"""

from __future__ import annotations

import inspect

import pytest

from moghs.grammar import (MAX_NODES, MAX_RULES, DesignTooLargeError, Grammar, GrammarError,
                           load_grammar, parse_rule_sequence)


@pytest.fixture(scope="module")
def terrestrial():
    return load_grammar()


# --------------------------------------------------------------------------- parsing


@pytest.mark.parametrize("text, token, position", [
    ("0 1_0", "1_0", 1),        # int() reads this as 10
    ("0, 7, +3", "+3", 2),      # and this as 3
    ("0 \u0663", "\u0663", 1),  # and a non-ASCII digit as 3
    ("0 -1", "-1", 1),
    ("[0, 1.5]", "1.5", 1),
    ("x", "x", 0),
])
def test_tokens_that_are_not_plain_digits_are_refused_by_position(text, token, position):
    with pytest.raises(GrammarError) as exc:
        parse_rule_sequence(text)
    assert f"{token!r} at position {position} is not a rule index" in str(exc.value)


def test_plain_digits_commas_spaces_and_brackets_parse():
    assert parse_rule_sequence("[0, 7,1  6]\t3") == [0, 7, 1, 6, 3]
    assert parse_rule_sequence("007") == [7]
    assert parse_rule_sequence("") == []


def test_an_index_too_long_to_be_a_rule_is_refused_by_position():
    with pytest.raises(GrammarError, match=r"'99999999999999999999' at position 1 is too large"):
        parse_rule_sequence("0 99999999999999999999")
    with pytest.raises(GrammarError, match=r"at position 0 is too large"):
        parse_rule_sequence("9" * 5000)  # int() itself refuses over 4300 digits


def test_parsing_stops_at_the_rule_limit():
    # token max_rules + 1 fails with the limit, before the garbage after it is even looked at
    text = "0 " * (MAX_RULES + 1) + "garbage"
    with pytest.raises(DesignTooLargeError) as exc:
        parse_rule_sequence(text)
    msg = str(exc.value)
    assert f"max_rules={MAX_RULES}" in msg and "--max-rules" in msg and "\n" not in msg
    assert exc.value.limit == "max_rules"


def test_exactly_max_rules_parse_and_the_limit_can_be_raised():
    assert len(parse_rule_sequence("1 " * MAX_RULES)) == MAX_RULES
    assert len(parse_rule_sequence("1 " * 1500, max_rules=1500)) == 1500
    with pytest.raises(DesignTooLargeError, match="max_rules=3"):
        parse_rule_sequence("0 1 1 1", max_rules=3)


@pytest.mark.parametrize("bad", [0, -1, True, 2.5, "10"])
def test_the_limits_themselves_are_checked(terrestrial, bad):
    with pytest.raises(GrammarError, match="max_rules must be a whole number of at least 1"):
        parse_rule_sequence("0", max_rules=bad)
    with pytest.raises(GrammarError, match="max_nodes must be a whole number of at least 1"):
        terrestrial.derive([0], max_nodes=bad)


# --------------------------------------------------------------------------- derivation


def test_derive_stops_reading_rules_at_the_limit(terrestrial):
    consumed = []

    def rules():  # endless: only a limit that is checked step by step ends this
        consumed.append(0)
        yield 0
        while True:
            consumed.append(1)
            yield 1

    with pytest.raises(DesignTooLargeError, match="more than 50 rules"):
        terrestrial.derive(rules(), max_rules=50)
    assert len(consumed) == 51
    for method in (Grammar.derive, Grammar.derivation, Grammar.iter_derivation):
        params = inspect.signature(method).parameters
        assert (params["max_rules"].default, params["max_nodes"].default) == (MAX_RULES, MAX_NODES)


def test_derive_stops_at_the_node_limit_naming_the_step(terrestrial):
    assert len(terrestrial.derive([0, 1], max_nodes=4).nodes) == 4
    with pytest.raises(DesignTooLargeError) as exc:
        terrestrial.derive([0, 1, 1, 1], max_nodes=4)
    msg = str(exc.value)
    assert "rule 1 at position 2" in msg and "5 nodes" in msg
    assert "max_nodes=4" in msg and "--max-nodes" in msg and "\n" not in msg
    assert exc.value.limit == "max_nodes"


def test_derivation_and_iter_derivation_share_the_limits(terrestrial):
    with pytest.raises(DesignTooLargeError, match="max_rules=2"):
        terrestrial.derivation([0, 1, 1], max_rules=2)
    with pytest.raises(DesignTooLargeError, match="max_nodes=3"):
        list(terrestrial.iter_derivation([0, 1], max_nodes=3))
    graphs = terrestrial.derivation([0, 1, 1])
    assert [len(g.nodes) for g in graphs] == [1, 3, 4, 5]
    assert [len(g.nodes) for g in terrestrial.iter_derivation([0, 1, 1])] == [3, 4, 5]


def test_default_limits_hold_the_largest_terrestrial_designs(terrestrial):
    # the fastest-growing terrestrial sequence (a body, then legs on it, again and again),
    # grown to MAX_RULES rules, stays under MAX_NODES nodes and edges (growth is linear)
    pairs = 20
    g = terrestrial.derive([0] + [1, 2] * pairs)
    per_pair = max(len(g.nodes), len(g.edges)) / pairs
    assert per_pair * MAX_RULES / 2 + 3 <= MAX_NODES
