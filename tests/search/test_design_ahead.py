"""Designing the next episode beside this one's evaluation (MOGHS ``design_ahead``;
src/moghs/search/run.py and ``LearningAlgorithm.start_design_ahead``).

The contract: episode e + 1's batch is designed in a thread while e's is evaluated, and e
is observed only once that design is done, so e + 1 never sees e's results or learning;
the checkpoint of e holds e + 1's batch. A run is therefore a function of its seed,
whatever the thread's timing, and a stopped or killed run resumes exactly.
"""

from __future__ import annotations

import threading

import pytest

from moghs.config import ConfigError, with_overrides
from moghs.search import MemoryRecorder, build, run_search
from moghs.search.config import MOGHSConfig

from conftest import killed_inside_a_batch
from test_batch import B, comparable, evaluated, run_fresh, settings_for  # (this folder is on sys.path)

EPISODES = 4  # settings_for("moghs") runs 4 episodes of B = 4


def ahead(**extra):
    return settings_for("moghs", design_ahead=True, **extra)


@pytest.fixture(scope="module")
def straight_ahead():
    return run_fresh(ahead())[1]


def test_a_run_that_designs_ahead_is_a_function_of_its_seed(straight_ahead):
    _, again = run_fresh(ahead())
    assert len(evaluated(again)) == EPISODES * B
    assert evaluated(again) == evaluated(straight_ahead)
    assert comparable(again.records) == comparable(straight_ahead.records)


def test_the_first_episode_is_designed_as_without_it(straight_ahead):
    _, plain = run_fresh(settings_for("moghs"))
    first = [e for e in evaluated(plain) if e[0] == 0]
    assert [e for e in evaluated(straight_ahead) if e[0] == 0] == first
    assert evaluated(straight_ahead) != evaluated(plain)  # a different search after it


def test_each_episode_is_designed_before_the_one_before_is_observed():
    algo, evaluator = build(ahead())
    calls = []
    design, observe = algo.design_batch, algo.observe_batch

    def spy_design(episode):
        calls.append(("design", episode, threading.current_thread().name))
        return design(episode)

    def spy_observe(episode, proposals, outcomes):
        calls.append(("observe", episode, threading.current_thread().name))
        return observe(episode, proposals, outcomes)

    algo.design_batch, algo.observe_batch = spy_design, spy_observe
    recorder = MemoryRecorder()
    try:
        run_search(algo, evaluator, recorder)
    finally:
        evaluator.close()
    main = threading.main_thread().name
    expected = [("design", 0, main), ("design", 1, "moghs-design"), ("observe", 0, main),
                ("design", 2, "moghs-design"), ("observe", 1, main),
                ("design", 3, "moghs-design"), ("observe", 2, main), ("observe", 3, main)]
    assert calls == expected
    # the thread's seconds are recorded beside what the driver waited for
    assert [("design_ahead" in recorder.timings[e]) for e in range(EPISODES)] == [
        True, True, True, False]
    assert all(recorder.timings[e]["design_ahead"] >= 0 for e in range(EPISODES - 1))


_straight: dict = {}


def straight_for(overlap: bool):
    if overlap not in _straight:
        _straight[overlap] = run_fresh(ahead(overlap_learning=overlap))[1]
    return _straight[overlap]


@pytest.mark.parametrize("overlap", [False, True], ids=["alone", "with overlap_learning"])
def test_stopping_between_episodes_resumes_to_the_uninterrupted_run(overlap):
    settings = ahead(overlap_learning=overlap)
    straight = straight_for(overlap)
    recorder = MemoryRecorder()
    for _ in range(EPISODES - 1):  # one episode per call: a batch designed ahead at every stop
        run_fresh(settings, recorder=recorder, stop_after=1)
    run_fresh(settings, recorder=recorder)
    assert evaluated(recorder) == evaluated(straight)
    assert comparable(recorder.records) == comparable(straight.records)


def test_a_run_killed_inside_a_batch_resumes_to_the_uninterrupted_run(straight_ahead):
    recorder = killed_inside_a_batch(ahead())
    assert evaluated(recorder) == evaluated(straight_ahead)
    assert comparable(recorder.records) == comparable(straight_ahead.records)


def test_the_checkpoint_holds_the_batch_designed_ahead(straight_ahead):
    recorder = MemoryRecorder()
    run_fresh(ahead(), recorder=recorder, stop_after=1)
    from moghs.search import checkpoint as ckpt
    episode, blob = recorder.checkpoint
    held = ckpt.decode(blob)["ahead"]
    assert episode == 0 and held["episode"] == 1
    assert [p["key"] for p in held["proposals"]] == [
        e[2] for e in evaluated(straight_ahead) if e[0] == 1]


def test_an_error_in_the_design_thread_stops_the_search_with_it():
    algo, evaluator = build(ahead())
    design = algo.design_batch

    def broken(episode):
        if episode == 2:
            raise RuntimeError("design went wrong")
        return design(episode)

    algo.design_batch = broken
    recorder = MemoryRecorder()
    with pytest.raises(RuntimeError, match="design went wrong"):
        run_search(algo, evaluator, recorder)
    evaluator.close()
    assert sorted(recorder.records) == [0]  # episode 1 evaluated, not observed
    assert not [t for t in threading.enumerate() if t.name == "moghs-design"]


def test_no_design_thread_outlives_a_search_that_fails_in_its_evaluation():
    algo, evaluator = build(ahead())

    class Failing:
        def __init__(self, inner):
            self.inner, self.calls = inner, 0

        def evaluate(self, request):
            raise AssertionError("unused")

        def evaluate_many(self, requests, on_outcome=None):
            self.calls += 1
            if self.calls == 2:
                raise RuntimeError("evaluation went wrong")
            return self.inner.evaluate_many(requests, on_outcome)

    with pytest.raises(RuntimeError, match="evaluation went wrong"):
        run_search(algo, Failing(evaluator), MemoryRecorder())
    evaluator.close()
    assert not [t for t in threading.enumerate() if t.name == "moghs-design"]


def test_design_ahead_is_a_switch_that_does_not_fork_from_its_thread():
    assert with_overrides(MOGHSConfig(), {"design_ahead": "true"}).design_ahead is True
    with pytest.raises(ConfigError, match="design_ahead"):
        MOGHSConfig(design_ahead=1)
    with pytest.raises(ConfigError, match="design_ahead.*design_workers"):
        MOGHSConfig(batch=4, design_workers=2, design_ahead=True)
