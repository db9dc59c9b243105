"""The real evaluator in a search: design, height and one planner task (``tiny`` preset).

A search scores a design by the same code path as ``moghs evaluate``
(``moghs.tasks.evaluate_design``), so each stored evaluation must be reproduced
exactly by calling it with the evaluation's rules and per-objective seeds.
"""

from __future__ import annotations

import math

from conftest import WorkerKiller, run_fresh
from moghs.control.config import planner_preset
from moghs.grammar import load_grammar
from moghs.robot.links import build_normalized_robot
from moghs.search import MemoryRecorder, SearchSettings, build, run_search
from moghs.tasks import evaluate_design

TASKS = ["design", "height", "flat"]


def test_a_search_with_the_real_evaluator_scores_as_evaluate_does():
    settings = SearchSettings(algo="random", tasks=TASKS, episodes=3, seed=4, preset="tiny",
                              workers=1)
    settings.validate()
    _, recorder = run_fresh(settings)
    evaluations = recorder.evaluations()
    assert len(evaluations) == 3
    grammar = load_grammar()
    for ev in evaluations:
        assert ev.outcome.valid, ev.outcome.reasons
        assert all(math.isfinite(r) for r in ev.outcome.rewards)
        assert ev.outcome.physics_steps > 0  # the planner and the passive episode ran
        again = evaluate_design(list(ev.rules), TASKS, grammar, seed=list(ev.seeds),
                                planner=planner_preset("tiny"), threads=1)
        assert [r.reward for r in again] == ev.outcome.rewards
        links = build_normalized_robot(grammar.derive(list(ev.rules))).links
        assert ev.outcome.rewards[0] == 10.0 / len(links)


def test_a_batch_scored_together_scores_as_evaluate_does():
    """``--batch 2``: the two designs' planner tasks share the worker pool at once (a thread
    per design), and each outcome is still exactly ``moghs evaluate``'s."""
    settings = SearchSettings(algo="random", tasks=TASKS, episodes=1, seed=4, preset="tiny",
                              workers=2, batch=2)
    settings.validate()
    algo, evaluator = build(settings)
    assert evaluator.executor.workers == 2  # two planner tasks of two designs on two workers
    recorder = MemoryRecorder()
    heard = []
    many = evaluator.evaluate_many

    def listening(requests, on_outcome=None):
        def hear(i, outcome):
            heard.append(i)
            on_outcome(i, outcome)
        return many(requests, hear)

    evaluator.evaluate_many = listening
    try:
        run_search(algo, evaluator, recorder)
    finally:
        evaluator.close()
    evaluations = recorder.evaluations()
    assert [(e.episode, e.slot) for e in evaluations] == [(0, 0), (0, 1)]
    assert sorted(heard) == [0, 1]  # each committed as it finished, in whatever order
    grammar = load_grammar()
    for ev in evaluations:
        assert ev.outcome.valid, ev.outcome.reasons
        again = evaluate_design(list(ev.rules), TASKS, grammar, seed=list(ev.seeds),
                                planner=planner_preset("tiny"), threads=1)
        assert [r.reward for r in again] == ev.outcome.rewards


def test_a_search_whose_worker_process_is_killed_mid_run_scores_as_one_left_alone():
    """SIGKILL one of the search's worker processes while it plans: the pool is replaced,
    the lost planner tasks run again, and the run records exactly the evaluations of a
    run that nothing disturbed."""
    settings = SearchSettings(algo="random", tasks=["design", "flat"], episodes=4, seed=2,
                              preset="tiny", workers=1)
    settings.validate()
    _, calm = run_fresh(settings)
    with WorkerKiller(delay=0.2) as killer:  # into its first planner task
        _, disturbed = run_fresh(settings)
    assert killer.killed, "no worker process was killed"
    assert [(e.episode, e.slot, e.key, e.rules, e.seeds, e.outcome.rewards)
            for e in disturbed.evaluations()] == \
        [(e.episode, e.slot, e.key, e.rules, e.seeds, e.outcome.rewards)
         for e in calm.evaluations()]
