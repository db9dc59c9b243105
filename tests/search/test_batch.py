"""Batched episodes (``--batch B``): B distinct designs per episode, evaluated together,
learnt from once (src/moghs/search/run.py and each algorithm's ``propose_batch``).

Mock evaluator and tiny settings, as in test_algorithms.py. B = 1 is held to the loop
before batches by test_resume_exact.py's recorded fixture; here B = 4 is held to being
a deterministic function of the seed: the same run whether it was stopped and resumed
(between episodes or inside one, some slots committed and others not) and whatever
order the evaluator finished the slots in.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import pickle
import sqlite3
from pathlib import Path

import pytest

from conftest import run_fresh  # noqa: F401 (test_overlap takes it from here)
from moghs.config import ConfigError
from moghs.search import MemoryRecorder, SearchError, SearchSettings, build, run_search
from moghs.search.algorithms import Algorithm, Proposal, register_algorithm
from moghs.search.algorithms.base import ALGORITHMS
from moghs.search.config import GHSConfig, MOGHSConfig, RandomConfig
from moghs.search.evaluator import EvalRequest, Evaluator

DEPTH = 15
B = 4
NET = dict(num_samples=4, opt_iter=2, batch_size=8, depth=DEPTH, torch_threads=1)
ALGOS = {
    # name: (objectives, overrides, episodes)
    "random": (["a", "b"], dict(depth=DEPTH), 4),
    "ghs": (["a"], NET, 4),
    # 12 episodes: 11 sub-runs, the first with two episodes
    "dweights": (["a", "b"], NET, 12),
    "moghs": (["a", "b"], dict(NET, num_weights=3), 4),
}
# where the resume tests stop: between episodes at each point, and inside the batch after it
STOPS = {"random": (1, 3), "ghs": (1, 3), "dweights": (1, 2, 7), "moghs": (1, 3)}
COMMITTED_RANDOM = (Path(__file__).resolve().parents[2] / "results" / "design-height-2000" /
                    "runs" / "random-s0" / "run.sqlite")


def settings_for(algo, batch=B, seed=0, **extra):
    tasks, overrides, episodes = ALGOS[algo]
    return SearchSettings(algo=algo, tasks=list(tasks), episodes=episodes, seed=seed,
                          evaluator="mock", workers=1, batch=batch,
                          algo_overrides=dict(overrides, **extra))


@functools.lru_cache(maxsize=None)
def straight(algo):
    return run_fresh(settings_for(algo))[1]


def evaluated(recorder):
    return [(e.episode, e.slot, e.key, tuple(e.rules), tuple(e.seeds), tuple(e.outcome.rewards))
            for e in recorder.evaluations()]


def comparable(records):
    """Episode records up to the derivation a DAG log gives a state's first transition (the
    route by which this process met it; see test_algorithms._comparable)."""
    out = {}
    for e, rec in sorted(records.items()):
        rec = dict(rec)
        if "dag" in rec:
            rec["dag"] = [op[:4] if op[0] == "e" else op for op in rec["dag"]]
        out[e] = rec
    return pickle.dumps(out)


class Counting:
    """Counts the designs evaluated; has only ``evaluate``, so the loop falls back to the
    protocol's in-order ``evaluate_many``."""

    def __init__(self, inner):
        self.inner, self.objectives, self.requests = inner, inner.objectives, []

    def evaluate(self, request):
        self.requests.append(request)
        return self.inner.evaluate(request)

    def close(self):
        self.inner.close()


class Scrambled(Evaluator):
    """A pool that finishes a batch in another order (a fixed permutation of it) and
    reports each outcome as it finishes, as TaskEvaluator's threads do."""

    def __init__(self, inner, order):
        self.inner, self.objectives, self.order, self.reported = inner, inner.objectives, order, []

    def evaluate(self, request):
        return self.inner.evaluate(request)

    def evaluate_many(self, requests, on_outcome=None):
        out = [None] * len(requests)
        for i in self.order(len(requests)):
            out[i] = self.inner.evaluate(requests[i])
            self.reported.append(i)
            if on_outcome is not None:
                on_outcome(i, out[i])
        return out

    def close(self):
        self.inner.close()


