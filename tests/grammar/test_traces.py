"""Replay the four README derivations of grammar_traces.md step by step.

The reference traces (produced by RoboGrammar's own C++ rewrite code) name
nodes by creation (R, H1, b1, m1, k1, L1, T1, ...), while our graphs carry the
rule's node names (robot, head, body, ...). We track node identity through
each rewrite without relying on the order the implementation produces:

* before every step the current graph is rebuilt from fresh ``Node`` copies,
  so each target node is a distinct object with a known trace name;
* untouched nodes, and common nodes whose attributes did not change, come back
  as the very same objects;
* new nodes are the rule's RHS node objects (or, failing that, equal to them);
* what is left is a common node with updated attributes, identified by its
  (preserved) node name among the common nodes of the match.

The *order* of the result is then compared with the trace's ``order:`` line.
"""

from __future__ import annotations

import math
import re

import pytest

from moghs.grammar import (Graph, JointType, Node, design_key, find_matches,
                           first_applicable_match, initial_graph, is_applicable)

TASKS = ["RidgedTerrainTask", "FlatTerrainTask", "GapTerrainTask", "FrozenLakeTask"]
SHORT = {"RidgedTerrainTask": "Ridged", "FlatTerrainTask": "Flat",
         "GapTerrainTask": "Gap", "FrozenLakeTask": "FrozenLake"}
# spec grammar.md §8, "Graph N/E" column (also asserted against the parsed table).
NODE_EDGE_COUNTS = {"Ridged": (10, 11), "Flat": (13, 14), "Gap": (12, 13), "FrozenLake": (9, 9)}

# Trace-name prefix for each rule node name of apr30 / terrestrial.
KIND = {"robot": "R", "head": "H", "tail": "T", "body": "b", "limb_mount": "m",
        "limb_link": "k", "limb": "L"}


# -- parsing the reference data ------------------------------------------------

_STEP = re.compile(r"^step (\d+): rule (\d+) (\w+) matched \{([^}]*)\} \((\d+) applicable\)"
                   r"(?: new: (.*))?$")
_ORDER = re.compile(r"^\s+order: (.*)$")
_EDGE = re.compile(r"^\s+(\w+)->(\w+) (\w+)(?:\[([^\]]*)\])?(\(mirror\))?\s*$")
_FINAL_NODE = re.compile(r"(\w+)\(([0-9.]+)\)")


def parse_traces(text: str) -> dict:
    traces = {}
    sections = re.split(r"^## ", text, flags=re.M)[1:]
    for section in sections:
        task = section.split("\n", 1)[0].strip()
        seq_m = re.search(r"^Sequence: `([^`]*)`", section, re.M)
        assert seq_m, f"no Sequence line in section {task}"
        sequence = [int(x) for x in seq_m.group(1).replace(",", " ").split()]
        steps, final_nodes, final_edges = [], None, []
        in_edges = False
        for line in section.splitlines():
            if (m := _STEP.match(line)):
                pairs = [p.strip() for p in m.group(4).split(",") if p.strip()]
                steps.append({
                    "step": int(m.group(1)), "rule": int(m.group(2)), "name": m.group(3),
                    "matched": [tuple(p.split("=")) for p in pairs],
                    "n_applicable": int(m.group(5)),
                    "new": m.group(6).split() if m.group(6) else [],
                    "order": None,
                })
            elif (m := _ORDER.match(line)):
                steps[-1]["order"] = m.group(1).split()
            elif line.startswith("FINAL nodes:"):
                final_nodes = [(n, float(v)) for n, v in _FINAL_NODE.findall(line)]
            elif line.startswith("FINAL edges:"):
                in_edges = True
            elif in_edges and (m := _EDGE.match(line)):
                axis = tuple(float(x) for x in m.group(4).split()) if m.group(4) else None
                final_edges.append((m.group(1), m.group(2), m.group(3), axis, bool(m.group(5))))
            elif in_edges and line.startswith("```"):
                in_edges = False
        traces[task] = {"sequence": sequence, "steps": steps,
                        "final_nodes": final_nodes, "final_edges": final_edges}
    return traces


