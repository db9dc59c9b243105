"""The episode loop, with the persistence contract that makes runs resumable.

Order inside episode e, and why:
1. ``propose`` (deterministic given the state restored from checkpoint e-1);
2. the evaluation, committed at once; on resume a committed evaluation of e
   is reused, never repeated (and must be for the same design);
3. ``observe`` (bookkeeping, learning);
4. the episode record and checkpoint, committed together.
A run killed anywhere therefore resumes from checkpoint e-1 or e, and with a
checkpoint every episode it reproduces an uninterrupted run exactly.

Each episode record also carries, under ``SPACE_LOG``, the first derivation of
every design state the episode made known (:meth:`DesignSpace.take_log`):
the heuristic's features depend on a state's node order, so a resumed run must
know each state by the same route as the uninterrupted one.
"""

from __future__ import annotations

import copy
import dataclasses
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


class Recorder(Protocol):
    """Where a run's history lives (the SQLite run store implements this)."""

    def evaluation(self, episode: int) -> StoredEvaluation | None: ...

    def evaluations(self, upto: int | None = None) -> Iterable[StoredEvaluation]: ...

    def record_evaluation(self, episode: int, proposal: Proposal, outcome: EvalOutcome) -> None: ...

    def record_episode(self, episode: int, info: dict, record: dict, timings: dict,
                       checkpoint: bytes | None, archive: ParetoArchive) -> None: ...

    def episode_records(self, upto: int) -> Iterable[tuple[int, dict]]: ...

    def latest_checkpoint(self) -> tuple[int, bytes] | None: ...


@dataclasses.dataclass
class Progress:
    episode: int  # episodes completed
    total: int
    algorithm: dict
    archive: ParetoArchive
    evaluations: int
    eval_seconds: float
    last_outcome: EvalOutcome | None


def restore(algo: Algorithm, recorder: Recorder, archive: ParetoArchive, invalid_reward: float) -> int:
    """Bring a fresh algorithm to the last checkpoint; returns the next episode to run."""
    latest = recorder.latest_checkpoint()
    if latest is None:
        return 0
    last, blob = latest
    state = ckpt.decode(blob)
    for episode, record in recorder.episode_records(last):
        algo.space.replay_log(record.pop(SPACE_LOG, ()))
        algo.replay(episode, record)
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
    with torch_threads(algo.torch_threads):
        return _run(algo, evaluator, recorder, archive or ParetoArchive(algo.m), checkpoint_every,
                    on_progress, stop_after)


def _run(algo, evaluator, recorder, archive, checkpoint_every, on_progress, stop_after):
    invalid = algo.config.invalid_reward
    start = restore(algo, recorder, archive, invalid)
    n_evals, eval_seconds, done_here = start, 0.0, 0
    for episode in range(start, algo.episodes):
        t0 = time.perf_counter()
        proposal = algo.propose(episode)
        t1 = time.perf_counter()
        stored = recorder.evaluation(episode)
        if stored is not None:
            if stored.key != proposal.request.key:
                raise ResumeError(
                    f"episode {episode}: the recorded evaluation is of design {stored.key} but the "
                    f"resumed search proposed {proposal.request.key}; the run is not reproducible "
                    "here (different library versions or thread counts?)")
            outcome = stored.outcome
        else:
            outcome = evaluator.evaluate(proposal.request)
            recorder.record_evaluation(episode, proposal, outcome)
            eval_seconds += outcome.seconds
        t2 = time.perf_counter()
        archive.insert(proposal.request.key, list(proposal.request.rules), outcome.vector(invalid))
        record = algo.observe(episode, proposal, outcome)
        record[SPACE_LOG] = algo.space.take_log()
        t3 = time.perf_counter()
        last = episode + 1 == algo.episodes
        checkpoint = None
        if checkpoint_every > 0 and ((episode + 1) % checkpoint_every == 0 or last):
            checkpoint = ckpt.encode(algo.state())
        timings = {"design": t1 - t0, "evaluate": t2 - t1, "learn": t3 - t2}
        recorder.record_episode(episode, proposal.info, record, timings, checkpoint, archive)
        n_evals += 1
        done_here += 1
        if on_progress is not None:
            on_progress(Progress(episode + 1, algo.episodes, algo.progress(), archive, n_evals,
                                 eval_seconds, outcome))
        if stop_after is not None and done_here >= stop_after:
            break
    return archive


class MemoryRecorder:
    """A recorder that keeps everything in memory (tests, throwaway runs)."""

    def __init__(self):
        self.evals: dict[int, StoredEvaluation] = {}
        self.records: dict[int, dict] = {}
        self.infos: dict[int, dict] = {}
        self.timings: dict[int, dict] = {}
        self.checkpoint: tuple[int, bytes] | None = None

    def evaluation(self, episode):
        return self.evals.get(episode)

    def evaluations(self, upto=None):
        return [e for k, e in sorted(self.evals.items()) if upto is None or k <= upto]

    def record_evaluation(self, episode, proposal, outcome):
        r = proposal.request
        self.evals[episode] = StoredEvaluation(episode, r.key, tuple(r.rules), tuple(r.seeds), outcome)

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