# ------------------------------------------------------------------ what a batch is

@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_every_episode_evaluates_b_distinct_designs(algo):
    recorder = straight(algo)
    episodes = ALGOS[algo][2]
    evals = recorder.evaluations()
    assert len(evals) == episodes * B
    assert [(e.episode, e.slot) for e in evals] == [(e, s) for e in range(episodes) for s in range(B)]
    for e in range(episodes):
        keys = [ev.key for ev in evals if ev.episode == e]
        assert len(set(keys)) == B, f"episode {e}: {keys}"
        assert all(ev.outcome.valid for ev in evals if ev.episode == e)
    # one episode record (one learning step) per episode, covering the batch
    assert sorted(recorder.records) == list(range(episodes))
    for e, info in recorder.infos.items():
        assert len(info["slots"]) == B


@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_a_batched_run_is_a_function_of_its_seed(algo):
    _, again = run_fresh(settings_for(algo))
    assert evaluated(again) == evaluated(straight(algo))
    assert comparable(again.records) == comparable(straight(algo).records)
    _, other = run_fresh(settings_for(algo, seed=1))
    assert [k for _, _, k, *_ in evaluated(other)] != [k for _, _, k, *_ in evaluated(again)]


@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_the_archive_gets_every_design_of_every_batch(algo):
    from moghs.search.pareto import ParetoArchive
    recorder = straight(algo)
    algo_obj, evaluator = build(settings_for(algo))
    archive = run_search(algo_obj, evaluator, MemoryRecorder())
    want = ParetoArchive(len(ALGOS[algo][0]))
    for ev in recorder.evaluations():
        want.insert(ev.key, list(ev.rules), ev.outcome.vector(-2.0))
    assert sorted(archive.members()) == sorted(want.members())


def test_a_batch_of_one_is_the_loop_without_batches():
    """batch=1 given explicitly is the default run, record for record (the default run is
    held to the loop before batches by the recorded fixture)."""
    for algo in ("moghs", "ghs"):
        _, one = run_fresh(settings_for(algo, batch=1))
        assert all(e.slot == 0 for e in one.evaluations())
        assert all("slots" not in info for info in one.infos.values())
        assert all("slots" not in rec for rec in one.records.values())
        tasks, overrides, episodes = ALGOS[algo]
        _, default = run_fresh(SearchSettings(algo=algo, tasks=list(tasks), episodes=episodes,
                                              evaluator="mock", workers=1,
                                              algo_overrides=dict(overrides)))
        assert evaluated(one) == evaluated(default)
        assert comparable(one.records) == comparable(default.records)


@pytest.mark.parametrize("algo", ["random", "moghs"])
def test_slot_0_of_the_first_batch_is_the_first_design_of_b_1(algo):
    """Random draws and MOGHS's slot design phases start as B = 1 does (GHS's extra
    rollouts may find a better first design, so it is not held to this)."""
    first = evaluated(run_fresh(settings_for(algo, batch=1))[1])[0]
    assert evaluated(straight(algo))[0][2:] == first[2:]


def test_ghs_evaluates_its_best_predicted_candidates_best_first():
    recorder = straight("ghs")
    for e, info in recorder.infos.items():
        predicted = [slot["predicted"] for slot in info["slots"]]
        assert predicted == sorted(predicted, reverse=True), e
        assert all(slot["rollouts"] >= B for slot in info["slots"])


def test_ghs_rolls_out_more_when_its_candidates_are_too_few():
    """eps_sample = 1: one rollout per design phase, so the batch needs more."""
    _, recorder = run_fresh(settings_for("ghs", eps_sample_start=1.0, eps_sample_end=1.0))
    for e, info in recorder.infos.items():
        assert {s["num_samples"] for s in info["slots"]} == {1}
        assert info["slots"][0]["rollouts"] >= B
    assert len(recorder.evaluations()) == ALGOS["ghs"][2] * B


