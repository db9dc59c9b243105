"""The MOGHS design DAG: per-state Pareto fronts, early-stop propagation, invalid marking,
learning targets and log replay (spec search.md §4.5–§4.7, §9 items 3–5)."""

from __future__ import annotations

import random

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from moghs.grammar import load_grammar
from moghs.search.dag import DesignDAG
from moghs.search.evaluator import EvalRequest, MockEvaluator
from moghs.search.space import DesignSpace

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# ------------------------------------------------------------------ brute force

def bf_dominates(a, b):
    return all(x >= y for x, y in zip(a, b)) and any(x > y for x, y in zip(a, b))


def bf_front(vectors) -> set[tuple[float, ...]]:
    """The non-dominated set of a collection of vectors, as a set of tuples."""
    vs = {tuple(float(x) for x in v) for v in vectors}
    return {v for v in vs if not any(bf_dominates(u, v) for u in vs)}


class Reference:
    """The same DAG kept naively: edges, per-node max evaluation, fronts from scratch."""

    def __init__(self, root):
        self.root = root
        self.edges: dict[str, set[str]] = {}  # parent -> children (recorded transitions)
        self.r_eval: dict[str, np.ndarray] = {}

    def add_edge(self, p, c):
        self.edges.setdefault(p, set()).add(c)

    def evaluated(self, key, v):
        v = np.asarray(v, dtype=float)
        self.r_eval[key] = v if key not in self.r_eval else np.maximum(self.r_eval[key], v)

    def reachable(self, key) -> set[str]:
        seen, todo = {key}, [key]
        while todo:
            k = todo.pop()
            for c in self.edges.get(k, ()):
                if c not in seen:
                    seen.add(c)
                    todo.append(c)
        return seen

    def front(self, key) -> set[tuple[float, ...]]:
        return bf_front(self.r_eval[d] for d in self.reachable(key) if d in self.r_eval)


def dag_front_set(dag: DesignDAG, key) -> set[tuple[float, ...]]:
    f = dag.front(key)
    return set() if f is None else {tuple(float(x) for x in row) for row in f}


def assert_matches_reference(dag: DesignDAG, ref: Reference):
    for key, node in dag.nodes.items():
        expected = ref.front(key)
        got = dag_front_set(dag, key)
        assert got == expected, f"front({key}) = {sorted(got)}, brute force {sorted(expected)}"
        if node.front is not None:
            # a front is a set: no duplicates, nothing dominated
            assert len(node.front) == len(got)
    # pool: exactly the valid nodes with a front, each once
    assert len(dag.pool) == len(set(dag.pool))
    assert set(dag.pool) == {k for k, n in dag.nodes.items() if n.front is not None and n.invalid is None}


# ------------------------------------------------------------ random operations

@st.composite
def dag_programs(draw):
    """A random DAG over nodes 0..n-1 (edges only from lower to higher index, root 0)
    and a random interleaving of edge additions and evaluations."""
    m = draw(st.integers(1, 3))
    n = draw(st.integers(2, 14))
    ops = []
    n_ops = draw(st.integers(1, 60))
    for _ in range(n_ops):
        if draw(st.booleans()):
            a = draw(st.integers(0, n - 2))
            b = draw(st.integers(a + 1, n - 1))
            ops.append(("e", a, b))
        else:
            k = draw(st.integers(0, n - 1))
            vec = draw(st.lists(st.integers(-2, 3), min_size=m, max_size=m))
            ops.append(("v", k, vec))
    return m, n, ops


def run_program(m, n, ops, check_each_step=True):
    dag = DesignDAG(m, "n0")
    ref = Reference("n0")
    for op in ops:
        if op[0] == "e":
            p, c = f"n{op[1]}", f"n{op[2]}"
            dag.add_edge(p, c, op[2], derivation=[op[1], op[2]])
            ref.add_edge(p, c)
        else:
            k = f"n{op[1]}"
            dag.evaluated(k, op[2])
            ref.evaluated(k, op[2])
        if check_each_step:
            assert_matches_reference(dag, ref)
    return dag, ref


