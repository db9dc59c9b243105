"""The search algorithms behind ``moghs.search.run_search`` (spec search.md §2–§5).

Everything runs with the mock evaluator and tiny settings (K = 4, 2 Adam steps, batch 8,
depth 15, one torch thread), so the whole file takes a few seconds per algorithm.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest

from moghs.config import ConfigError
from moghs.grammar import design_key, load_grammar
from moghs.robot.links import build_normalized_robot
from moghs.robot.presim import self_collisions
from moghs.search import (ALGORITHMS, MemoryRecorder, SearchSettings, UnknownAlgorithmError,
                          algorithm_class, build, run_search)
from moghs.search.algorithms.dweights import DiscreteWeights
from moghs.search.algorithms.ghs import GHS
from moghs.search.algorithms.learning import schedules
from moghs.search.config import DWeightsConfig, GHSConfig, MOGHSConfig
from moghs.search.space import DesignSpace

DEPTH = 15
NET = dict(num_samples=4, opt_iter=2, batch_size=8, depth=DEPTH, torch_threads=1)
ALGOS = {
    # name: (objectives, overrides, episodes)
    "random": (["a", "b"], dict(depth=DEPTH), 4),
    "ghs": (["a"], NET, 4),
    # 12 episodes: 11 sub-runs, the first with two episodes (budget 2, 1, 1, ...)
    "dweights": (["a", "b"], NET, 12),
    "moghs": (["a", "b"], dict(NET, num_weights=3), 4),
}
RESUME_AT = {"random": 2, "ghs": 2, "dweights": 1, "moghs": 2}


def settings_for(algo, seed=0, episodes=None, **extra):
    tasks, overrides, n = ALGOS[algo]
    return SearchSettings(algo=algo, tasks=list(tasks), episodes=episodes or n, seed=seed,
                          evaluator="mock", algo_overrides=dict(overrides, **extra))


def evaluation_tuples(recorder):
    return [(e.episode, e.key, tuple(e.rules), tuple(e.seeds), tuple(e.outcome.rewards))
            for e in recorder.evaluations()]


def run_fresh(settings, recorder=None, stop_after=None, evaluator_wrapper=None):
    algo, evaluator = build(settings)
    recorder = recorder if recorder is not None else MemoryRecorder()
    if evaluator_wrapper is not None:
        evaluator = evaluator_wrapper(evaluator)
    try:
        archive = run_search(algo, evaluator, recorder, stop_after=stop_after)
    finally:
        evaluator.close()
    return algo, recorder, archive


@functools.lru_cache(maxsize=None)
def straight_run(algo, seed=0):
    """An uninterrupted run (cached: several tests compare against it)."""
    _, recorder, archive = run_fresh(settings_for(algo, seed))
    return recorder, archive


class CountingEvaluator:
    def __init__(self, inner):
        self.inner = inner
        self.objectives = inner.objectives
        self.requests = []

    def evaluate(self, request):
        self.requests.append(request)
        return self.inner.evaluate(request)

    def close(self):
        self.inner.close()


# ------------------------------------------------------------------ registry

def test_registry_lists_the_algorithms():
    assert {"random", "ghs", "dweights", "moghs"} <= set(ALGORITHMS)
    for name, cls in ALGORITHMS.items():
        assert cls.name == name
        assert algorithm_class(name) is cls
        assert cls.description
    with pytest.raises(UnknownAlgorithmError) as info:
        algorithm_class("mcts-typo")
    assert "random" in str(info.value) and "moghs" in str(info.value)


# ------------------------------------------------------------------ valid output

@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_runs_produce_valid_evaluated_designs(algo):
    recorder, archive = straight_run(algo)
    grammar = load_grammar("terrestrial")
    tasks, _, episodes = ALGOS[algo]
    evals = list(recorder.evaluations())
    assert [e.episode for e in evals] == list(range(episodes))
    assert sorted(recorder.records) == list(range(episodes))
    for ev in evals:
        g = grammar.derive(ev.rules)
        assert g.is_terminal, f"episode {ev.episode}: design {ev.rules} is not complete"
        assert design_key(g) == ev.key, "the rule sequence does not re-derive the design key"
        assert not self_collisions(build_normalized_robot(g)), "a self-colliding design was evaluated"
        assert ev.rules[0] == 0 and 1 <= len(ev.rules) <= DEPTH
        assert len(ev.seeds) == len(tasks)
        assert ev.outcome.valid and len(ev.outcome.rewards) == len(tasks)
    # the archive is the front of the component-wise max per design
    best = {}
    for ev in evals:
        v = ev.outcome.vector(-2.0)
        best[ev.key] = v if ev.key not in best else np.maximum(best[ev.key], v)
    vecs = {k: tuple(v) for k, v in best.items()}
    front = {k for k, v in vecs.items()
             if not any(all(a >= b for a, b in zip(u, v)) and u != v for u in vecs.values())}
    assert set(archive.keys()) == front
    assert len(archive) >= 1


@pytest.mark.parametrize("algo", ["random", "moghs"])
def test_designs_differ_over_episodes(algo):
    recorder, _ = straight_run(algo)
    keys = [e.key for e in recorder.evaluations()]
    assert len(set(keys)) > 1


# ------------------------------------------------------------------ determinism

@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_same_seed_same_evaluations(algo):
    recorder, _ = straight_run(algo)
    _, again, _ = run_fresh(settings_for(algo))
    assert evaluation_tuples(again) == evaluation_tuples(recorder)


@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_different_seed_different_evaluations(algo):
    recorder, _ = straight_run(algo)
    _, other, _ = run_fresh(settings_for(algo, seed=1))
    a = [(k, r, s) for _, k, r, s, _ in evaluation_tuples(recorder)]
    b = [(k, r, s) for _, k, r, s, _ in evaluation_tuples(other)]
    assert a != b
    assert [s for *_, s in a] != [s for *_, s in b]  # the planner seeds differ too


# ------------------------------------------------------------------ resume

@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_resume_equals_straight_run(algo):
    """N episodes straight == k episodes, then a new algorithm object from the same
    settings continuing with the same recorder."""
    straight, _ = straight_run(algo)
    k = RESUME_AT[algo]
    _, recorder, _ = run_fresh(settings_for(algo), stop_after=k)
    assert len(list(recorder.evaluations())) == k
    assert recorder.checkpoint[0] == k - 1
    counting = []

    def wrap(ev):
        counting.append(CountingEvaluator(ev))
        return counting[-1]

    run_fresh(settings_for(algo), recorder=recorder, evaluator_wrapper=wrap)
    assert evaluation_tuples(recorder) == evaluation_tuples(straight)
    assert len(counting[0].requests) == ALGOS[algo][2] - k
    # the episode records agree too (they rebuild the DAG / V-hat on the next resume),
    # up to the derivation logged with a state's first transition: that is the rule
    # sequence by which this process first met the state, and a resumed process has
    # not met the states its predecessor only enumerated (same key, other route)
    assert _comparable(recorder.records) == _comparable(straight.records)


def _comparable(records):
    out = {}
    for e, rec in sorted(records.items()):
        rec = dict(rec)
        if "dag" in rec:
            rec["dag"] = [op[:4] if op[0] == "e" else op for op in rec["dag"]]
        out[e] = rec
    return pickle.dumps(out)


@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_resume_reuses_an_evaluation_committed_before_a_kill(algo):
    """Killed after episode k's evaluation was committed but before its episode record:
    the resumed run must reuse that evaluation, not call the evaluator for episode k."""
    straight, _ = straight_run(algo)
    k = RESUME_AT[algo]
    _, recorder, _ = run_fresh(settings_for(algo), stop_after=k)
    checkpoint_before = recorder.checkpoint
    run_fresh(settings_for(algo), recorder=recorder, stop_after=1)  # runs episode k
    assert (k, 0) in recorder.evals and k in recorder.records
    # the kill: the episode record and checkpoint of k never made it
    del recorder.records[k], recorder.infos[k], recorder.timings[k]
    recorder.checkpoint = checkpoint_before
    stored = recorder.evals[k, 0]
    counting = []

    def wrap(ev):
        counting.append(CountingEvaluator(ev))
        return counting[-1]

    run_fresh(settings_for(algo), recorder=recorder, evaluator_wrapper=wrap)
    requests = counting[0].requests
    episodes = ALGOS[algo][2]
    assert len(requests) == episodes - k - 1, "the evaluation of the killed episode was repeated"
    assert recorder.evals[k, 0] is stored
    assert evaluation_tuples(recorder) == evaluation_tuples(straight)
    assert sorted(recorder.records) == list(range(episodes))


def test_resume_rejects_a_different_recorded_design():
    from moghs.search import ResumeError
    _, recorder, _ = run_fresh(settings_for("random"), stop_after=2)
    ev = recorder.evals[1, 0]
    recorder.evals[2, 0] = dataclasses.replace(ev, episode=2, key="not-the-proposed-design")
    with pytest.raises(ResumeError, match="episode 2"):
        run_fresh(settings_for("random"), recorder=recorder)


# ------------------------------------------------------------------ design phase

def _instrument(algo):
    """Log events of MOGHS's design phase: E = a rollout's state examined, S = network
    call, T = transition, F = failed rollout."""
    events = []
    net = algo.learner.net
    predict = net.predict

    def counted_predict(designs, weights, *a, **kw):
        events.append(("S", len(designs)))
        return predict(designs, weights, *a, **kw)

    net.predict = counted_predict
    make_hooks = algo._hooks

    def hooks():
        h = make_hooks()
        on_expand, on_transition, on_fail = h.on_expand, h.on_transition, h.on_fail

        def e(key, kids):
            events.append(("E", len(kids)))
            on_expand(key, kids)

        def t(parent, child, depth):
            events.append(("T", depth))
            on_transition(parent, child, depth)

        def f(key, reason):
            events.append(("F", reason))
            on_fail(key, reason)

        return dataclasses.replace(h, on_expand=e, on_transition=t, on_fail=f)

    algo._hooks = hooks
    return events


def _iterations(events):
    """Split the event log into lockstep steps (examine all, score once, move all)."""
    steps, current, phase = [], [], 1
    for ev in events:
        if ev[0] == "E" and phase == 3:
            steps.append(current)
            current, phase = [], 1
        if ev[0] == "S":
            phase = 2
        elif ev[0] == "T":
            phase = 3
        current.append(ev)
    steps.append(current)
    return steps


def _moghs_k4(eps, episodes=3):
    # K = 4 in every episode (eps_sample = 0), rule choices greedy with probability 1 - eps
    s = settings_for("moghs", episodes=episodes, eps_sample_start=0.0, eps_sample_end=0.0,
                     eps_start=eps, eps_end=eps)
    algo, evaluator = build(s)
    return algo, evaluator


def test_lockstep_design_phase_one_network_call_per_step():
    algo, evaluator = _moghs_k4(eps=0.3)
    events = _instrument(algo)
    recorder = MemoryRecorder()
    run_search(algo, evaluator, recorder, stop_after=1)  # episode 0: untrained network
    assert recorder.infos[0]["num_samples"] == 4
    events.clear()
    run_search(algo, evaluator, recorder, stop_after=1)  # episode 1, K = 4
    assert recorder.infos[1]["num_samples"] == 4
    rollout_events, final = events[:-1], events[-1]
    assert final == ("S", 4), "the candidates are scored in one call at the end"
    steps = _iterations(rollout_events)
    calls = [ev for ev in rollout_events if ev[0] == "S"]
    moves = [ev for ev in rollout_events if ev[0] == "T"]
    assert calls, "a greedy step should call the network"
    for step in steps:
        assert sum(1 for ev in step if ev[0] == "S") <= 1, f"more than one network call in {step}"
    # the first step (the initial state: only make_robot applies) is forced: no call
    assert steps[0][0][0] == "E" and all(ev[0] != "S" for ev in steps[0])
    assert all(n == 1 for kind, n in steps[0] if kind == "E")
    for step in steps:
        examined = [n for kind, n in step if kind == "E"]
        scored = [n for kind, n in step if kind == "S"]
        if all(n == 1 for n in examined):
            assert not scored, f"a step where every rollout was forced called the network: {step}"
        if scored:  # one batch: at most the children of the states examined in this step
            assert scored[0] <= sum(examined)
    # four rollouts advanced together: fewer calls than moves
    assert len(calls) < len(moves)
    assert any(sum(1 for kind, _ in step if kind == "T") > 1 and
               any(kind == "S" for kind, _ in step) for step in steps)


def test_random_rule_choices_make_no_network_calls():
    """eps = 1: every step is a random choice (or forced): the only call is the final
    scoring of the K candidates."""
    algo, evaluator = _moghs_k4(eps=1.0)
    events = _instrument(algo)
    recorder = MemoryRecorder()
    run_search(algo, evaluator, recorder, stop_after=2)
    calls = [ev for ev in events if ev[0] == "S"]
    assert calls == [("S", 4), ("S", 4)]


def test_lockstep_batches_are_deduplicated_and_cached():
    """Within one design phase a state is scored at most once, however many rollouts
    reach it (the network is frozen during the phase)."""
    from moghs.search.algorithms.rollouts import lockstep_rollouts
    space = DesignSpace(load_grammar("terrestrial"))
    scored = []

    def score(keys):
        scored.append(list(keys))
        return np.array([int(k[:8], 16) % 997 for k in keys], dtype=float)

    rng = np.random.default_rng(0)
    cands = lockstep_rollouts(space, rng, 6, DEPTH, 0.2, score, 1000)
    assert len(cands) == 6
    flat = [k for batch in scored for k in batch]
    assert len(flat) == len(set(flat))
    for c in cands:
        assert space.is_valid_design(c.key)
        assert c.path[0] == space.initial and c.path[-1] == c.key
        assert len(c.path) == len(c.rules) + 1 <= DEPTH + 1
        assert design_key(space.grammar.derive(c.rules)) == c.key


def test_an_episode_memo_changes_nothing_but_the_work():
    """Calls that share an EpisodeMemo and a score cache draw the same designs as
    independent calls, and apply no rule to a graph twice."""
    from moghs.search.algorithms import rollouts as ro
    space = DesignSpace(load_grammar("terrestrial"))

    def score(keys):
        return np.array([int(k[:8], 16) % 997 for k in keys], dtype=float)

    def run(shared):
        rng = np.random.default_rng(3)
        memo, values = (ro.EpisodeMemo(), {}) if shared else (None, None)
        out = []
        for _ in range(3):
            out += ro.lockstep_rollouts(space, rng, 4, DEPTH, 0.3, score, 1000, memo=memo,
                                        values=values)
        return [c.rules for c in out], memo

    plain, _ = run(False)
    calls = []
    original = space.children
    space.children = lambda g, rules, key=None: calls.append(id(g)) or original(g, rules, key)
    shared, memo = run(True)
    assert shared == plain
    assert len(calls) == len(set(calls)) == len(memo.expanded)


def test_lockstep_greedy_takes_the_best_scored_child():
    """eps = 0, K = 1: every non-forced step takes the child of highest score (lowest rule
    on ties) among the children that can still be completed within the depth."""
    from moghs.search.algorithms.rollouts import lockstep_rollouts
    space = DesignSpace(load_grammar("terrestrial"))
    values = {}

    def score(keys):
        out = []
        for k in keys:
            values.setdefault(k, float(int(k[:6], 16) % 5))  # many ties
            out.append(values[k])
        return np.array(out)

    [cand] = lockstep_rollouts(space, np.random.default_rng(1), 1, DEPTH, 0.0, score, 1000)
    g = space.initial_graph
    for i, rule in enumerate(cand.rules):
        kids = space.children(g, tuple(cand.rules[:i]))
        left = DEPTH - i - 1
        ok = {a: c for a, c in kids.items() if space.steps_to_complete(c[0]) <= left}
        if len(ok) > 1:
            best = max(values[c[0]] for c in ok.values())
            assert rule == min(a for a, c in ok.items() if values[c[0]] == best)
        else:
            assert list(ok) == [rule]
        g = kids[rule][1]


# ------------------------------------------------------------------ configuration errors

def test_ghs_needs_one_objective_unless_weighted():
    space = DesignSpace(load_grammar("terrestrial"))
    with pytest.raises(ValueError, match="one objective"):
        GHS(GHSConfig(torch_threads=1), ("a", "b"), space)
    GHS(GHSConfig(weight=(0.5, 0.5), torch_threads=1), ("a", "b"), space)  # fine
    GHS(GHSConfig(torch_threads=1), ("a",), space)  # fine
    with pytest.raises(ValueError, match="weight vector"):
        GHS(GHSConfig(weight=(1.0, 2.0, 3.0), torch_threads=1), ("a", "b"), space)
    with pytest.raises(ConfigError, match="one objective"):
        SearchSettings("ghs", ["a", "b"], evaluator="mock").validate()
    SearchSettings("ghs", ["a", "b"], evaluator="mock", algo_overrides={"weight": "0.3,0.7"}).validate()
    with pytest.raises(ConfigError, match="3 entries"):
        SearchSettings("ghs", ["a", "b"], evaluator="mock",
                       algo_overrides={"weight": "1,2,3"}).validate()


def test_weighted_ghs_learns_the_weighted_sum():
    s = SearchSettings("ghs", ["a", "b"], episodes=2, evaluator="mock",
                       algo_overrides=dict(NET, weight="0.25,0.75"))
    algo, recorder, _ = run_fresh(s)
    for e in recorder.evaluations():
        r = recorder.records[e.episode]["reward"]
        assert r == pytest.approx(0.25 * e.outcome.rewards[0] + 0.75 * e.outcome.rewards[1])
        for key in recorder.records[e.episode]["path"]:
            assert algo.v_hat[key] >= r


# ------------------------------------------------------------------ objective scales

def test_objective_scales_are_checked_before_a_run_exists():
    with pytest.raises(ConfigError, match="3 entries but there are 2 objectives"):
        SearchSettings("moghs", ["a", "b"], evaluator="mock",
                       algo_overrides={"objective_scales": "1,2,3"}).validate()
    with pytest.raises(ConfigError, match="objective_scales"):
        SearchSettings("dweights", ["a", "b"], evaluator="mock",
                       algo_overrides={"objective_scales": "1,0"}).validate()
    with pytest.raises(ConfigError, match="unknown field 'objective_scales'"):  # nothing to scale
        SearchSettings("random", ["a", "b"], evaluator="mock",
                       algo_overrides={"objective_scales": "1,2"}).validate()


def test_weighted_ghs_sums_the_scaled_objectives():
    s = SearchSettings("ghs", ["a", "b"], episodes=2, evaluator="mock",
                       algo_overrides=dict(NET, weight="0.25,0.75", objective_scales="2,0.5"))
    _, recorder, _ = run_fresh(s)
    for e in recorder.evaluations():
        a, b = e.outcome.rewards
        assert recorder.records[e.episode]["reward"] == pytest.approx(0.25 * a / 2 + 0.75 * b / 0.5)


def test_dweights_sub_runs_take_the_scales():
    algo, _ = build(settings_for("dweights", objective_scales="1,10"))
    assert algo._sub_run(3).config.objective_scales == (1.0, 10.0)


def test_moghs_targets_maximise_the_scaled_sum():
    """With objective b counted in units of 1000, each of these preferences targets the
    front's best-a design, where raw rewards have the b-heavy one target another."""
    scales = np.array([1.0, 1000.0])
    algo, recorder, _ = run_fresh(settings_for("moghs", episodes=6, objective_scales="1,1000"))
    scaled: dict = {}  # the DAG holds each design's best scaled vector
    for e in recorder.evaluations():
        v = np.asarray(e.outcome.vector(-2.0)) / scales
        scaled[e.key] = np.maximum(scaled.get(e.key, v), v)
    for key, v in scaled.items():
        np.testing.assert_allclose(algo.dag.nodes[key].r_eval, v)
    root = algo.dag.root
    raw_front = algo.dag.front(root) * scales
    assert len(raw_front) >= 2  # the mock's objectives conflict
    weights = np.array([[0.9, 0.1], [0.5, 0.5], [0.1, 0.9]])
    got = algo.dag.targets([root], weights)[0] * scales
    for w, target in zip(weights, got):
        np.testing.assert_allclose(target, raw_front[np.argmax(raw_front @ (w / scales))])
        np.testing.assert_allclose(target, raw_front[np.argmax(raw_front[:, 0])])
    assert not np.allclose(raw_front[np.argmax(raw_front @ weights[2])], got[2])  # raw: another


