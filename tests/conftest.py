"""Shared fixtures for the moghs test-suite.

Reference material (specs, RoboGrammar's original grammar files) lives in the
``shared`` folder next to the repository root. The project never copies it;
tests read it from there and skip when it is not present.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

SHARED_DIR = Path(__file__).resolve().parents[1].parent / "shared"

# Short names of RoboGrammar's five grammar files and their expected rule counts.
REFERENCE_GRAMMARS = {
    "apr24": 20,
    "apr30": 20,
    "apr30_asym": 20,
    "apr30_wheel": 21,
    "jan21": 22,
}


# The four README designs of RoboGrammar (spec grammar.md §8), by task name.
from moghs.grammar.examples import README_DESIGNS  # noqa: E402,F401


def shared_path(*parts: str) -> Path:
    """A path inside ``shared/``; skips the calling test when it does not exist."""
    path = SHARED_DIR.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"reference data not available: {path}")
    return path


def reference_grammar_path(name: str) -> Path:
    """Path of a reference grammar: ``"apr30"``, ``"grammar_apr30"`` or ``"grammar_apr30.dot"``."""
    stem = name[:-4] if name.endswith(".dot") else name
    if not stem.startswith("grammar_"):
        stem = "grammar_" + stem
    return shared_path("data", "grammars", stem + ".dot")


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED_DIR.is_dir():
        pytest.skip(f"reference data folder not available: {SHARED_DIR}")
    return SHARED_DIR


@pytest.fixture(name="reference_grammar_path", scope="session")
def _reference_grammar_path_fixture():
    """The :func:`reference_grammar_path` helper, as a fixture."""
    return reference_grammar_path


@pytest.fixture(scope="session")
def terrestrial():
    """The built-in ``terrestrial`` grammar (RoboGrammar's apr30)."""
    from moghs.grammar import load_grammar
    return load_grammar("terrestrial")


def stored_evaluations(run_dir) -> list[tuple]:
    """A run's stored evaluations in order, (episode, slot, design_key, rules, seeds,
    rewards) each: what two runs that should evaluate the same designs are compared on."""
    conn = sqlite3.connect(Path(run_dir) / "run.sqlite")
    try:
        return conn.execute("SELECT episode, slot, design_key, rules, seeds, rewards "
                            "FROM evaluations ORDER BY episode, slot").fetchall()
    finally:
        conn.close()


class WorkerKiller:
    """SIGKILLs the first worker process that this test process starts inside the ``with``
    (as the out-of-memory killer would), ``delay`` seconds after it appears, from a thread:
    ``with WorkerKiller() as killer: ...``, then ``killer.killed`` is its pid, or None where
    no worker appeared."""

    def __init__(self, delay: float = 0.0, timeout: float = 120.0):
        import threading
        self.delay, self.timeout = delay, timeout
        self.killed: int | None = None
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)

    def _watch(self):
        import multiprocessing
        import os
        import signal
        import time
        deadline = time.monotonic() + self.timeout
        while not self._done.is_set() and time.monotonic() < deadline:
            workers = [w for w in multiprocessing.active_children() if w.pid not in self._before]
            if workers:
                time.sleep(self.delay)
                os.kill(workers[0].pid, signal.SIGKILL)
                self.killed = workers[0].pid
                return
            time.sleep(0.01)

    def __enter__(self):
        import multiprocessing
        # not a process an earlier test left exiting: the first one started from here on
        self._before = {w.pid for w in multiprocessing.active_children()}
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._done.set()
        self._thread.join()


def run_fresh(settings, recorder=None, stop_after=None, wrap=None):
    """``(algorithm, recorder)``: a search built from ``settings`` run into ``recorder`` (a
    new in-memory one by default), its evaluator closed whatever happens; ``wrap`` wraps the
    evaluator, ``stop_after`` ends after that many episodes."""
    from moghs.search import MemoryRecorder, build, run_search
    algo, evaluator = build(settings)
    recorder = recorder if recorder is not None else MemoryRecorder()
    if wrap is not None:
        evaluator = wrap(evaluator)
    try:
        run_search(algo, evaluator, recorder, stop_after=stop_after)
    finally:
        evaluator.close()
    return algo, recorder


def killed_inside_a_batch(settings):
    """A B = 4 run (at least 4 episodes) as it resumes after being killed inside episode 2,
    with slots 0 and 3 committed and 1 and 2 not: the recorder of the resumed run."""
    from moghs.search import MemoryRecorder
    recorder = MemoryRecorder()
    run_fresh(settings, recorder=recorder, stop_after=2)
    checkpoint = recorder.checkpoint
    run_fresh(settings, recorder=recorder, stop_after=1)  # episode 2, all slots
    del recorder.records[2], recorder.infos[2], recorder.timings[2]
    recorder.checkpoint = checkpoint
    for slot in (1, 2):
        del recorder.evals[2, slot]
    run_fresh(settings, recorder=recorder)
    return recorder