@SETTINGS
@given(dag_programs())
def test_front_equals_brute_force_on_random_dags(program):
    """§9.3/§9.4: after every operation, front(s) = ND of the evaluations of every
    descendant of s reachable through recorded edges (s included), for every node, i.e.
    the early-stopping propagation gives the same fronts as a full recomputation."""
    m, n, ops = program
    run_program(m, n, ops)


def test_new_edge_merges_existing_front_upwards():
    """A branch that is discovered after its subtree was evaluated still learns the values
    ("upward propagation even on non-evaluated designs")."""
    dag = DesignDAG(2, "r")
    dag.add_edge("r", "a", 1)
    dag.add_edge("a", "d", 2)
    dag.evaluated("d", [1.0, 2.0])
    dag.add_edge("r", "b", 1)
    assert dag.front("b") is None
    dag.add_edge("b", "d", 2)  # the same design reached by another route
    assert dag_front_set(dag, "b") == {(1.0, 2.0)}
    dag.evaluated("d", [3.0, 0.0])  # re-evaluation: component-wise max (3, 2)
    for k in ("d", "a", "b", "r"):
        assert dag_front_set(dag, k) == {(3.0, 2.0)}
    np.testing.assert_array_equal(dag.nodes["d"].r_eval, [3.0, 2.0])


def test_propagation_stops_early_but_exactly(monkeypatch):
    """A vector weakly dominated at a node is not pushed further up (and need not be)."""
    import moghs.search.dag as dag_module
    dag = DesignDAG(2, "r")
    chain = ["r", "a", "b", "c"]
    for depth, (p, c) in enumerate(zip(chain, chain[1:]), start=1):
        dag.add_edge(p, c, depth)
    dag.add_edge("r", "x", 1)
    dag.evaluated("x", [5.0, 5.0])  # r's front now dominates everything below
    merged = []
    merge = dag_module.merge_front

    def counting(front, new):
        merged.append(len(front))
        return merge(front, new)

    monkeypatch.setattr(dag_module, "merge_front", counting)
    dag.evaluated("c", [1.0, 1.0])
    assert len(merged) == 4  # c, b, a take it; r does not, and nothing goes further
    assert dag_front_set(dag, "b") == {(1.0, 1.0)}
    assert dag_front_set(dag, "r") == {(5.0, 5.0)}
    merged.clear()
    dag.evaluated("c", [0.5, 1.0])  # no improvement of c's max: stops at c
    assert len(merged) == 1
    merged.clear()
    dag.evaluated("c", [2.0, 0.0])  # c's max becomes (2, 1): climbs to a, stops at r
    assert len(merged) == 4
    assert dag_front_set(dag, "a") == {(2.0, 1.0)}


# ------------------------------------------------------------- grammar toy setting

def grammar_dag(seed: int, rollouts: int = 120, depth: int = 9, check_every_rollout: bool = False):
    """Random derivations of the terrestrial grammar, recorded as MOGHS records them:
    every transition an edge, every visited state expanded, complete designs evaluated
    with the mock evaluator (self-colliding ones marked invalid), dead ends marked."""
    grammar = load_grammar("terrestrial")
    space = DesignSpace(grammar)
    evaluator = MockEvaluator(("a", "b"))
    rng = random.Random(seed)
    dag = DesignDAG(2, space.initial)
    ref = Reference(space.initial)
    for _ in range(rollouts):
        key, g, rules = space.initial, space.initial_graph, ()
        for _ in range(depth):
            kids = space.children(g, rules, key)
            dag.expand(key, tuple(c for c, _ in kids.values()))
            if not kids:
                if not space.is_terminal(key):
                    dag.mark_invalid(key, "dead end")
                break
            rule = rng.choice(sorted(kids))
            child, cg = kids[rule]
            rules = rules + (rule,)
            dag.add_edge(key, child, len(rules), space.derivation(child))
            ref.add_edge(key, child)
            key, g = child, cg
            if space.is_terminal(key):
                if space.self_collides(key):
                    dag.mark_invalid(key, "self_collision")
                else:
                    out = evaluator.evaluate(EvalRequest(key, rules, (rng.randrange(2 ** 31),) * 2))
                    vec = out.vector(-2.0)
                    dag.evaluated(key, vec)
                    ref.evaluated(key, vec)
                break
        if check_every_rollout:
            assert_matches_reference(dag, ref)
    return dag, ref, space