def test_moghs_records_predictions_in_the_rewards_units():
    from moghs.search.algorithms.learning import encodings
    algo, _ = build(settings_for("moghs", objective_scales="1,1000"))
    (proposal,) = algo.propose_batch(0)
    w = np.asarray(proposal.info["weight"], dtype=np.float32)
    net = algo.learner.net
    net.eval()
    v = net.predict(encodings(algo.space, algo.encoder, [proposal.request.key]), w)[0]
    np.testing.assert_allclose(proposal.info["predicted"], v * [1.0, 1000.0], rtol=1e-6)


def test_dweights_runs_on_a_simplex_lattice_for_three_objectives():
    space = DesignSpace(load_grammar("terrestrial"))
    algo = DiscreteWeights(DWeightsConfig(torch_threads=1, episodes=42), ("a", "b", "c"), space)
    assert len(algo.grid) == 21 and np.allclose(algo.grid.sum(axis=1), 1.0)
    assert sum(algo.budget) == 42
    coarse = DiscreteWeights(DWeightsConfig(torch_threads=1, episodes=12, grid_steps=2),
                             ("a", "b", "c"), space)
    assert coarse.grid.tolist() == [[0, 0, 1], [0, .5, .5], [0, 1, 0], [.5, 0, .5], [.5, .5, 0],
                                    [1, 0, 0]]
    assert coarse.budget == [2] * 6
    with pytest.raises(ConfigError, match="2 to 6 objectives, got 1"):
        SearchSettings("dweights", ["a"], evaluator="mock").validate()