def test_moghs_samples_one_preference_per_slot():
    recorder = straight("moghs")
    for e, info in recorder.infos.items():
        weights = [tuple(slot["weight"]) for slot in info["slots"]]
        assert len(set(weights)) == B, e
        assert all(abs(sum(w) - 1.0) < 1e-5 for w in weights)


def test_dweights_gives_every_sub_run_b_designs_per_episode():
    recorder = straight("dweights")
    subs = [recorder.records[e]["sub_run"] for e in sorted(recorder.records)]
    assert subs == [0, 0] + list(range(1, 11))
    for e, info in recorder.infos.items():
        assert {slot["sub_run"] for slot in info["slots"]} == {subs[e]}
        assert len({tuple(slot["weight"]) for slot in info["slots"]}) == 1


def test_random_search_redraws_a_design_already_in_the_batch():
    """At depth 7 about nine draws in ten are one design (of 14), so nearly every batch
    meets a duplicate; each batch is still distinct."""
    s = SearchSettings(algo="random", tasks=["a"], episodes=6, evaluator="mock", batch=3,
                       algo_overrides={"depth": 7})
    _, recorder = run_fresh(s)
    evals = recorder.evaluations()
    assert len(evals) == 18
    for e in range(6):
        assert len({ev.key for ev in evals if ev.episode == e}) == 3
    # a batch larger than the designs there are is an error, not a loop
    with pytest.raises(SearchError, match=r"found 1\d distinct designs of the 20 asked for"):
        run_fresh(dataclasses.replace(s, batch=20, algo_overrides={"depth": 7, "max_tries": 300}))


# ------------------------------------------------------------------ resume

@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_stopping_between_batches_resumes_to_the_uninterrupted_run(algo):
    recorder, done = MemoryRecorder(), 0
    for stop in STOPS[algo]:
        run_fresh(settings_for(algo), recorder=recorder, stop_after=stop - done)
        done = stop
        assert len(recorder.evaluations()) == stop * B
    run_fresh(settings_for(algo), recorder=recorder)
    assert evaluated(recorder) == evaluated(straight(algo))
    assert comparable(recorder.records) == comparable(straight(algo).records)


@pytest.mark.parametrize("algo", sorted(ALGOS))
@pytest.mark.parametrize("kept", [(), (0,), (1, 3), (0, 1, 2)])
def test_a_run_killed_inside_a_batch_resumes_to_the_uninterrupted_run(algo, kept):
    """Killed with some slots of episode k committed and the others not: the resumed run
    reuses the committed ones, evaluates only the others, and ends as the straight run."""
    k = STOPS[algo][-1]
    recorder = MemoryRecorder()
    run_fresh(settings_for(algo), recorder=recorder, stop_after=k)
    checkpoint = recorder.checkpoint
    run_fresh(settings_for(algo), recorder=recorder, stop_after=1)  # episode k, all slots
    # the kill: the episode record, its checkpoint and the slots not in ``kept`` never landed
    del recorder.records[k], recorder.infos[k], recorder.timings[k]
    recorder.checkpoint = checkpoint
    for slot in range(B):
        if slot not in kept:
            del recorder.evals[k, slot]
    reused = {slot: recorder.evals[k, slot] for slot in kept}
    counting = []

    def wrap(ev):
        counting.append(Counting(ev))
        return counting[-1]

    run_fresh(settings_for(algo), recorder=recorder, wrap=wrap)
    episodes = ALGOS[algo][2]
    assert len(counting[0].requests) == (episodes - k) * B - len(kept)
    assert all(recorder.evals[k, slot] is ev for slot, ev in reused.items())
    assert evaluated(recorder) == evaluated(straight(algo))
    assert comparable(recorder.records) == comparable(straight(algo).records)