def parse_spec_table(text: str) -> dict:
    """Rules count and graph N/E of the §8 table."""
    out = {}
    for m in re.finditer(r"^\| (Ridged|Flat|Gap|FrozenLake) \| (\d+) \| (\d+)/(\d+) \|", text, re.M):
        out[m.group(1)] = (int(m.group(2)), int(m.group(3)), int(m.group(4)))
    return out


def parse_available_actions(text: str) -> dict:
    """§8.5: {"init" | step index: {rule: n_matches}}."""
    section = text.split("### 8.5", 1)[1]
    block = section.split("```", 2)[1]
    out = {}
    for line in block.splitlines():
        m = re.match(r"^\s*(init|after (\d+))\s+\[([^\]]*)\]", line)
        if not m:
            continue
        where = "init" if m.group(1) == "init" else int(m.group(2))
        counts = {}
        for item in filter(None, (s.strip() for s in m.group(3).split(","))):
            rule, _, n = item.partition("x")
            counts[int(rule)] = int(n) if n else 1
        out[where] = counts
    return out


@pytest.fixture(scope="module")
def traces(shared_dir):
    path = shared_dir / "spec" / "grammar_traces.md"
    if not path.exists():
        pytest.skip(f"missing {path}")
    return parse_traces(path.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def grammar_spec(shared_dir):
    path = shared_dir / "spec" / "grammar.md"
    if not path.exists():
        pytest.skip(f"missing {path}")
    return path.read_text(encoding="utf-8")


# -- identity-tracking replay --------------------------------------------------

def _fresh(g: Graph) -> Graph:
    """Same graph, with every node a distinct new Node object."""
    return Graph([Node(n.name, n.attrs) for n in g.nodes], g.edges, g.name)


def _prefix(trace_name: str) -> str:
    return re.match(r"[A-Za-z]+", trace_name).group()


class Replay:
    def __init__(self, grammar):
        self.grammar = grammar
        self.counters: dict[str, int] = {}
        self.graph = _fresh(initial_graph())
        self.names = ["R"]

    def _new_name(self, rule_node_name: str) -> str:
        kind = KIND[rule_node_name]
        self.counters[kind] = self.counters.get(kind, 0) + 1
        return f"{kind}{self.counters[kind]}"

    def step(self, k: int, rule_index: int, expected: dict) -> None:
        grammar, g, names = self.grammar, self.graph, self.names
        rule = grammar.rules[rule_index]
        ctx = f"step {k} (rule {rule_index} {rule.name})"
        assert rule.name == expected["name"], ctx

        # Applicable-match count and the first applicable match.
        counts = grammar.count_matches(g)
        assert counts.get(rule_index, 0) == expected["n_applicable"], \
            f"{ctx}: applicable matches {counts.get(rule_index, 0)} != {expected['n_applicable']}"
        match = first_applicable_match(rule, g)
        assert match is not None, f"{ctx}: no applicable match"
        first_found = next(m for m in find_matches(rule, g) if is_applicable(rule, g, m))
        assert first_found == match, ctx
        got_matched = [(rule.lhs.nodes[i].name, names[j]) for i, j in enumerate(match)]
        assert got_matched == expected["matched"], f"{ctx}: matched {got_matched}"

        out = grammar.try_apply(g, rule_index)
        assert out is not None, ctx

        # Names of the new nodes, in RHS (creation) order.
        common_rhs = {r for _, r in rule.common_nodes}
        new_r = [r for r in range(len(rule.rhs.nodes)) if r not in common_rhs]
        new_names = {r: self._new_name(rule.rhs.nodes[r].name) for r in new_r}
        assert [new_names[r] for r in new_r] == expected["new"], f"{ctx}: new nodes"

        # Map result nodes back to trace names.
        by_id = {id(node): names[j] for j, node in enumerate(g.nodes)}
        used_ids: set[int] = set()
        result: list[str | None] = [None] * len(out.nodes)
        unresolved = []
        for i, node in enumerate(out.nodes):
            if id(node) in by_id and id(node) not in used_ids:
                used_ids.add(id(node))
                result[i] = by_id[id(node)]
            else:
                unresolved.append(i)
        pending_common = [l for l, _ in rule.common_nodes if id(g.nodes[match[l]]) not in used_ids]
        pending_new = list(new_r)
        # First pass: RHS node objects placed verbatim.
        for i in list(unresolved):
            hits = [r for r in pending_new if rule.rhs.nodes[r] is out.nodes[i]]
            if hits:
                pending_new.remove(hits[0])
                result[i] = new_names[hits[0]]
                unresolved.remove(i)
        # Second pass: updated common nodes, or copies of RHS nodes.
        for i in unresolved:
            node = out.nodes[i]
            commons = [l for l in pending_common if g.nodes[match[l]].name == node.name]
            news = [r for r in pending_new if rule.rhs.nodes[r].name == node.name
                    and rule.rhs.nodes[r].attrs == node.attrs]
            assert len(commons) + len(news) == 1, \
                f"{ctx}: cannot tell where result node {i} ({node!r}) came from"
            if commons:
                pending_common.remove(commons[0])
                result[i] = names[match[commons[0]]]
            else:
                pending_new.remove(news[0])
                result[i] = new_names[news[0]]
        assert not pending_common and not pending_new, \
            f"{ctx}: nodes missing from the result (common {pending_common}, new {pending_new})"

        assert result == expected["order"], f"{ctx}: node order {result}"
        for name, node in zip(result, out.nodes):
            assert KIND[node.name] == _prefix(name), f"{ctx}: {name} is named {node.name!r}"

        self.graph, self.names = _fresh(out), result


# -- tests -----------------------------------------------------------------------

def test_trace_file_has_the_four_readme_designs(traces):
    assert sorted(traces) == sorted(TASKS)
    for task in TASKS:
        t = traces[task]
        assert len(t["steps"]) == len(t["sequence"]) > 0
        assert [s["rule"] for s in t["steps"]] == t["sequence"]
        assert all(s["order"] for s in t["steps"])
        assert t["final_nodes"] and t["final_edges"]


@pytest.mark.parametrize("task", TASKS)
def test_replay_trace(task, traces, grammar_spec, terrestrial):
    trace = traces[task]
    replay = Replay(terrestrial)
    for k, (rule_index, expected) in enumerate(zip(trace["sequence"], trace["steps"])):
        assert expected["step"] == k
        replay.step(k, rule_index, expected)

    g, names = replay.graph, replay.names
    # FINAL nodes: order and lengths.
    assert names == [n for n, _ in trace["final_nodes"]]
    for node, (name, length) in zip(g.nodes, trace["final_nodes"]):
        assert math.isclose(node.attrs.length, length, abs_tol=1e-9), name

    # FINAL edges: endpoints, type, hinge axis, mirror, in edge-list order.
    got_edges = []
    for e in g.edges:
        a = e.attrs
        axis = a.joint_axis if a.joint_type == JointType.HINGE else None
        got_edges.append((names[e.tail], names[e.head], a.joint_type.name.lower(), axis, a.mirror))
    assert got_edges == trace["final_edges"]

    # §8 table: rule count and graph node/edge counts.
    short = SHORT[task]
    table = parse_spec_table(grammar_spec)
    assert table[short] == (len(trace["sequence"]), *NODE_EDGE_COUNTS[short])
    assert (len(g.nodes), len(g.edges)) == NODE_EDGE_COUNTS[short]

    # A complete design: terminal and no rule applies.
    assert g.is_terminal
    assert terrestrial.applicable(g) == []
    assert terrestrial.count_matches(g) == {}

    # The plain API gives the same design as the tracked replay.
    derived = terrestrial.derive(trace["sequence"])
    assert design_key(derived) == design_key(g)
    assert [n.name for n in derived.nodes] == [n.name for n in g.nodes]
    steps = terrestrial.derivation(trace["sequence"])
    assert len(steps) == len(trace["sequence"]) + 1
    assert design_key(steps[-1]) == design_key(g)


def test_available_actions_frozenlake(traces, grammar_spec, terrestrial):
    """spec §8.5: available actions (with numbers of applicable matches) along FrozenLake."""
    expected = parse_available_actions(grammar_spec)
    assert set(expected) == {"init", 0, 4, 8, 9, 21, 24}
    graphs = terrestrial.derivation(traces["FrozenLakeTask"]["sequence"])
    for where, counts in expected.items():
        g = graphs[0] if where == "init" else graphs[where + 1]
        assert terrestrial.count_matches(g) == counts, f"after {where}"
        assert terrestrial.applicable(g) == sorted(counts), f"after {where}"
    assert graphs[-1].is_terminal and len(graphs) == 26