def test_algorithms_refuse_a_weight_they_would_ignore():
    for algo in ("moghs", "dweights"):
        with pytest.raises(ConfigError, match="'weight'"):
            SearchSettings(algo, ["a", "b"], evaluator="mock",
                           algo_overrides={"weight": "0.5,0.5"}).validate()


def test_dweights_sub_runs_follow_the_grid_and_budget():
    space = DesignSpace(load_grammar("terrestrial"))
    algo = DiscreteWeights(DWeightsConfig(torch_threads=1), ("a", "b"), space)
    assert algo.budget == [182] * 9 + [181] * 2
    assert algo._locate(0) == (0, 0)
    assert algo._locate(181) == (0, 181)
    assert algo._locate(182) == (1, 0)
    assert algo._locate(1999) == (10, 180)
    sub = algo._sub_run(3)
    assert sub.config.episodes == 182
    assert sub.config.weight == pytest.approx((0.3, 0.7))
    # each sub-run's epsilon decays over its own budget (spec §5.2)
    assert schedules(sub.config, 181)[0] == pytest.approx(0.1 + 0.9 * np.exp(-181 / (182 * 0.3)))
    recorder, _ = straight_run("dweights")
    subs = [recorder.records[e]["sub_run"] for e in sorted(recorder.records)]
    assert subs == [0, 0] + list(range(1, 11))
    weights = [recorder.infos[e]["weight"] for e in sorted(recorder.infos)]
    assert weights[0] == [0.0, 1.0] and weights[-1] == [1.0, 0.0]


