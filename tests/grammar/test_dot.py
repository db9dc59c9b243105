"""The .dot grammar reader: reference files, the built-in grammar, errors, syntax details.

Error positions are checked against the position of a marker in the test text
(1-based line and column, as GrammarError reports them).
"""

from __future__ import annotations

import math
import warnings

import pytest

from moghs.grammar import (EdgeAttrs, GrammarError, GrammarWarning, JointControlMode, JointType,
                           LinkShape, NodeAttrs, load_grammar, parse_grammar)

from conftest import REFERENCE_GRAMMARS


# -- helpers ---------------------------------------------------------------------

def position(text: str, needle: str, occurrence: int = 1) -> tuple[int, int]:
    """1-based (line, column) of the start of the occurrence-th ``needle`` in text."""
    start = -1
    for _ in range(occurrence):
        start = text.index(needle, start + 1)
    line = text.count("\n", 0, start) + 1
    column = start - (text.rfind("\n", 0, start) + 1) + 1
    return line, column


def parse(text: str, source: str = "test.dot"):
    with warnings.catch_warnings():
        warnings.simplefilter("error", GrammarWarning)
        return parse_grammar(text, source)


def parse_error(text: str, source: str = "test.dot") -> GrammarError:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GrammarWarning)
        with pytest.raises(GrammarError) as info:
            parse_grammar(text, source)
    err = info.value
    assert err.source == source
    if err.line is not None:
        assert str(err).startswith(f"{source}:{err.line}:{err.column}: ")
    else:
        assert str(err).startswith(f"{source}: ")
    return err


def graph_signature(g):
    return ([(n.name, n.attrs.as_tuple()) for n in g.nodes],
            [(e.tail, e.head, e.attrs.as_tuple()) for e in g.edges])


def rule_signature(rule):
    return (rule.name, graph_signature(rule.lhs), graph_signature(rule.rhs),
            tuple(rule.common_nodes), tuple(rule.common_edges))


def one_rule(body: str, name: str = "r") -> str:
    return f"digraph {name} {{\n{body}\n}}\n"


SIMPLE_L = '  subgraph L { a [require_label="x"] }\n'


# -- reference files and the built-in grammar ----------------------------------

@pytest.mark.parametrize("name,count", sorted(REFERENCE_GRAMMARS.items()))
def test_reference_grammars_load(name, count, reference_grammar_path):
    path = reference_grammar_path(name)
    with warnings.catch_warnings():
        warnings.simplefilter("error", GrammarWarning)  # every key they use is known
        grammar = load_grammar(path)
    assert len(grammar.rules) == count
    assert [r.index for r in grammar.rules] == list(range(count))
    names = [r.name for r in grammar.rules]
    assert names[0] == "make_robot" and names[1] == "append_body"
    if name == "apr30_wheel":
        assert names[20] == "end_limb_with_wheel"
    if name == "jan21":
        assert names[6:10] == ["make_tail_limb", "make_head_limb", "end_tail", "end_head"]
        assert names[21] == "make_backwards_lift_limb_joint"


def test_builtin_default_is_terrestrial():
    g = load_grammar()
    assert g is load_grammar("terrestrial")
    assert len(g.rules) == 20


def test_builtin_equivalent_to_apr30(terrestrial, reference_grammar_path):
    apr30 = load_grammar(reference_grammar_path("apr30"))
    assert len(terrestrial.rules) == len(apr30.rules) == 20
    for ours, ref in zip(terrestrial.rules, apr30.rules):
        assert ours.index == ref.index
        assert rule_signature(ours) == rule_signature(ref), f"rule {ref.index} {ref.name}"
    assert terrestrial.label_vocabulary == apr30.label_vocabulary == (
        "", "body", "head", "limb", "limb_link", "robot", "tail")


