"""The episode loop's handling of the garbage collector (moghs.search.run.LongLivedHeap).

A search freezes its long-lived structures out of the cyclic collector's way; these tests
check that this frees what it must, and that the process gets its collector back.
"""

from __future__ import annotations

import gc
import weakref

import pytest

from moghs.search import MemoryRecorder, SearchSettings, build, run_search
from moghs.search.evaluator import EvalOutcome, MockEvaluator
from moghs.search.run import LongLivedHeap


class _Cycle:
    def __init__(self):
        self.me = self


@pytest.fixture(autouse=True)
def _unfrozen():
    gc.unfreeze()
    threshold = gc.get_threshold()
    yield
    gc.unfreeze()
    gc.set_threshold(*threshold)


def test_settle_freezes_what_is_alive_and_release_gives_it_back():
    before = gc.get_threshold()
    heap = LongLivedHeap(every=10, young=before[0] + 1000)
    assert gc.get_threshold() == (before[0] + 1000, *before[1:])
    heap.settle()
    assert gc.get_freeze_count() > 0
    heap.release()
    assert gc.get_freeze_count() == 0
    assert gc.get_threshold() == before


def test_a_cycle_that_dies_after_being_frozen_is_freed_within_every_settles():
    heap = LongLivedHeap(every=3)
    obj = _Cycle()
    alive = weakref.ref(obj)
    heap.settle()  # call 1: obj is frozen
    del obj
    gc.collect()
    assert alive() is not None  # frozen objects are not collected ...
    heap.settle()  # call 2
    assert alive() is not None
    heap.settle()  # call 3: unfreeze and collect
    assert alive() is None  # ... until the periodic collection
    heap.release()


class _Failing(MockEvaluator):
    def __init__(self, objectives, after: int):
        super().__init__(objectives)
        self.left = after

    def evaluate(self, request) -> EvalOutcome:
        if self.left == 0:
            raise RuntimeError("evaluator failed")
        self.left -= 1
        return super().evaluate(request)


def _algo():
    settings = SearchSettings(algo="moghs", tasks=["design", "height"], episodes=4, seed=0,
                              evaluator="mock",
                              algo_overrides=dict(opt_iter=1, num_samples=2, torch_threads=1))
    algo, _ = build(settings)
    return algo, settings


def test_a_search_leaves_the_collector_as_it_found_it():
    algo, settings = _algo()
    before = gc.get_threshold()
    run_search(algo, MockEvaluator(settings.tasks), MemoryRecorder())
    assert gc.get_freeze_count() == 0
    assert gc.get_threshold() == before


def test_a_failing_search_leaves_the_collector_as_it_found_it():
    algo, settings = _algo()
    before = gc.get_threshold()
    with pytest.raises(RuntimeError, match="evaluator failed"):
        run_search(algo, _Failing(settings.tasks, after=2), MemoryRecorder())
    assert gc.get_freeze_count() == 0
    assert gc.get_threshold() == before