def test_moghs_config_validation():
    with pytest.raises(ConfigError):
        MOGHSConfig(num_weights=0)
    with pytest.raises(ConfigError):
        MOGHSConfig(weight_norm="l3")
    with pytest.raises(ConfigError):
        SearchSettings("moghs", ["a", "b"], evaluator="mock", algo_overrides={"nope": 1}).validate()


# ------------------------------------------------------------------ MOGHS learning

def test_moghs_learning_step_shapes():
    s = settings_for("moghs", episodes=4)
    algo, evaluator = build(s)
    calls = []
    net = algo.learner.net
    loss_grid = net.loss_grid
    targets = algo.dag.targets

    def spy_targets(keys, weights):
        out = targets(keys, weights)
        fronts = [{tuple(r) for r in algo.dag.front(k)} for k in keys]
        calls.append(("targets", list(keys), np.array(weights), out, fronts))
        return out

    def spy_loss(designs, weights, t):
        calls.append(("loss", len(designs), tuple(np.shape(weights)), tuple(np.shape(t))))
        return loss_grid(designs, weights, t)

    algo.dag.targets = spy_targets
    net.loss_grid = spy_loss
    recorder = MemoryRecorder()
    run_search(algo, evaluator, recorder)
    m, n_w, batch = 2, 3, 8
    assert len(calls) == 2 * 2 * 4  # opt_iter steps per episode, both spies
    # a learning phase looks up all its steps' targets, then takes the steps, in step order
    looked_up = [c for c in calls if c[0] == "targets"]
    stepped = [c for c in calls if c[0] == "loss"]
    assert len(looked_up) == len(stepped)
    for (_, keys, weights, out, fronts), (_, n, wshape, tshape) in zip(looked_up, stepped):
        assert n == len(keys) <= batch
        assert len(set(keys)) == len(keys)  # sampled without replacement
        assert wshape == (n_w, m) and weights.shape == (n_w, m)
        assert tshape == (n, n_w, m) and out.shape == (n, n_w, m)
        assert all(algo.dag.front(k) is not None and not algo.dag.is_invalid(k) for k in keys)
        np.testing.assert_allclose(weights.sum(axis=1), 1.0)  # L1 weights
        # each target is a vector of its state's front (at the time of the step)
        for i in range(n):
            for j in range(n_w):
                assert tuple(out[i, j]) in fronts[i]
    # the pool grows past the batch size, so the last batches are full
    assert len(algo.dag.pool) > batch
    assert calls[-1][1] == batch
    losses = [recorder.records[e]["loss"] for e in range(4)]
    assert all(np.isfinite(l) for l in losses)


