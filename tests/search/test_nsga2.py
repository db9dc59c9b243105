"""NSGA-II/III over random-key rule sequences (search/algorithms/nsga2.py), on the mock evaluator.

The whole file takes about two minutes on two cores; most of it is the resume checks
(every resume replays the pymoo loop from the first episode) and the SIGKILL test.
"""

from __future__ import annotations

import json
import random

import numpy as np
import pytest

from moghs.config import ConfigError
from moghs.grammar import design_key
from moghs.search import (ALGORITHMS, MemoryRecorder, SearchError, SearchSettings, algorithm_class,
                          build, run_search)
from moghs.search.algorithms.nsga2 import NSGA2Config, NSGA2Search, das_dennis_partitions
# tests/search/sigkill.py: pytest puts this folder on the path
from sigkill import straight_and_killed


def settings(episodes=60, seed=0, tasks=("design", "height"), **overrides):
    return SearchSettings(algo="nsga2", tasks=list(tasks), episodes=episodes, seed=seed,
                          evaluator="mock", workers=1, algo_overrides=overrides)


class CountingEvaluator:
    def __init__(self, inner, perturb_global_rng=False):
        self.inner, self.objectives = inner, inner.objectives
        self.perturb = perturb_global_rng
        self.requests = []

    def evaluate(self, request):
        self.requests.append(request)
        if self.perturb:  # what any other code in the process may do to the global streams
            np.random.seed(len(self.requests))
            np.random.random(7)
            random.random()
        return self.inner.evaluate(request)

    def close(self):
        self.inner.close()


def run(s, recorder=None, stop_after=None, perturb=False):
    """A fresh algorithm (grammar and design space built anew) run on ``recorder``."""
    algo, evaluator = build(s)
    evaluator = CountingEvaluator(evaluator, perturb)
    recorder = recorder if recorder is not None else MemoryRecorder()
    try:
        run_search(algo, evaluator, recorder, stop_after=stop_after)
    finally:
        evaluator.close()
    return algo, recorder, evaluator


def evaluations(recorder):
    return [(e.episode, e.key, e.rules, e.seeds, tuple(e.outcome.rewards))
            for e in recorder.evaluations()]


# ------------------------------------------------------------------ registry, check, config

def test_registered_and_checks_objective_count():
    assert algorithm_class("nsga2") is NSGA2Search and "nsga2" in ALGORITHMS
    assert NSGA2Search.config_class is NSGA2Config
    config = NSGA2Config()
    for m in range(2, 7):
        NSGA2Search.check(config, tuple(f"o{i}" for i in range(m)))
    for m in (1, 7):
        with pytest.raises(ConfigError, match="2 to 6 objectives"):
            NSGA2Search.check(config, tuple(f"o{i}" for i in range(m)))
    # NSGA-III needs one reference direction per objective at least
    with pytest.raises(ConfigError, match="pop_size 4 < 5"):
        NSGA2Search.check(NSGA2Config(pop_size=4), ("a", "b", "c", "d", "e"))
    NSGA2Search.check(NSGA2Config(pop_size=4, variant="nsga2"), ("a", "b", "c", "d", "e"))
    with pytest.raises(ConfigError, match="2 to 6 objectives"):
        settings(tasks=("design",)).validate()


@pytest.mark.parametrize("field, value", [
    ("pop_size", 3), ("pop_size", 10_001), ("pop_size", True), ("pop_size", 40.0),
    ("pop_size", "40"),
    ("variant", "nsga4"), ("variant", None), ("depth", 0), ("max_tries", 0),
    ("invalid_reward", float("nan")),
])
def test_config_refuses_bad_values(field, value):
    with pytest.raises(ConfigError, match=field):
        NSGA2Config(**{field: value})


def test_settings_refuse_bad_and_foreign_fields():
    with pytest.raises(ConfigError, match="pop_size"):
        settings(pop_size="2").validate()
    with pytest.raises(ConfigError, match="unknown field 'num_samples'"):
        settings(num_samples=4).validate()
    assert settings(pop_size="12", variant="nsga3").algorithm_config() == NSGA2Config(
        episodes=60, pop_size=12, variant="nsga3")


