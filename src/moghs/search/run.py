"""The episode loop, with the persistence contract that makes runs resumable.

Order inside episode e, and why:
1. ``propose_batch``: the episode's B distinct designs, slots 0..B-1
   (deterministic given the state restored from checkpoint e-1);
2. the evaluations, handed to the evaluator together (it may run them
   concurrently) and each committed the moment it finishes, keyed by
   (episode, slot); on resume a committed evaluation of e is reused, never
   repeated (and must be of the same design), and only the missing slots are
   evaluated;
3. ``observe_batch`` (bookkeeping, one learning step for the whole batch), the
   Pareto archive taking every design in slot order;
4. the episode record and checkpoint, committed together.
A run killed anywhere, mid-batch included, therefore resumes from checkpoint
e-1 or e, and with a checkpoint every episode it reproduces an uninterrupted run
exactly: nothing after step 1 depends on which slots finished first, how many
workers ran them, or which were evaluated before a kill. B = 1 is the loop as it
was before batches.

An algorithm that ``overlaps_learning`` (MOGHS's ``overlap_learning``) moves step 3's
learning after step 4: it starts once the checkpoint is written, in a thread, and the
next episode's observation waits for it (:func:`_episodes`).

Each episode record also carries, under ``SPACE_LOG``, the first derivation of
every design state the episode made known (:meth:`DesignSpace.take_log`):
the heuristic's features depend on a state's node order, so a resumed run must
know each state by the same route as the uninterrupted one.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import gc
import inspect
import json
import time
from typing import Callable, Iterable, Protocol

import numpy as np

from . import checkpoint as ckpt
from .algorithms.base import Algorithm, Proposal, SearchError
from .algorithms.learning import torch_threads
from .evaluator import EvalOutcome, Evaluator
from .pareto import ParetoArchive

SPACE_LOG = "_space"  # the record field of the design-space log (algorithms use no "_" fields)


class ResumeError(SearchError):
    """A resumed run diverged from its recorded history."""


@dataclasses.dataclass
class StoredEvaluation:
    episode: int
    key: str
    rules: tuple[int, ...]
    seeds: tuple[int, ...]
    outcome: EvalOutcome
    slot: int = 0  # the design's place in its episode's batch


class Recorder(Protocol):
    """Where a run's history lives (the SQLite run store implements this)."""

    def episode_evaluations(self, episode: int) -> list[StoredEvaluation]: ...

    def evaluations(self, upto: int | None = None) -> Iterable[StoredEvaluation]:
        """Every evaluation of the episodes up to ``upto``, by episode, then slot."""
        ...

    def record_evaluation(self, episode: int, slot: int, proposal: Proposal,
                          outcome: EvalOutcome) -> None: ...

    def record_episode(self, episode: int, info: dict, record: dict, timings: dict,
                       checkpoint: bytes | None, archive: ParetoArchive) -> None: ...

    def episode_records(self, upto: int) -> Iterable[tuple[int, dict]]: ...

    def latest_checkpoint(self) -> tuple[int, bytes] | None: ...


@dataclasses.dataclass
class Progress:
    episode: int  # episodes completed
    total: int  # the episode budget
    algorithm: dict
    archive: ParetoArchive
    evaluations: int  # evaluations completed (episodes x batch)
    eval_seconds: float
    last_outcome: EvalOutcome | None
    batch: int = 1  # evaluations per episode


class LongLivedHeap:
    """Keeps Python's cyclic garbage collector off the search's long-lived structures and
    its short-lived temporaries.

    The design DAG and the design space hold a few containers per state, millions of
    them in a long or batched run, and live as long as the run; CPython's collector
    traverses every tracked container at each full collection. The design phase, for
    its part, allocates containers by the million (the graphs and rule tuples of rule
    applications) that die by reference counting within microseconds, and the default
    young-generation threshold (700 allocations) has the collector traverse many of
    them before they die. So, for the length of a search: :meth:`settle`, after every
    episode, moves what is alive to the permanent generation (``gc.freeze``), and the
    young threshold is ``young`` (10,000). Every ``every`` settles it first unfreezes
    and collects once, so that a reference cycle that died after being frozen is freed
    within that many episodes, not leaked; :meth:`release` restores the collector as it
    was. Nothing the search computes depends on it. A batched mock search (B = 32, 24
    episodes, 244,000 DAG states, paper's hyper-parameters but one learning step):
    66.7 s with the defaults, 55.4-59.0 s with both (collector 12.8 s, then 3.8-5.3 s);
    unbatched (B = 1, 150 episodes): 435.0 s, then 357.9 s (collector 70.2 s, then 28.7 s).
    """

    def __init__(self, every: int = 50, young: int = 10_000):
        self.every, self.calls = every, 0
        self._before = gc.get_threshold()
        gc.set_threshold(max(young, self._before[0]), *self._before[1:])

    def settle(self) -> None:
        self.calls += 1
        if self.calls % self.every == 0:
            gc.unfreeze()
            gc.collect()
        gc.freeze()

    def release(self) -> None:
        gc.unfreeze()
        gc.set_threshold(*self._before)