def test_a_resumed_batch_must_propose_the_recorded_designs():
    from moghs.search import ResumeError
    recorder = MemoryRecorder()
    run_fresh(settings_for("random"), recorder=recorder, stop_after=1)
    ev = recorder.evals[0, 2]
    recorder.evals[1, 2] = dataclasses.replace(ev, episode=1, key="not-the-proposed-design")
    with pytest.raises(ResumeError, match="episode 1: the recorded evaluation of slot 2"):
        run_fresh(settings_for("random"), recorder=recorder)
    # a slot beyond the batch (a run continued with another batch size)
    recorder = MemoryRecorder()
    run_fresh(settings_for("random"), recorder=recorder, stop_after=1)
    recorder.evals[1, B] = dataclasses.replace(ev, episode=1, slot=B)
    with pytest.raises(ResumeError, match=f"slot {B}"):
        run_fresh(settings_for("random"), recorder=recorder)


# ------------------------------------------------------------------ the evaluator seam

@pytest.mark.parametrize("algo", sorted(ALGOS))
@pytest.mark.parametrize("order", ["reversed", "odd-first"])
def test_the_order_a_pool_finishes_a_batch_in_changes_nothing(algo, order):
    orders = {"reversed": lambda n: list(range(n))[::-1],
              "odd-first": lambda n: list(range(1, n, 2)) + list(range(0, n, 2))}
    pools = []

    def wrap(ev):
        pools.append(Scrambled(ev, orders[order]))
        return pools[-1]

    _, recorder = run_fresh(settings_for(algo), wrap=wrap)
    assert pools[0].reported[:B] == orders[order](B)  # it did finish out of order
    assert evaluated(recorder) == evaluated(straight(algo))
    assert comparable(recorder.records) == comparable(straight(algo).records)


def test_evaluate_many_defaults_to_evaluate_in_order():
    from moghs.search.evaluator import MockEvaluator
    ev = MockEvaluator(("a", "b"))
    _, recorder = run_fresh(settings_for("random"))
    requests = [EvalRequest(e.key, e.rules, e.seeds) for e in recorder.evaluations()[:B]]
    heard = []
    outcomes = ev.evaluate_many(requests, lambda i, o: heard.append((i, o.rewards)))
    assert [o.rewards for o in outcomes] == [ev.evaluate(r).rewards for r in requests]
    assert heard == [(i, o.rewards) for i, o in enumerate(outcomes)]


def test_an_evaluator_that_loses_a_design_is_an_error():
    class Lossy(Scrambled):
        def evaluate_many(self, requests, on_outcome=None):
            return [self.inner.evaluate(r) for r in requests[:-1]]

    with pytest.raises(SearchError, match="3 outcomes for 4 designs"):
        run_fresh(settings_for("random"), wrap=lambda ev: Lossy(ev, None))


# ------------------------------------------------------------------ who takes batches

def test_nsga2_refuses_a_batch_in_its_own_check():
    from moghs.search.algorithms.nsga2 import NSGA2Config, NSGA2Search
    with pytest.raises(ConfigError, match="nsga2 takes no batch .*pop_size") as info:
        NSGA2Search.check(NSGA2Config(batch=2), ("a", "b"))
    assert "\n" not in str(info.value)
    NSGA2Search.check(NSGA2Config(batch=1), ("a", "b"))
    s = SearchSettings(algo="nsga2", tasks=["a", "b"], evaluator="mock", batch=2)
    with pytest.raises(ConfigError, match="nsga2 takes no batch"):
        s.validate()


@pytest.fixture
def one_design_algorithm():
    """An algorithm written before batches: propose and observe only."""
    @register_algorithm("one-at-a-time", "test: one random design per episode")
    class OneAtATime(Algorithm):
        config_class = RandomConfig

        def propose(self, episode):
            key, rules, path = self.random_design(self.config.depth, self.config.max_tries)
            return Proposal(EvalRequest(key, tuple(rules), self.draw_seeds()), {}, path)

        def observe(self, episode, proposal, outcome):
            return {}

    yield OneAtATime
    ALGORITHMS.pop("one-at-a-time")


