"""Forked design workers (src/moghs/search/forked.py, MOGHS's ``design_workers``).

The contract: a forked slot's design depends on the episode's starting state and its own
seed, never on how many processes computed the batch nor on which slots shared one, and a
run with forked slots resumes exactly, like every batched run (test_batch.py).
"""

from __future__ import annotations

import os

import pytest

from moghs.config import ConfigError
from moghs.search import MemoryRecorder, SearchError
from moghs.search.config import MOGHSConfig
from moghs.search.forked import ForkError, forked_map

from test_batch import B, comparable, evaluated, run_fresh, settings_for  # (this folder is on sys.path)


# ------------------------------------------------------------------ forked_map

def test_results_come_back_in_item_order_whatever_the_number_of_children():
    items = list(range(7))
    for workers in (1, 2, 3, 7, 12):
        results = forked_map(lambda x: (x, x * x, os.getpid()), items, workers)
        assert results[3][:2] == (3, 9)
        assert [r[:2] for r in results] == [(x, x * x) for x in items]


def test_children_share_the_state_of_the_call_and_change_nothing_here():
    state = {"n": 0}

    def bump(x):
        state["n"] += x  # each child's own copy
        return state["n"]

    assert forked_map(bump, [1, 2, 3, 4], 2) == [1, 2, 3, 4]  # 0 + x: never the others
    assert state == {"n": 0}


def test_a_library_error_in_a_child_is_raised_as_itself():
    def fail(x):
        if x == 2:
            raise SearchError("no valid design after 3 rollouts")
        return x

    with pytest.raises(SearchError, match="no valid design after 3 rollouts"):
        forked_map(fail, [0, 1, 2, 3], 2)


def test_any_other_error_says_what_failed_with_its_traceback():
    with pytest.raises(ForkError, match=r"ZeroDivisionError: division by zero(.|\n)*"
                                        r"in <lambda>"):
        forked_map(lambda x: 1 / x, [1, 0], 2)


def test_a_child_that_dies_is_an_error_not_a_missing_result():
    def die(x):
        if x == 1:
            os._exit(3)
        return x

    with pytest.raises(ForkError, match="died"):
        forked_map(die, [0, 1, 2], 3)


def test_no_workers_is_refused_and_no_items_forks_nothing():
    with pytest.raises(ValueError):
        forked_map(str, [1], 0)
    assert forked_map(str, [], 4) == []


# ------------------------------------------------------------------ MOGHS's forked slots

def forked(workers, **extra):
    return settings_for("moghs", design_workers=workers, **extra)


@pytest.fixture(scope="module")
def one_worker():
    return run_fresh(forked(1))[1]


def test_the_number_of_design_workers_changes_no_evaluation(one_worker):
    _, three = run_fresh(forked(3))
    assert len(evaluated(three)) == 4 * B
    assert evaluated(three) == evaluated(one_worker)
    assert comparable(three.records) == comparable(one_worker.records)


def test_forked_slots_resume_to_the_uninterrupted_run(one_worker):
    recorder = MemoryRecorder()
    run_fresh(forked(2), recorder=recorder, stop_after=1)
    run_fresh(forked(1), recorder=recorder, stop_after=2)
    run_fresh(forked(2), recorder=recorder)
    assert evaluated(recorder) == evaluated(one_worker)
    assert comparable(recorder.records) == comparable(one_worker.records)


def test_the_merged_dag_is_the_dag_its_records_rebuild():
    algo, recorder = run_fresh(forked(2))
    resumed, _ = run_fresh(forked(2), recorder=recorder)  # nothing left: restore only
    assert list(resumed.dag.nodes) == list(algo.dag.nodes)
    assert resumed.dag.pool == algo.dag.pool
    assert [n.invalid for n in resumed.dag.nodes.values()] == \
        [n.invalid for n in algo.dag.nodes.values()]


def test_a_slot_whose_candidates_were_taken_rolls_out_again_on_the_merged_state():
    # single, mostly greedy rollouts: slots often reach the same design, and a later one
    # must roll out again after the merge, the same whatever the number of workers
    greedy = dict(num_samples=1, eps_start=0.2, eps_end=0.2, eps_sample_start=0.0,
                  eps_sample_end=0.0)
    runs = [run_fresh(forked(w, **greedy))[1] for w in (1, 2)]
    again = [s["rollouts"] for info in runs[0].infos.values() for s in info["slots"]]
    assert max(again) > 1
    assert evaluated(runs[0]) == evaluated(runs[1])
    for episode in runs[0].evals:
        assert len({runs[0].evals[e].key for e in runs[0].evals if e[0] == episode[0]}) == B


def test_design_workers_needs_a_batch_and_a_count():
    assert MOGHSConfig(batch=4, design_workers=2).design_workers == 2
    with pytest.raises(ConfigError, match="design_workers.*--batch 1"):
        MOGHSConfig(design_workers=2)
    for bad in (-1, 1.5, True):
        with pytest.raises(ConfigError, match="design_workers"):
            MOGHSConfig(batch=4, design_workers=bad)


def _alive(pid: int) -> bool:
    """Running, not a zombie waiting for whoever adopted it to reap it."""
    try:
        with open(f"/proc/{pid}/status") as f:
            return not any(line.startswith("State:") and "Z" in line.split()[1] for line in f)
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")
def test_the_children_of_a_killed_driver_end(tmp_path):
    """A SIGKILLed driver must not leave its design workers behind: an orphan that blocks
    for ever writing a large result (into a pipe it kept open itself) would hold its copy of
    the driver's memory and, before the store dropped inherited locks, the run's lock."""
    import signal
    import subprocess
    import sys
    import textwrap
    import time

    code = textwrap.dedent(f"""
        import os, time
        from moghs.search.forked import forked_map
        def work(i):
            open(os.path.join({str(tmp_path)!r}, f"{{os.getpid()}}.pid"), "w").close()
            time.sleep(1.0)
            return b"x" * (1 << 20)  # larger than a pipe's buffer
        forked_map(work, [0, 1, 2, 3], 2)
    """)
    driver = subprocess.Popen([sys.executable, "-c", code])
    try:
        deadline = time.monotonic() + 60
        while len(list(tmp_path.glob("*.pid"))) < 2:
            assert driver.poll() is None and time.monotonic() < deadline, "no children started"
            time.sleep(0.05)
        children = [int(p.stem) for p in tmp_path.glob("*.pid")]
        driver.send_signal(signal.SIGKILL)
        driver.wait(timeout=30)
        deadline = time.monotonic() + 20
        while any(_alive(c) for c in children) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = [c for c in children if _alive(c)]
        assert not left, f"children {left} outlived their driver"
    finally:
        for c in [int(p.stem) for p in tmp_path.glob("*.pid")]:
            if _alive(c):
                os.kill(c, signal.SIGKILL)
        if driver.poll() is None:
            driver.kill()