def test_das_dennis_partitions_fill_the_population():
    from math import comb
    for m in range(2, 7):
        for pop in range(m, 120):
            p = das_dennis_partitions(m, pop)
            assert comb(p + m - 1, m - 1) <= pop < comb(p + m, m - 1)
    assert das_dennis_partitions(4, 40) == 4 and das_dennis_partitions(6, 40) == 2
    assert das_dennis_partitions(5, 4) == 0


# ------------------------------------------------------------------ the genotype

def test_every_genotype_decodes_to_an_applicable_derivation():
    algo, _ = build(settings())
    space, grammar, depth = algo.space, algo.space.grammar, algo.config.depth
    rng = np.random.default_rng(7)
    genotypes = [np.zeros(depth), np.ones(depth), np.full(depth, 0.5)]
    genotypes += [rng.random(depth) for _ in range(150)]
    # genes at the bounds, where pymoo's operators clip to
    genotypes += [rng.integers(0, 2, depth).astype(float) for _ in range(20)]
    valid = 0
    for x in genotypes:
        key, rules, path = algo.decode(x)
        assert 1 <= len(rules) <= depth and len(path) == len(rules) + 1
        g = space.initial_graph
        for i, rule in enumerate(rules):
            assert rule in grammar.applicable(g), f"rule {rule} at step {i} is not applicable"
            g = grammar.apply(g, rule)
            assert design_key(g) == path[i + 1]
            # never a child that provably cannot be completed in the depth left
            assert space.steps_to_complete(path[i + 1]) <= depth - (i + 1)
        assert design_key(grammar.derive(rules)) == key
        assert algo.decode(x) == (key, rules, path), "decoding is not a function of the genotype"
        valid += space.is_valid_design(key)
    assert valid > len(genotypes) // 2
    # decoding the same genotype in a fresh space (no cached options) gives the same design
    other, _ = build(settings())
    assert [other.decode(x)[1] for x in genotypes[::-1]][::-1] == \
        [algo.decode(x)[1] for x in genotypes]


# ------------------------------------------------------------------ lookups and fitness

def test_repeats_are_looked_up_and_invalid_designs_use_no_episode():
    algo, recorder, evaluator = run(settings(episodes=120))
    keys = [r.key for r in evaluator.requests]
    assert len(keys) == 120 == len(set(keys)), "a design was evaluated twice"
    assert all(algo.space.is_valid_design(k) for k in keys)
    assert algo.counts["lookups"] > 0 and algo.counts["invalid"] > 0
    assert algo._generation >= 3  # several tells happened
    # pymoo's survivors carry minus the stored vector (looked up) or the invalid score
    stored = {e.key: e.outcome.vector(-2.0) for e in recorder.evaluations()}
    pop = algo._ga.pop
    for x, f in zip(pop.get("X"), pop.get("F")):
        key = algo.decode(x)[0]
        expected = stored[key] if key in stored else np.full(2, 2.0)
        assert np.array_equal(f, -expected)
    for ep, record in recorder.records.items():
        assert record["vector"] == list(stored[record["key"]])
    info, record = recorder.infos[119], recorder.records[119]
    assert info["variant"] == "nsga2"
    assert (info["generation"], info["index"]) == (record["generation"], record["index"])
    json.dumps(recorder.infos)
    progress = algo.progress()
    assert progress["generation"] == algo._generation and progress["evaluated"] == 120
    assert all(isinstance(v, int) for v in progress.values())


def test_a_space_with_no_new_valid_design_fails_instead_of_looping():
    # depth 1: nothing completes; depth 4: exactly one valid design, then only repeats
    with pytest.raises(SearchError, match="25 genotypes in a row"):
        run(settings(episodes=5, depth=1, max_tries=25))
    recorder = MemoryRecorder()
    with pytest.raises(SearchError, match="30 genotypes in a row .*already evaluated"):
        run(settings(episodes=5, depth=4, max_tries=30), recorder)
    assert len(recorder.evals) == 1


# ------------------------------------------------------------------ determinism and resume