def test_moghs_records_every_rollout_transition():
    recorder, _ = straight_run("moghs")
    algo, _ = build(settings_for("moghs"))
    for e, record in sorted(recorder.records.items()):
        algo.replay(e, record)
    dag = algo.dag
    root_front = dag.front(dag.root)
    for ev in recorder.evaluations():
        # the evaluated design is in the DAG, and its value reached the initial state
        vec = ev.outcome.vector(-2.0)
        assert dag.front(ev.key) is not None
        assert any((row >= vec).all() for row in dag.front(ev.key))
        assert any((row >= vec).all() for row in root_front)
        # every prefix of its rule sequence is a state with a front
        g = algo.space.grammar.initial()
        for rule in ev.rules:
            g = algo.space.grammar.apply(g, rule)
            assert dag.front(design_key(g)) is not None


def test_torch_wait_policy_is_set_before_torch_loads():
    """moghs.heuristic sets OMP_WAIT_POLICY=PASSIVE because busy-waiting OpenMP threads slow
    a learning step down some 40x when another process holds a core; that only works if it
    happens before torch is imported. Importing the search package must not load torch first."""
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    code = ("import os, sys\n"
            "import moghs.search\n"
            "print('torch' in sys.modules, os.environ.get('OMP_WAIT_POLICY'))\n")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    torch_loaded, policy = out.stdout.split()
    if torch_loaded == "True":
        assert policy == "PASSIVE", ("importing moghs.search loads torch before "
                                     "moghs.heuristic sets OMP_WAIT_POLICY")


def test_ghs_v_hat_is_max_reward_along_sampled_paths():
    """§9.3 (GHS): V-hat(s) = the max reward of the evaluations whose sampled path went
    through s; the pool holds each such state once, in order of first visit."""
    s = settings_for("ghs", episodes=6)
    algo, recorder, _ = run_fresh(s)
    expected, order = {}, []
    for e in sorted(recorder.records):
        rec = recorder.records[e]
        assert rec["reward"] == recorder.evals[e, 0].outcome.rewards[0]
        assert rec["path"][-1] == recorder.evals[e, 0].key
        for key in rec["path"]:
            if key not in expected:
                order.append(key)
            expected[key] = max(expected.get(key, -np.inf), rec["reward"])
    assert algo.v_hat == expected
    assert algo.pool == order
    # and a resumed algorithm rebuilds the same table from the records
    fresh, _ = build(s)
    for e, rec in sorted(recorder.records.items()):
        fresh.replay(e, rec)
    assert fresh.v_hat == expected and fresh.pool == order