@pytest.fixture(scope="module")
def toy():
    return grammar_dag(seed=0)


def test_grammar_toy_is_a_real_dag(toy):
    dag, ref, _ = toy
    merged = [k for k, n in dag.nodes.items() if len(n.parents) > 1]
    assert merged, "the toy setting should reach some state by two routes"
    assert len(ref.r_eval) >= 10
    assert len(dag.pool) > len(ref.r_eval)


def test_grammar_toy_fronts_equal_brute_force(toy):
    """§9.3 on the real grammar: front(s) equals the brute-force ND over the evaluated
    DAG descendants reachable through recorded edges, for every node."""
    dag, ref, _ = toy
    assert_matches_reference(dag, ref)
    # the root's front is the front of all evaluations
    assert dag_front_set(dag, dag.root) == bf_front(ref.r_eval.values())


def test_grammar_toy_incremental_equals_recomputation():
    """§9.4: the same DAG built twice, incrementally (checked after every rollout)
    and from scratch, agrees at every step."""
    dag, ref, _ = grammar_dag(seed=1, rollouts=60, check_every_rollout=True)
    # rebuild from the reference's edges and evaluations in a different order:
    # evaluations first, edges afterwards (everything flows through add_edge merges)
    other = DesignDAG(2, dag.root)
    for key, vec in ref.r_eval.items():
        other.evaluated(key, vec)
    for p in sorted(ref.edges):
        for c in sorted(ref.edges[p]):
            other.add_edge(p, c, dag.nodes[c].min_depth)
    for key in dag.nodes:
        assert dag_front_set(other, key) == dag_front_set(dag, key) == ref.front(key)


# ----------------------------------------------------------------- invalid marking

def test_parent_invalid_exactly_when_expanded_and_all_children_invalid():
    dag = DesignDAG(2, "r")
    dag.expand("r", ("p", "q"))
    for c in ("p", "q"):
        dag.add_edge("r", c, 1)
    dag.expand("p", ("c1", "c2", "c3"))
    for c in ("c1", "c2", "c3"):
        dag.add_edge("p", c, 2)
    dag.mark_invalid("c1", "self_collision")
    assert not dag.is_invalid("p")
    dag.mark_invalid("c2", "dead end")
    assert not dag.is_invalid("p")
    dag.mark_invalid("c3", "dead end")
    assert dag.is_invalid("p")
    assert dag.nodes["p"].invalid == "every child is invalid"
    assert not dag.is_invalid("r")  # q is still valid
    assert not dag.exhausted


def test_unexpanded_parent_is_not_invalidated():
    """Children known only through transitions are not all children: no upward rule."""
    dag = DesignDAG(2, "r")
    dag.add_edge("r", "p", 1)
    dag.add_edge("p", "c1", 2)
    dag.add_edge("p", "c2", 2)
    dag.mark_invalid("c1", "x")
    dag.mark_invalid("c2", "x")
    assert not dag.is_invalid("p")
    # expanding it later with exactly those children invalidates it at once
    dag.expand("p", ("c1", "c2"))
    assert dag.is_invalid("p")


def test_expanded_with_a_valid_child_stays_valid():
    dag = DesignDAG(1, "r")
    dag.expand("p", ("c1", "c2"))
    dag.add_edge("p", "c1", 2)
    dag.add_edge("p", "c2", 2)
    dag.mark_invalid("c1", "x")
    assert not dag.is_invalid("p")


def test_terminal_expanded_without_children_is_not_invalid():
    dag = DesignDAG(1, "r")
    dag.add_edge("r", "t", 1)
    dag.expand("t", ())
    assert not dag.is_invalid("t")
    assert not dag.is_invalid("r")