def test_an_algorithm_without_batches_runs_at_b_1_and_refuses_more(one_design_algorithm):
    s = SearchSettings(algo="one-at-a-time", tasks=["a"], episodes=3, evaluator="mock",
                       algo_overrides={"depth": DEPTH})
    _, recorder = run_fresh(s)
    # its draws are random search's at B = 1: the same design phase, written the old way
    _, rnd = run_fresh(dataclasses.replace(s, algo="random"))
    assert evaluated(recorder) == evaluated(rnd)
    with pytest.raises(ConfigError, match="one-at-a-time proposes one design per episode"):
        dataclasses.replace(s, batch=2).validate()


def test_a_batch_that_repeats_a_design_is_refused(one_design_algorithm):
    class Repeats(one_design_algorithm):
        def propose_batch(self, episode):
            return [self.propose(episode)] * self.batch

    ALGORITHMS["repeats"] = Repeats
    try:
        s = SearchSettings(algo="repeats", tasks=["a"], episodes=2, evaluator="mock", batch=2,
                           algo_overrides={"depth": DEPTH})
        with pytest.raises(SearchError, match="proposed 2 designs \\(1 distinct\\) for a batch of 2"):
            run_fresh(s)
    finally:
        ALGORITHMS.pop("repeats")


# ------------------------------------------------------------------ settings

@pytest.mark.parametrize("value", [0, -1, True, 1.5, "2", None])
def test_a_batch_that_is_not_a_whole_number_from_1_is_refused(value):
    for cls in (RandomConfig, GHSConfig, MOGHSConfig):
        with pytest.raises(ConfigError, match="field 'batch' must be a whole number"):
            cls(batch=value)
    s = SearchSettings(algo="moghs", tasks=["a", "b"], evaluator="mock", batch=value)
    with pytest.raises(ConfigError, match="batch must be a whole number of designs per episode"):
        s.validate()


def test_the_batch_is_set_with_batch_not_with_set():
    s = SearchSettings(algo="moghs", tasks=["a", "b"], evaluator="mock",
                       algo_overrides={"batch": 2})
    with pytest.raises(ConfigError, match="set batch with --batch"):
        s.validate()


def test_settings_stored_before_batches_read_as_b_1():
    data = SearchSettings(algo="random", tasks=["a"], evaluator="mock").to_json()
    del data["batch"]
    s = SearchSettings.from_json(data)
    assert s.batch == 1 and s.algorithm_config().batch == 1


# ------------------------------------------------------------------ the committed random run

@pytest.mark.skipif(not COMMITTED_RANDOM.is_file(), reason="results/ is not in this checkout")
def test_random_search_at_b_1_proposes_the_committed_run_s_designs():
    """results/design-height-2000 random seed 0 was made with the loop before batches (run
    format 1). Random search's designs and planner seeds do not depend on the rewards, so
    the mock evaluator proposes them too: the first 300 must be the committed ones."""
    n = 300
    conn = sqlite3.connect(f"{COMMITTED_RANDOM.as_uri()}?mode=ro", uri=True)
    try:
        settings = json.loads(conn.execute("SELECT value FROM meta WHERE name='settings'").fetchone()[0])
        rows = conn.execute("SELECT episode, design_key, rules, seeds FROM evaluations "
                            "WHERE episode < ? ORDER BY episode", (n,)).fetchall()
    finally:
        conn.close()
    assert settings["algo"] == "random" and settings["seed"] == 0 and "batch" not in settings
    s = SearchSettings.from_json({**settings, "evaluator": "mock", "workers": 1})
    assert s.batch == 1
    _, recorder = run_fresh(s, stop_after=n)
    got = [(e.episode, e.key, list(e.rules), list(e.seeds)) for e in recorder.evaluations()]
    assert got == [(e, k, json.loads(r), json.loads(sd)) for e, k, r, sd in rows]


def test_records_are_json_as_stored():
    """A batch's records and infos survive the JSON round trip a store gives them."""
    recorder = straight("ghs")
    for e, rec in recorder.records.items():
        assert json.loads(json.dumps(rec)) == rec
        assert copy.deepcopy(recorder.infos[e]) == json.loads(json.dumps(recorder.infos[e]))