def restore(algo: Algorithm, recorder: Recorder, archive: ParetoArchive, invalid_reward: float,
            heap: LongLivedHeap | None = None) -> int:
    """Bring a fresh algorithm to the last checkpoint; returns the next episode to run."""
    latest = recorder.latest_checkpoint()
    if latest is None:
        return 0
    last, blob = latest
    state = ckpt.decode(blob)
    for episode, record in recorder.episode_records(last):
        algo.space.replay_log(record.pop(SPACE_LOG, ()))
        algo.replay(episode, record)
        if heap is not None:
            heap.settle()
    algo.load_state(state)
    for ev in recorder.evaluations(last):
        archive.insert(ev.key, list(ev.rules), ev.outcome.vector(invalid_reward))
    return last + 1


def run_search(algo: Algorithm, evaluator: Evaluator, recorder: Recorder,
               archive: ParetoArchive | None = None, checkpoint_every: int = 1,
               on_progress: Callable[[Progress], None] | None = None,
               stop_after: int | None = None) -> ParetoArchive:
    """Run (or continue) a search to its episode budget; returns the Pareto archive.

    ``stop_after`` ends the call after that many episodes (the run stays resumable).
    """
    heap = LongLivedHeap()
    try:
        with torch_threads(algo.torch_threads):
            return _run(algo, evaluator, recorder, archive or ParetoArchive(algo.m),
                        checkpoint_every, on_progress, stop_after, heap)
    finally:
        heap.release()


def _check_batch(algo, episode: int, proposals: list[Proposal]) -> None:
    """The algorithm kept the batch contract: B proposals of B distinct designs."""
    keys = [p.request.key for p in proposals]
    if len(keys) != algo.batch or len(set(keys)) != len(keys):
        raise SearchError(f"{algo.name or type(algo).__name__}: episode {episode} proposed "
                          f"{len(keys)} designs ({len(set(keys))} distinct) for a batch of "
                          f"{algo.batch} distinct designs")


def episode_info(proposals: list[Proposal]) -> dict:
    """The episode's design-phase info: the proposal's own for B = 1 (as before batches),
    one entry per slot under ``slots`` for a batch."""
    return proposals[0].info if len(proposals) == 1 else {"slots": [p.info for p in proposals]}


def slot_info(info: dict, slot: int) -> dict:
    """What the design phase knew of one slot's design (see :func:`episode_info`)."""
    slots = info.get("slots")
    return info if slots is None else (slots[slot] if slot < len(slots) else {})


def _evaluate(episode, proposals, evaluator, recorder) -> tuple[list[EvalOutcome], float]:
    """The batch's outcomes in slot order: the committed ones reused, the others evaluated
    (together) and each committed as it finishes; also the seconds spent evaluating here."""
    outcomes: list[EvalOutcome | None] = [None] * len(proposals)
    for stored in recorder.episode_evaluations(episode):
        slot = stored.slot
        proposed = proposals[slot].request.key if slot < len(proposals) else None
        if stored.key != proposed:
            raise ResumeError(
                f"episode {episode}: the recorded evaluation of slot {slot} is of design "
                f"{stored.key} but the resumed search proposed {proposed or 'no design there'}; "
                "the run is not reproducible here (different library versions, thread counts "
                "or batch size?)")
        outcomes[slot] = stored.outcome
    missing = [s for s, o in enumerate(outcomes) if o is None]
    if not missing:
        return outcomes, 0.0

    def commit(i: int, outcome: EvalOutcome) -> None:
        recorder.record_evaluation(episode, missing[i], proposals[missing[i]], outcome)

    # an evaluator that only has evaluate() gets the protocol's in-order evaluate_many
    many = getattr(evaluator, "evaluate_many", None) or functools.partial(
        Evaluator.evaluate_many, evaluator)
    requests = [proposals[s].request for s in missing]
    if _takes_ids(many):  # the keys of the work on an executor (moghs.search.executors)
        fresh = many(requests, commit, ids=[(episode, s) for s in missing])
    else:  # an evaluator of its own that keys nothing
        fresh = many(requests, commit)
    if len(fresh) != len(missing):
        raise SearchError(f"episode {episode}: the evaluator returned {len(fresh)} outcomes "
                          f"for {len(missing)} designs")
    for slot, outcome in zip(missing, fresh):
        outcomes[slot] = outcome
    return outcomes, float(sum(o.seconds for o in fresh))


def _takes_ids(method) -> bool:
    try:
        return "ids" in inspect.signature(method).parameters
    except (TypeError, ValueError):
        return False