def test_apr30_rule_details(terrestrial):
    """A few values of spec §7.1, converted (degrees -> quaternion, enums)."""
    r2 = terrestrial.rules[2]
    body = r2.rhs.nodes[0]
    assert (body.name, body.attrs.shape, body.attrs.length, body.attrs.radius,
            body.attrs.density, body.attrs.label) == ("body", LinkShape.CAPSULE, 0.15, 0.045, 3.0, "")
    mounts = r2.rhs.edges[:2]
    assert [e.attrs.mirror for e in mounts] == [False, True]
    for e in mounts:
        assert e.attrs.joint_type == JointType.FIXED and e.attrs.joint_pos == 0.5
        assert e.attrs.joint_rot == pytest.approx((math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0))
    q = terrestrial.rules[14].rhs.edges[0].attrs.joint_rot
    assert q == pytest.approx((0.70711, 0.0, -0.70711, 0.0), abs=1e-5)
    q = terrestrial.rules[17].rhs.edges[0].attrs.joint_rot
    assert q == pytest.approx((0.5, 0.0, 0.0, 0.86603), abs=1e-5)
    e10 = terrestrial.rules[10].rhs.edges[0].attrs
    assert (e10.joint_type, e10.joint_pos, e10.label) == (JointType.FIXED, 1.0, "")
    assert terrestrial.rules[12].rhs.edges[0].attrs.color == (0.0, 0.5, 0.0)
    # LHS node orders of §7.1.
    lhs_names = {1: ["tail", "parent"], 4: ["limb", "parent"], 5: ["limb", "parent"],
                 6: ["tail", "parent"], 7: ["head", "child"], 13: ["parent", "child"]}
    for i, names in lhs_names.items():
        assert [n.name for n in terrestrial.rules[i].lhs.nodes] == names
    assert [n.name for n in terrestrial.rules[1].rhs.nodes] == ["tail", "parent", "body"]
    assert terrestrial.rules[1].common_nodes == ((0, 0), (1, 1))  # tail, parent
    assert terrestrial.rules[1].common_edges == ((0, 0),)


def test_wheel_control_mode(reference_grammar_path):
    wheel = load_grammar(reference_grammar_path("apr30_wheel"))
    e = wheel.rules[20].rhs.edges[0].attrs
    assert e.control_mode == JointControlMode.VELOCITY and e.joint_axis == (1.0, 0.0, 0.0)


def test_two_edge_ids_reverse_lhs_order(reference_grammar_path):
    """spec §2.4 step 4: with two ids the common-edge list is reverse LHS-edge order."""
    apr24 = load_grammar(reference_grammar_path("apr24"))
    rule = apr24.rules[2]
    assert [e.attrs.id for e in rule.lhs.edges] == ["parent_edges", "child_edges"]
    assert [(rule.lhs.edges[l].attrs.id, rule.rhs.edges[r].attrs.id)
            for l, r in rule.common_edges] == [("child_edges", "child_edges"),
                                               ("parent_edges", "parent_edges")]


def test_load_missing_file_is_grammar_error(tmp_path):
    with pytest.raises(GrammarError, match="cannot read grammar file"):
        load_grammar(tmp_path / "nope.dot")
    with pytest.raises(GrammarError):
        load_grammar("no_such_builtin")


# -- errors with positions -------------------------------------------------------

def test_syntax_error_position():
    text = one_rule(SIMPLE_L + "  subgraph R { a -> -> b }")
    err = parse_error(text)
    assert (err.line, err.column) == position(text, "->", 2)


def test_syntax_error_in_later_rule_is_not_silent():
    good = one_rule(SIMPLE_L + "  subgraph R { a }", "first")
    bad = one_rule(SIMPLE_L + "  subgraph R { a [label=] }", "second")
    text = good + bad
    err = parse_error(text)
    line, col = position(text, "label=] }")
    assert (err.line, err.column) == (line, col + len("label="))


def test_missing_closing_brace():
    text = "digraph r {\n" + SIMPLE_L + "  subgraph R { a }\n"
    err = parse_error(text)
    assert err.line == 4 and err.column == 1


def test_unterminated_string():
    text = one_rule('  subgraph L { a [require_label="x] }\n  subgraph R { a }')
    err = parse_error(text)
    assert "unterminated string" in err.message
    assert (err.line, err.column) == position(text, '"x]')


def test_unterminated_block_comment():
    text = one_rule(SIMPLE_L + "  subgraph R { a } /* never closed")
    err = parse_error(text)
    assert (err.line, err.column) == position(text, "/*")


@pytest.mark.parametrize("attrs,value", [
    ("shape=sphere", "sphere"),
    ('shape="box"', '"box"'),
])
def test_unknown_shape(attrs, value):
    text = one_rule(SIMPLE_L + f"  subgraph R {{ a [{attrs}] }}")
    err = parse_error(text)
    assert "shape" in err.message and "capsule" in err.message
    assert (err.line, err.column) == position(text, value)


def test_unknown_joint_type():
    text = one_rule(SIMPLE_L + "  subgraph R { a -> b [offset=0.5, type=ball] }")
    err = parse_error(text)
    assert "type" in err.message and "hinge" in err.message
    assert (err.line, err.column) == position(text, "ball")