def test_upward_chain_exhausts_root():
    dag = DesignDAG(2, "r")
    chain = ["r", "a", "b", "c"]
    for depth, (p, c) in enumerate(zip(chain, chain[1:]), start=1):
        dag.expand(p, (c,))
        dag.add_edge(p, c, depth)
    assert not dag.exhausted
    dag.mark_invalid("c", "self_collision")
    assert all(dag.is_invalid(k) for k in chain)
    assert dag.exhausted


def test_diamond_invalid_propagation():
    dag = DesignDAG(2, "r")
    edges = {"r": ("a", "b"), "a": ("c",), "b": ("c", "d")}
    for p, kids in edges.items():
        dag.expand(p, kids)
        for c in kids:
            dag.add_edge(p, c, 1 if p == "r" else 2)
    dag.mark_invalid("c", "x")
    assert dag.is_invalid("a") and not dag.is_invalid("b") and not dag.exhausted
    dag.mark_invalid("d", "x")
    assert dag.is_invalid("b") and dag.exhausted


def test_exhausted_when_root_marked_invalid():
    dag = DesignDAG(2, "r")
    assert not dag.exhausted
    dag.mark_invalid("r", "dead end")
    assert dag.exhausted
    dag.mark_invalid("r", "again")  # idempotent: the first reason stays
    assert dag.nodes["r"].invalid == "dead end"


def test_upward_rule_counts_children_known_only_from_expansion():
    """The rule is "expanded and every child invalid" (§4.6): the children are those the
    expansion listed, whether or not a rollout took the transition to them."""
    dag = DesignDAG(2, "r")
    dag.add_edge("r", "p", 1)
    dag.expand("p", ("c1", "c2"))  # no rollout went from p to c1 or c2
    dag.mark_invalid("c1", "self_collision")
    dag.mark_invalid("c2", "self_collision")
    assert dag.is_invalid("p"), "p is expanded and all its children are invalid"


@pytest.mark.parametrize("order", [("c1", "c2"), ("c2", "c1")])
def test_upward_rule_does_not_depend_on_invalidation_order(order):
    """p was expanded to {c1, c2}; a rollout went p -> c1 only (c2 was reached from q).
    Whichever child turns invalid last, p must become invalid."""
    dag = DesignDAG(2, "r")
    dag.expand("r", ("p", "q"))
    dag.add_edge("r", "p", 1)
    dag.add_edge("r", "q", 1)
    dag.expand("p", ("c1", "c2"))
    dag.add_edge("p", "c1", 2)
    dag.add_edge("q", "c2", 2)
    for c in order:
        dag.mark_invalid(c, "self_collision")
    assert dag.is_invalid("p"), f"invalidating {order[0]} then {order[1]} left p valid"


def test_invalid_nodes_never_enter_the_pool():
    dag = DesignDAG(2, "r")
    dag.add_edge("r", "a", 1)
    dag.add_edge("a", "d", 2)
    dag.mark_invalid("a", "x")
    dag.evaluated("d", [1.0, 1.0])
    assert "a" not in dag.pool
    assert dag_front_set(dag, "a") == {(1.0, 1.0)}  # fronts still flow through
    assert dag_front_set(dag, "r") == {(1.0, 1.0)}
    assert dag.pool == ["d", "r"]


def test_pool_drops_nodes_that_turn_invalid():
    """§4.5/§4.6: the training pool is the nodes with a front that are not invalid;
    invalid nodes are never sampled for training."""
    dag = DesignDAG(2, "r")
    dag.add_edge("r", "a", 1)
    dag.add_edge("a", "d", 2)
    dag.evaluated("d", [1.0, 1.0])
    assert "a" in dag.pool
    dag.mark_invalid("a", "no_action")
    assert "a" not in dag.pool, "an invalid state stays in the training pool"


@st.composite
def invalid_programs(draw):
    """A random DAG whose expanded nodes record every child with an edge as well,
    and random explicit invalid marks interleaved with expansions."""
    n = draw(st.integers(2, 12))
    kids = {}
    for i in range(n - 1):
        k = draw(st.sets(st.integers(i + 1, n - 1), max_size=3))
        kids[i] = sorted(k)
    ops = []
    for _ in range(draw(st.integers(1, 30))):
        if draw(st.booleans()):
            ops.append(("x", draw(st.integers(0, n - 1))))
        else:
            ops.append(("i", draw(st.integers(0, n - 1))))
    return n, kids, ops