def test_same_seed_same_run_other_seed_another_and_global_rngs_play_no_part():
    a = evaluations(run(settings(episodes=70, seed=5))[1])
    np.random.seed(99)
    before = np.random.get_state()[1].copy()
    b = evaluations(run(settings(episodes=70, seed=5), perturb=False)[1])
    assert np.array_equal(np.random.get_state()[1], before), "the run moved numpy's global state"
    c = evaluations(run(settings(episodes=70, seed=5), perturb=True)[1])
    d = evaluations(run(settings(episodes=70, seed=6))[1])
    assert a == b == c
    assert [e[1] for e in a] != [e[1] for e in d]


@pytest.mark.parametrize("seed, pop_size, stops", [
    (0, 40, [1, 39, 40, 17]),  # an episode budget of 100 in four sittings
    (3, 8, [13, 6, 30, 2]),  # small generations: many tells between stops
])
def test_stop_and_resume_gives_the_straight_run(seed, pop_size, stops):
    s = settings(episodes=100, seed=seed, pop_size=pop_size)
    straight = evaluations(run(s)[1])
    recorder = MemoryRecorder()
    done = 0
    for k in stops:
        run(s, recorder, stop_after=k)
        done += k
        assert len(recorder.evals) == done
    run(s, recorder)
    assert evaluations(recorder) == straight


def test_sigkilled_search_resumes_exactly(tmp_path):
    args = ["--algo", "nsga2", "--tasks", "design,height", "--mock", "--episodes", "60",
            "--workers", "1"]
    straight, killed, kills = straight_and_killed(args, tmp_path, [11, 27, 44])
    assert kills == 3
    assert len(straight) == 60 and killed == straight


# ------------------------------------------------------------------ four or more objectives

@pytest.mark.parametrize("m", [4, 6])
def test_nsga3_from_four_objectives(m):
    from pymoo.algorithms.moo.nsga3 import NSGA3
    tasks = tuple(f"o{i}" for i in range(m))
    s = settings(episodes=60, tasks=tasks, pop_size=24)
    algo, recorder, evaluator = run(s)
    assert algo.variant == "nsga3" and isinstance(algo._ga, NSGA3)
    assert len(algo._ga.ref_dirs) <= 24
    keys = [r.key for r in evaluator.requests]
    assert len(keys) == 60 == len(set(keys))
    assert all(len(e.outcome.rewards) == m for e in recorder.evaluations())
    assert {i["variant"] for i in recorder.infos.values()} == {"nsga3"}
    assert algo._generation >= 3
    resumed = MemoryRecorder()
    run(s, resumed, stop_after=31)
    run(s, resumed)
    assert evaluations(resumed) == evaluations(recorder)
    forced, _ = build(settings(tasks=tasks, variant="nsga2"))
    assert forced.variant == "nsga2" and not isinstance(forced._ga, NSGA3)


def test_nsga3_on_two_objectives_when_asked():
    from pymoo.algorithms.moo.nsga3 import NSGA3
    algo, recorder, evaluator = run(settings(episodes=20, variant="nsga3", pop_size=6))
    assert isinstance(algo._ga, NSGA3) and len(algo._ga.ref_dirs) == 6  # 5 partitions
    assert len({r.key for r in evaluator.requests}) == 20 and algo._generation >= 3


# ------------------------------------------------------------------ through the CLI

def test_compare_writes_an_nsga2_row(tmp_path, capsys):
    # --set pop_size reaches nsga2 only (compare gives each algorithm the fields it has);
    # torch_threads=1 would be refused: neither algorithm has the field
    from moghs.cli.main import main
    out = tmp_path / "exp"
    rc = main(["compare", "--combo", "design-height", "--mock", "--algos", "nsga2,random",
               "--episodes", "30", "--seeds", "1", "--out", str(out), "--quiet",
               "--set", "pop_size=10", "--workers", "1"])
    assert rc == 0, capsys.readouterr().err
    rows = [line for line in (out / "table.md").read_text().splitlines() if line.startswith("|")]
    assert any(r.split("|")[1].strip().strip("*") == "nsga2" for r in rows)
    assert any(r.split("|")[1].strip().strip("*") == "random" for r in rows)