def test_unknown_control_mode():
    text = one_rule(SIMPLE_L + '  subgraph R { a -> b [type=hinge,\n     control_mode="torque"] }')
    err = parse_error(text)
    assert "control_mode" in err.message and "velocity" in err.message
    assert (err.line, err.column) == position(text, '"torque"')


@pytest.mark.parametrize("attrs,value", [
    ('length="0.1x"', '"0.1x"'),
    ("length=abc", "abc"),
    ('radius=""', '""'),
    ('density="1 2"', '"1 2"'),
    ('color="1 0"', '"1 0"'),
    ('color="1 0 0 0"', '"1 0 0 0"'),
    ('length="nan"', '"nan"'),
    ('length="1e999"', '"1e999"'),
])
def test_malformed_node_numbers(attrs, value):
    text = one_rule(SIMPLE_L + f"  subgraph R {{ a [label=ok]\n    a [{attrs}] }}")
    err = parse_error(text)
    assert (err.line, err.column) == position(text, value)
    assert attrs.split("=")[0] in err.message


@pytest.mark.parametrize("attrs,value", [
    ('axis_angle="0 1 0"', '"0 1 0"'),
    ('axis_angle="0 1 0 9O"', '"0 1 0 9O"'),
    ('joint_axis="1,0,0"', '"1,0,0"'),
    ('offset="0.5.1"', '"0.5.1"'),
    ('limits="-30"', '"-30"'),
    ("mirror=maybe", "maybe"),
])
def test_malformed_edge_values(attrs, value):
    text = one_rule(SIMPLE_L + f"  subgraph R {{\n    a -> b [type=hinge, {attrs}]\n  }}")
    err = parse_error(text)
    assert (err.line, err.column) == position(text, value)
    assert attrs.split("=")[0] in err.message


def test_unquoted_malformed_number_is_an_error_at_the_value():
    """``length=0.1x``: DOT lexes ``0.1`` and ``x``; it must still be an error on that
    line, located at the value or right after it (not silently length=0.1)."""
    text = one_rule(SIMPLE_L + "  subgraph R { a [length=0.1x] }")
    err = parse_error(text)
    line, col = position(text, "0.1x")
    assert err.line == line
    assert col <= err.column <= col + len("0.1x")


def test_unquoted_malformed_number_message_names_the_value():
    text = one_rule(SIMPLE_L + "  subgraph R { a [length=0.1x] }")
    err = parse_error(text)
    assert (err.line, err.column) == position(text, "0.1x")
    assert "0.1x" in err.message


@pytest.mark.parametrize("missing", ["L", "R"])
def test_missing_side(missing):
    other = "R" if missing == "L" else "L"
    text = "\n\n  digraph broken {\n" + f'  subgraph {other} {{ a [require_label="x"] }}\n' + "}\n"
    err = parse_error(text)
    assert f"'{missing}'" in err.message and "broken" in err.message
    assert (err.line, err.column) == position(text, "digraph")


def test_side_names_are_case_sensitive():
    text = one_rule('  subgraph l { a [require_label="x"] }\n  subgraph R { a }')
    assert "missing subgraph 'L'" in parse_error(text).message


def test_node_in_neither_side():
    text = one_rule(SIMPLE_L + "  subgraph R { a }\n  stray [label=s]")
    err = parse_error(text)
    assert "stray" in err.message and "neither" in err.message
    assert (err.line, err.column) == position(text, "stray")


def test_node_created_by_root_edge_is_in_neither_side():
    text = one_rule(SIMPLE_L + "  subgraph R { a }\n  a -> orphan")
    err = parse_error(text)
    assert "orphan" in err.message
    assert (err.line, err.column) == position(text, "orphan")


def test_edge_in_both_sides():
    text = one_rule('  subgraph L { a [require_label="x"]\n    subgraph R { a -> b } }')
    err = parse_error(text)
    assert "both" in err.message and "a -> b" in err.message
    assert (err.line, err.column) == position(text, "a -> b")


def test_edge_id_twice_on_one_side():
    text = one_rule(SIMPLE_L.replace("}", "a -> b [id=e]; a -> c [id=e] }")
                    + "  subgraph R { a; b; c }")
    err = parse_error(text)
    assert "'e'" in err.message and "twice" in err.message
    assert (err.line, err.column) == position(text, "a -> c")


def test_lhs_without_nodes():
    text = one_rule("  subgraph L { }\n  subgraph R { a }")
    assert "no nodes" in parse_error(text).message


def test_empty_file_has_no_rules():
    err = parse_error("// nothing here\n")
    assert "no rules" in err.message