def _run(algo, evaluator, recorder, archive, checkpoint_every, on_progress, stop_after, heap):
    overlap = getattr(algo, "overlaps_learning", False)
    ahead = getattr(algo, "designs_ahead", False)
    try:
        return _episodes(algo, evaluator, recorder, archive, checkpoint_every, on_progress,
                         stop_after, heap, overlap, ahead)
    finally:  # no thread outlives the call (a thread's error: already raised, or chained)
        try:
            if ahead:
                algo.finish_design_ahead()
        finally:
            if overlap:
                algo.finish_learning()


def _episodes(algo, evaluator, recorder, archive, checkpoint_every, on_progress, stop_after,
              heap, overlap, ahead):
    """The episode loop. With ``overlap`` (an algorithm's ``overlap_learning``) episode e's
    learning starts after e's checkpoint and runs in a thread while e + 1 designs (with the
    weights before it) and evaluates; e + 1's observation waits for it. The checkpoint is
    taken before the learning's draws, so a resumed run starts that same learning again,
    and the last episode, which no design phase follows, does not learn.

    With ``ahead`` (``design_ahead``) e + 1's batch is designed in a thread while e's is
    evaluated, and e is observed once both are done, so e + 1 never sees e's results;
    e's checkpoint holds that batch, so a resumed run evaluates it as designed. An
    episode's ``design`` seconds are then what the driver waited for the design phase,
    and ``design_ahead`` the thread's own."""
    invalid = algo.config.invalid_reward
    start = restore(algo, recorder, archive, invalid, heap)
    if overlap and 0 < start < algo.episodes:
        algo.start_learning()  # the restored episode's learning, as the straight run ran it
    batch = algo.batch
    n_evals, eval_seconds, done_here = start * batch, 0.0, 0
    for episode in range(start, algo.episodes):
        t0 = time.perf_counter()
        proposals = algo.propose_batch(episode)
        _check_batch(algo, episode, proposals)
        t1 = time.perf_counter()
        designing = ahead and episode + 1 < algo.episodes
        if designing:
            algo.start_design_ahead(episode + 1)
        outcomes, seconds = _evaluate(episode, proposals, evaluator, recorder)
        eval_seconds += seconds
        t2 = time.perf_counter()
        designed = algo.finish_design_ahead() if designing else None
        t_ahead = time.perf_counter()  # after the wait for the next batch's design (if any)
        for proposal, outcome in zip(proposals, outcomes):
            archive.insert(proposal.request.key, list(proposal.request.rules),
                           outcome.vector(invalid))
        record = algo.observe_batch(episode, proposals, outcomes)
        record[SPACE_LOG] = algo.space.take_log()
        t3 = time.perf_counter()
        last = episode + 1 == algo.episodes
        checkpoint = None
        if checkpoint_every > 0 and ((episode + 1) % checkpoint_every == 0 or last):
            checkpoint = ckpt.encode(algo.state())
        timings = {"design": t1 - t0 + t_ahead - t2, "evaluate": t2 - t1, "learn": t3 - t_ahead}
        if designed is not None:
            timings["design_ahead"] = designed
        recorder.record_episode(episode, episode_info(proposals), record, timings, checkpoint,
                                archive)
        heap.settle()
        n_evals += batch
        done_here += 1
        stop = stop_after is not None and done_here >= stop_after
        if overlap and not last and not stop:
            algo.start_learning()
        if on_progress is not None:
            on_progress(Progress(episode + 1, algo.episodes, algo.progress(), archive, n_evals,
                                 eval_seconds, outcomes[-1], batch))
        if stop:
            break
    return archive


class MemoryRecorder:
    """A recorder that keeps everything in memory (tests, throwaway runs)."""

    def __init__(self):
        self.evals: dict[tuple[int, int], StoredEvaluation] = {}  # by (episode, slot)
        self.records: dict[int, dict] = {}
        self.infos: dict[int, dict] = {}
        self.timings: dict[int, dict] = {}
        self.checkpoint: tuple[int, bytes] | None = None

    def episode_evaluations(self, episode):
        return [e for (ep, _), e in sorted(self.evals.items()) if ep == episode]

    def evaluations(self, upto=None):
        return [e for (ep, _), e in sorted(self.evals.items()) if upto is None or ep <= upto]

    def record_evaluation(self, episode, slot, proposal, outcome):
        r = proposal.request
        self.evals[episode, slot] = StoredEvaluation(episode, r.key, tuple(r.rules),
                                                     tuple(r.seeds), outcome, slot)

    def record_episode(self, episode, info, record, timings, checkpoint, archive):
        self.records[episode] = json.loads(json.dumps(record))  # as a store keeps it
        self.infos[episode] = info
        self.timings[episode] = timings
        if checkpoint is not None:
            self.checkpoint = (episode, checkpoint)

    def episode_records(self, upto):
        return [(k, copy.deepcopy(self.records[k])) for k in sorted(self.records) if k <= upto]

    def latest_checkpoint(self):
        return self.checkpoint


def vectors_of(recorder: Recorder, invalid_reward: float) -> np.ndarray:
    evs = list(recorder.evaluations())
    return np.array([e.outcome.vector(invalid_reward) for e in evs]) if evs else np.zeros((0, 0))
