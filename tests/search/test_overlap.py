"""Learning beside the next episode (MOGHS ``overlap_learning``; src/moghs/search/run.py and
``LearningAlgorithm.start_learning``).

The contract: episode e's learning runs in a thread while e + 1 designs and evaluates, and
the design phase of e + 1 asks the network as it was before that learning; so a run is
still a function of its seed, whatever the thread's timing, and resumes exactly.
"""

from __future__ import annotations

import threading

import pytest
import torch

from moghs.config import ConfigError, with_overrides
from moghs.search import MemoryRecorder, build, run_search
from moghs.search.config import MOGHSConfig

from conftest import killed_inside_a_batch
from test_batch import B, comparable, evaluated, run_fresh, settings_for  # (this folder is on sys.path)

EPISODES = 4  # settings_for("moghs") runs 4 episodes of B = 4


def overlapped(**extra):
    return settings_for("moghs", overlap_learning=True, **extra)


@pytest.fixture(scope="module")
def straight_overlapped():
    return run_fresh(overlapped())[1]


def test_an_overlapped_run_is_a_function_of_its_seed(straight_overlapped):
    _, again = run_fresh(overlapped())
    assert len(evaluated(again)) == EPISODES * B
    assert evaluated(again) == evaluated(straight_overlapped)
    assert comparable(again.records) == comparable(straight_overlapped.records)


def test_the_first_episode_is_the_one_without_overlap(straight_overlapped):
    _, plain = run_fresh(settings_for("moghs"))
    first = [e for e in evaluated(plain) if e[0] == 0]
    assert [e for e in evaluated(straight_overlapped) if e[0] == 0] == first


def test_stopping_between_episodes_resumes_to_the_uninterrupted_run(straight_overlapped):
    recorder = MemoryRecorder()
    for _ in range(EPISODES - 1):  # one episode per call: a learning pending at every stop
        run_fresh(overlapped(), recorder=recorder, stop_after=1)
    run_fresh(overlapped(), recorder=recorder)
    assert evaluated(recorder) == evaluated(straight_overlapped)
    assert comparable(recorder.records) == comparable(straight_overlapped.records)


def test_a_run_killed_inside_a_batch_resumes_to_the_uninterrupted_run(straight_overlapped):
    recorder = killed_inside_a_batch(overlapped())
    assert evaluated(recorder) == evaluated(straight_overlapped)
    assert comparable(recorder.records) == comparable(straight_overlapped.records)


def _weights(net):
    return torch.cat([p.detach().flatten().clone() for p in net.parameters()])


def test_the_design_phase_asks_the_network_from_before_the_running_learning():
    algo, evaluator = build(overlapped())
    asked, learnt, running = [], [_weights(algo.learner.net)], []
    propose, finish = algo.propose_batch, algo.finish_learning

    def spy_propose(episode):
        asked.append(_weights(algo.designer))
        running.append(getattr(algo, "_learning", None) is not None)
        return propose(episode)

    def spy_finish():
        pending = getattr(algo, "_learning", None) is not None
        loss = finish()
        if pending:
            learnt.append(_weights(algo.learner.net))
        return loss

    algo.propose_batch, algo.finish_learning = spy_propose, spy_finish
    try:
        run_search(algo, evaluator, MemoryRecorder())
    finally:
        evaluator.close()
    assert running == [False] + [True] * (EPISODES - 1)  # episode e >= 1 designs beside a learning
    # episode e asks the weights after learning e - 2 (the initial ones for e = 0 and 1)
    assert len(learnt) == EPISODES  # the initial weights, then after learning 0 .. E - 2
    for e, weights in enumerate(asked):
        assert torch.equal(weights, learnt[max(0, e - 1)])
    assert not torch.equal(learnt[0], learnt[-1])  # it did learn


def test_an_error_in_the_learning_thread_stops_the_search_with_it():
    algo, evaluator = build(overlapped())

    def broken(batches):
        raise RuntimeError("learning went wrong")

    algo.train = broken
    with pytest.raises(RuntimeError, match="learning went wrong"):
        run_search(algo, evaluator, MemoryRecorder())
    evaluator.close()
    assert not [t for t in threading.enumerate() if t.name == "moghs-learning"]


def test_no_learning_thread_outlives_a_search():
    run_fresh(overlapped(), stop_after=2)
    assert not [t for t in threading.enumerate() if t.name == "moghs-learning"]


def test_overlap_learning_is_a_switch_that_does_not_fork_beside_a_thread():
    assert with_overrides(MOGHSConfig(), {"overlap_learning": "true"}).overlap_learning is True
    with pytest.raises(ConfigError, match="overlap_learning"):
        MOGHSConfig(overlap_learning=1)
    with pytest.raises(ConfigError, match="overlap_learning.*design_workers"):
        MOGHSConfig(batch=4, design_workers=2, overlap_learning=True)


def test_the_designer_is_a_copy_of_the_weights_that_shares_the_encoder():
    algo, evaluator = build(overlapped())
    evaluator.close()
    designer = algo.designer
    assert designer is not algo.learner.net and designer.encoder is algo.learner.net.encoder
    assert torch.equal(_weights(designer), _weights(algo.learner.net))
    assert not any(p.requires_grad for p in designer.parameters())