def test_unknown_attribute_warns_with_key_and_rule():
    text = one_rule(SIMPLE_L + '  subgraph R { a [colour="1 0 0"]; a -> b [strength=3] }',
                    "my_rule")
    with pytest.warns(GrammarWarning) as record:
        g = parse_grammar(text, "w.dot")
    messages = [str(w.message) for w in record]
    assert any("colour" in m and "my_rule" in m for m in messages), messages
    assert any("strength" in m and "my_rule" in m for m in messages), messages
    line, col = position(text, '"1 0 0"')
    assert any(m.startswith(f"w.dot:{line}:{col}:") for m in messages), messages
    # Ignored: the attributes keep their defaults.
    assert g.rules[0].rhs.nodes[0].attrs.color == NodeAttrs().color


# -- syntax details --------------------------------------------------------------

PLAIN = """\
digraph first {
  subgraph L {
    a [require_label="x"];
    a -> b [require_label="j"];
  }
  subgraph R {
    a [label="y", length=0.2];
    a -> c [type=hinge, joint_axis="0 1 0"];
  }
}
"""

COMMENTED = """\
// a line comment before everything
# a hash comment
digraph /* inline */ first { // trailing
  subgraph L {
    /* multi
       line */ a [require_label="x"];  # hash after code
    a /* between */ -> b [require_label=/* in a list */"j"];
  }
  subgraph R {
    a [label="y", // inside an attribute list
       length=0.2];
    a -> c [type=hinge, joint_axis="0 1 0"]; /* end */
  }
}
# at the end
"""


def test_comments_of_all_kinds():
    plain = parse(PLAIN)
    commented = parse(COMMENTED)
    assert [rule_signature(r) for r in commented.rules] == [rule_signature(r) for r in plain.rules]


def test_comment_markers_inside_strings_are_text():
    text = one_rule('  subgraph L { a [require_label="x#1"] }\n'
                    '  subgraph R { a [label="//no /* comment */"] }')
    rule = parse(text).rules[0]
    assert rule.lhs.nodes[0].attrs.require_label == "x#1"
    assert rule.rhs.nodes[0].attrs.label == "//no /* comment */"


def test_lines_are_counted_through_comments():
    text = "/* one\ntwo\nthree */\n" + one_rule(SIMPLE_L + "  subgraph R { a [shape=ball] }")
    err = parse_error(text)
    assert (err.line, err.column) == position(text, "ball")


def test_undirected_operator_makes_directed_edges():
    text = one_rule('  subgraph L { a [require_label="x"]; a -- b [require_label="j"] }\n'
                    "  subgraph R { b -- a }")
    rule = parse(text).rules[0]
    assert [n.name for n in rule.lhs.nodes] == ["a", "b"]
    assert [(e.tail, e.head) for e in rule.lhs.edges] == [(0, 1)]
    # RHS node order: b was first mentioned after a in the digraph.
    assert [n.name for n in rule.rhs.nodes] == ["a", "b"]
    assert [(rule.rhs.nodes[e.tail].name, rule.rhs.nodes[e.head].name)
            for e in rule.rhs.edges] == [("b", "a")]


def named_edges(g):
    return [(g.nodes[e.tail].name, g.nodes[e.head].name) for e in g.edges]


def test_block_edge_arguments():
    text = one_rule('  subgraph L { c [require_label="x"] }\n'
                    "  subgraph R {\n"
                    "    {a b} -> c [type=fixed]\n"
                    "    c -> {d e}\n"
                    "    subgraph { f } -> d -> {g}\n"
                    "  }")
    rule = parse(text).rules[0]
    assert [n.name for n in rule.rhs.nodes] == ["c", "a", "b", "d", "e", "f", "g"]
    edges = named_edges(rule.rhs)
    assert edges == [("a", "c"), ("b", "c"), ("c", "d"), ("c", "e"), ("f", "d"), ("d", "g")]
    assert [e.attrs.joint_type for e in rule.rhs.edges[:2]] == [JointType.FIXED] * 2
    assert all(e.attrs.joint_type == JointType.NONE for e in rule.rhs.edges[2:])


def test_block_to_block_edges():
    text = one_rule('  subgraph L { a [require_label="x"] }\n  subgraph R { {a b} -> {c d} }')
    rule = parse(text).rules[0]
    assert sorted(named_edges(rule.rhs)) == [("a", "c"), ("a", "d"), ("b", "c"), ("b", "d")]