@SETTINGS
@given(invalid_programs())
def test_invalid_is_least_fixpoint(program):
    """Invalid set = explicit marks closed under "expanded and every child invalid"."""
    n, kids, ops = program
    dag = DesignDAG(1, "n0")
    for i in range(n):
        dag.node(f"n{i}", i)  # every state known from the start (rollouts only mark known ones)
    for i, ch in kids.items():
        for c in ch:
            dag.add_edge(f"n{i}", f"n{c}", c)
    expanded, marked = set(), set()
    for op, i in ops:
        if op == "x":
            dag.expand(f"n{i}", tuple(f"n{c}" for c in kids.get(i, [])))
            expanded.add(i)
        else:
            dag.mark_invalid(f"n{i}", "x")
            marked.add(i)
        invalid = set(marked)
        changed = True
        while changed:
            changed = False
            for p in expanded:
                ch = kids.get(p, [])
                if p not in invalid and ch and all(c in invalid for c in ch):
                    invalid.add(p)
                    changed = True
        got = {int(k[1:]) for k, node in dag.nodes.items() if node.invalid is not None}
        assert got == invalid
        assert dag.exhausted == (0 in invalid)


# ------------------------------------------------------------------ min_depth

def test_min_depth_is_smallest_seen():
    dag = DesignDAG(1, "r")
    dag.add_edge("x", "s", 7)
    assert dag.nodes["s"].min_depth == 7
    dag.add_edge("y", "s", 9)
    assert dag.nodes["s"].min_depth == 7
    dag.add_edge("z", "s", 3)
    assert dag.nodes["s"].min_depth == 3
    dag.expand("s", ("t",))
    assert dag.nodes["t"].min_depth == 4


# ------------------------------------------------------------------ targets

def brute_targets(dag, keys, weights):
    out = np.zeros((len(keys), len(weights), dag.m))
    for i, k in enumerate(keys):
        front = dag.front(k)
        for j, w in enumerate(weights):
            scores = [float(np.dot(w, r)) for r in front]
            best = max(scores)
            out[i, j] = front[scores.index(best)]  # first index wins ties
    return out


@SETTINGS
@given(dag_programs(), st.integers(1, 6), st.integers(0, 2 ** 16))
def test_targets_pick_argmax_front_vector(program, n_w, seed):
    m, n, ops = program
    dag, _ = run_program(m, n, ops, check_each_step=False)
    if not dag.pool:
        return
    rng = np.random.default_rng(seed)
    weights = rng.dirichlet(np.ones(m), size=n_w)
    keys = list(dag.pool)
    t = dag.targets(keys, weights)
    assert t.shape == (len(keys), n_w, m)
    np.testing.assert_array_equal(t, brute_targets(dag, keys, weights))


def test_targets_ties_go_to_first_front_vector():
    dag = DesignDAG(2, "r")
    dag.add_edge("r", "a", 1)
    dag.add_edge("r", "b", 1)
    dag.evaluated("a", [1.0, 0.0])
    dag.evaluated("b", [0.0, 1.0])
    front = dag.front("r")
    assert len(front) == 2
    w = np.array([[0.5, 0.5], [1.0, 0.0], [0.0, 1.0]])
    t = dag.targets(["r"], w)
    np.testing.assert_array_equal(t[0, 0], front[0])  # tie: first index
    np.testing.assert_array_equal(t[0, 1], [1.0, 0.0])
    np.testing.assert_array_equal(t[0, 2], [0.0, 1.0])