def test_edge_chain():
    text = one_rule('  subgraph L { a [require_label="x"] }\n  subgraph R { a -> b -> c [label=j] }')
    rule = parse(text).rules[0]
    assert named_edges(rule.rhs) == [("a", "b"), ("b", "c")]
    assert [e.attrs.label for e in rule.rhs.edges] == ["j", "j"]


def test_re_mention_merges_attributes():
    text = one_rule('  subgraph L { a [require_label="body", length=0.3] }\n'
                    '  subgraph R { a [shape=capsule, label="x"]\n    a [length=0.5] }')
    rule = parse(text).rules[0]
    assert rule.common_nodes == ((0, 0),)
    for node in (rule.lhs.nodes[0], rule.rhs.nodes[0]):  # one merged record for both sides
        a = node.attrs
        assert (a.require_label, a.shape, a.label, a.length) == ("body", LinkShape.CAPSULE, "x", 0.5)


def test_node_defaults_in_subgraphs():
    text = one_rule('  subgraph L { x [require_label="x"] }\n'
                    "  subgraph R {\n"
                    "    node [shape=capsule, length=0.2]\n"
                    "    edge [type=fixed]\n"
                    "    x; y\n"
                    "    subgraph { node [radius=0.3]; z }\n"
                    "    w\n"
                    "    x -> y\n"
                    "  }\n"
                    '  subgraph L { q [require_label="q"] }\n')
    rule = parse(text).rules[0]
    rhs = {n.name: n.attrs for n in rule.rhs.nodes}
    assert rhs["x"].shape == LinkShape.NONE  # created in L: defaults apply at first mention only
    assert (rhs["y"].shape, rhs["y"].length, rhs["y"].radius) == (LinkShape.CAPSULE, 0.2, 0.05)
    assert (rhs["z"].shape, rhs["z"].length, rhs["z"].radius) == (LinkShape.CAPSULE, 0.2, 0.3)
    assert (rhs["w"].shape, rhs["w"].radius) == (LinkShape.CAPSULE, 0.05)  # inner default ended
    assert rule.rhs.edges[0].attrs.joint_type == JointType.FIXED
    lhs = {n.name: n.attrs for n in rule.lhs.nodes}
    assert lhs["q"].shape == LinkShape.NONE  # R's defaults do not reach later subgraphs
    assert [n.name for n in rule.lhs.nodes] == ["x", "q"]


def test_keywords_case_insensitive_and_ignored_statements():
    text = ('STRICT DiGraph "quoted name" {\n'
            '  graph [rankdir=LR]\n'
            "  rankdir = LR;\n"
            '  SubGraph L { a [require_label="x"] }\n'
            "  SUBGRAPH R { a [label=y][length=0.4; radius=0.1] }\n"
            "}\n")
    rule = parse(text).rules[0]
    assert rule.name == "quoted name"
    a = rule.rhs.nodes[0].attrs
    assert (a.label, a.length, a.radius) == ("y", 0.4, 0.1)


def test_rule_index_is_file_position():
    text = "".join(one_rule(SIMPLE_L + "  subgraph R { a }", f"r{i}") for i in range(3))
    g = parse(text)
    assert [(r.index, r.name) for r in g.rules] == [(0, "r0"), (1, "r1"), (2, "r2")]


def test_escaped_quote_is_kept_raw():
    text = one_rule('  subgraph L { a [require_label="x"] }\n  subgraph R { a [label="say \\"hi\\""] }')
    assert parse(text).rules[0].rhs.nodes[0].attrs.label == 'say \\"hi\\"'


def test_value_conversions():
    text = one_rule(SIMPLE_L + "  subgraph R {\n"
                    "    a -> b [offset=-.25, limits=\"-30 45\", mirror=yes, kp=2, kd=0.1,"
                    " torque=3, scale=0.5, control_mode=velocity, axis_angle=\"1 0 0 180\"]\n"
                    "    a -> c [mirror=0]\n"
                    "  }")
    e, f = parse(text).rules[0].rhs.edges
    a = e.attrs
    assert a.joint_pos == -0.25 and a.mirror is True and f.attrs.mirror is False
    assert (a.joint_lower_limit, a.joint_upper_limit) == pytest.approx(
        (math.radians(-30), math.radians(45)))
    assert (a.joint_kp, a.joint_kd, a.joint_torque, a.scale) == (2.0, 0.1, 3.0, 0.5)
    assert a.control_mode == JointControlMode.VELOCITY
    assert a.joint_rot == pytest.approx((0.0, 1.0, 0.0, 0.0), abs=1e-12)
    assert f.attrs == EdgeAttrs()