def test_targets_ignore_padding_with_negative_rewards():
    """Short fronts are padded with zeros; padding must never win, even over negative vectors."""
    dag = DesignDAG(2, "r")
    dag.add_edge("r", "a", 1)
    dag.add_edge("r", "b", 1)
    dag.add_edge("r", "c", 1)
    dag.evaluated("a", [-1.0, -3.0])
    dag.evaluated("b", [-3.0, -1.0])
    dag.evaluated("c", [-2.0, -2.0])
    dag.add_edge("s", "a", 1)  # a lone state with a one-vector front
    w = np.array([[0.5, 0.5], [0.9, 0.1]])
    t = dag.targets(["a", "r"], w)
    np.testing.assert_array_equal(t[0], [[-1.0, -3.0], [-1.0, -3.0]])
    np.testing.assert_array_equal(t[1], brute_targets(dag, ["r"], w)[0])
    assert (t < 0).all()


def test_targets_shape_for_batch():
    dag, _, _ = grammar_dag(seed=3, rollouts=40)
    keys = dag.pool[:8]
    w = np.random.default_rng(0).dirichlet([1, 1], size=10)
    t = dag.targets(keys, w)
    assert t.shape == (len(keys), 10, 2)
    np.testing.assert_array_equal(t, brute_targets(dag, keys, w))


# ------------------------------------------------------------------ replay

def assert_same_dag(a: DesignDAG, b: DesignDAG):
    assert a.m == b.m and a.root == b.root
    assert list(a.nodes) == list(b.nodes)
    for key in a.nodes:
        na, nb = a.nodes[key], b.nodes[key]
        assert list(na.parents) == list(nb.parents), key
        assert na.children == nb.children, key
        assert na.invalid == nb.invalid, key
        assert na.min_depth == nb.min_depth, key
        for fa, fb in ((na.front, nb.front), (na.r_eval, nb.r_eval)):
            assert (fa is None) == (fb is None), key
            if fa is not None:
                np.testing.assert_array_equal(fa, fb)
    assert a.pool == b.pool
    assert a.exhausted == b.exhausted


def test_replay_rebuilds_identical_dag_grammar():
    dag, _, _ = grammar_dag(seed=4, rollouts=80)
    log = dag.take_log()
    assert dag.take_log() == []  # taking the log empties it
    derivations = {}
    copy = DesignDAG(dag.m, dag.root)
    copy.replay(log, on_derivation=lambda key, rules: derivations.setdefault(key, rules))
    assert_same_dag(dag, copy)
    assert copy.log == []
    # every state reached by a transition got its derivation exactly once, first time
    reached = {k for k, n in dag.nodes.items() if n.parents}
    assert set(derivations) == reached


def test_replay_in_chunks_and_ops_after_replay():
    """Logs taken episode by episode and replayed in order give the same DAG; the
    replayed DAG then evolves exactly like the original."""
    chunks = []
    dag = DesignDAG(2, "r")
    rng = random.Random(5)
    names = [f"s{i}" for i in range(25)]
    for episode in range(12):
        for _ in range(6):
            i = rng.randrange(len(names) - 1)
            j = rng.randrange(i + 1, len(names))
            dag.add_edge(names[i], names[j], j)
        dag.expand(names[rng.randrange(len(names))], tuple(rng.sample(names[1:], 2)))
        if rng.random() < 0.3:
            dag.mark_invalid(names[rng.randrange(1, len(names))], "x")
        dag.evaluated(names[rng.randrange(len(names))], [rng.randint(-2, 4), rng.randint(-2, 4)])
        chunks.append(dag.take_log())
    copy = DesignDAG(2, "r")
    for chunk in chunks:
        copy.replay(chunk)
    assert_same_dag(dag, copy)
    for d in (dag, copy):
        d.add_edge("s3", "s20", 20)
        d.evaluated("s24", [9.0, 9.0])
    assert_same_dag(dag, copy)
    assert dag.take_log() == copy.take_log()


@SETTINGS
@given(dag_programs())
def test_replay_random_programs(program):
    m, n, ops = program
    dag, _ = run_program(m, n, ops, check_each_step=False)
    copy = DesignDAG(m, dag.root)
    copy.replay(dag.take_log())
    assert_same_dag(dag, copy)


def test_replay_rejects_unknown_operation():
    with pytest.raises(ValueError, match="unknown DAG operation"):
        DesignDAG(1, "r").replay([("z", "r")])
