"""The executor seam on this machine: keyed, idempotent submissions; the local executor
scores as ``moghs evaluate`` does; Ray stays optional (a one-line error without it, and
never imported unless chosen). The Ray executor itself: test_ray_executor.py."""

from __future__ import annotations

import concurrent.futures as futures
import subprocess
import sys
import threading
import time

import pytest

from moghs.config import ConfigError
from moghs.control.config import planner_preset
from moghs.search.executors import (ExecutorConfig, ExecutorError, LocalExecutor, Turns,
                                    gather, import_ray, make_executor, unit_key)
from moghs.tasks import evaluate_design

from moghs.grammar.examples import README_DESIGNS


def test_a_key_submitted_twice_runs_once_and_gives_the_same_future():
    ex = LocalExecutor(1)
    calls = []

    def work(x):
        calls.append(x)
        return x * 2

    try:
        a = ex.submit(unit_key("r", 0, 0), work, 21)
        b = ex.submit(unit_key("r", 0, 0), work, 21)
        c = ex.submit(unit_key("r", 0, 1), work, 4)
        assert a is b and a.result() == 42 and c.result() == 8
        assert calls == [21, 4]
    finally:
        ex.close()


def test_a_failed_unit_is_started_again_when_submitted_again():
    ex = LocalExecutor(1)
    tries = []

    def flaky():
        tries.append(1)
        if len(tries) == 1:
            raise OSError("first try fails")
        return "ok"

    try:
        first = ex.submit(unit_key("r", 0, 0), flaky)
        assert isinstance(first.exception(), OSError)
        assert ex.submit(unit_key("r", 0, 0), flaky).result() == "ok"
    finally:
        ex.close()


def test_the_ledger_keeps_each_run_s_latest_episode_only():
    ex = LocalExecutor(1)
    try:
        for episode in range(5):
            for slot in range(3):
                ex.submit(unit_key("a", episode, slot), int, slot)
            ex.submit(unit_key("b", episode, 0), int, 0)
        assert sorted({(k[0], k[1]) for k in ex._ledger}) == [("a", 4), ("b", 4)]
        assert len(ex._ledger) == 4
    finally:
        ex.close()


def test_gather_hands_on_each_value_once_in_finishing_order_and_returns_them_in_order():
    ex = LocalExecutor(1)
    heard = []
    try:
        out = gather(ex, [unit_key("r", 0, s) for s in range(3)], pow, [(2, 1), (2, 2), (2, 3)],
                     lambda i, v: heard.append((i, v)))
        assert out == [2, 4, 8]
        assert sorted(heard) == [(0, 2), (1, 4), (2, 8)]
    finally:
        ex.close()


def test_the_local_executor_scores_a_design_as_evaluate_does():
    """Planner tasks in the executor's worker processes, keyed by task: the same rewards as
    a plain ``evaluate_design``."""
    planner = planner_preset("tiny", {"episode_len": 4})
    tasks = ["flat", "design"]
    rules = README_DESIGNS["Flat"]
    plain = evaluate_design(rules, tasks, seed=[3, 4], planner=planner, threads=1,
                            parallel=False)
    ex = LocalExecutor(1)
    try:
        pooled = evaluate_design(rules, tasks, seed=[3, 4], planner=planner, threads=1,
                                 pool=ex.bind("run", 0, 0))
        assert [k[3] for k in ex._ledger] == ["flat"]  # the planner task went to the pool
    finally:
        ex.close()
    assert [r.reward for r in pooled] == [r.reward for r in plain]


def test_a_bound_pool_gives_each_job_the_executor_s_threads():
    from moghs.tasks.evaluate import PlannerJob

    seen = []

    class Recording(LocalExecutor):
        def _start(self, key, fn, args, num_cpus):
            seen.append((key, args[0].threads, num_cpus))
            done = futures.Future()
            done.set_result(args[0].threads)
            return done

    ex = Recording(1)
    try:
        job = PlannerJob("flat", {}, None, None, 0, planner_preset("tiny"), 1, None)
        assert ex.bind("run", 2, 1, threads=3).submit(None, job).result() == 3
        assert seen == [(("run", 2, 1, "flat"), 3, 3)]
    finally:
        ex.close()


def test_executor_settings_are_checked():
    assert ExecutorConfig().kind == "local"
    with pytest.raises(ConfigError, match="unknown executor 'dask'"):
        ExecutorConfig(kind="dask")
    with pytest.raises(ConfigError, match="Ray address"):
        ExecutorConfig(kind="ray", ray_address=" ")
    with pytest.raises(ConfigError, match="max_retries"):
        ExecutorConfig(kind="ray", max_retries=-1)
    local = make_executor(ExecutorConfig(), workers=2)
    assert isinstance(local, LocalExecutor) and local.cpus() == 2
    local.close()


def test_without_ray_installed_the_ray_executor_says_how_to_get_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # what an absent package looks like
    with pytest.raises(ExecutorError) as err:
        import_ray()
    assert "pip install 'moghs[ray]'" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ExecutorError, match=r"moghs\[ray\]"):
        make_executor(ExecutorConfig(kind="ray"))


def test_a_search_on_this_machine_never_imports_ray(tmp_path):
    code = ("import sys; from moghs.cli.main import main; "
            f"rc = main(['search', '--mock', '--tasks', 'design,height', '--episodes', '2', "
            f"'--algo', 'random', '--workers', '1', '--quiet', '--out', r'{tmp_path / 'run'}']); "
            "assert rc == 0, rc; assert 'ray' not in sys.modules, 'ray was imported'")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr


def test_runs_that_share_a_driver_take_turns_and_keep_their_torch_state():
    """Two runs seed torch's (process-wide) generator and draw from it between waits for the
    cluster, one learning with 1 torch thread, the other with all cores: each draws the
    numbers it draws alone and finds its own thread count whenever its turn comes back,
    and nobody does driver work while another run does."""
    import os

    import torch

    working: list[int] = []  # the runs doing driver work right now

    def draws(seed, turns=None):
        out, threads = [], []
        torch.manual_seed(seed)
        for _ in range(3):
            working.append(seed)
            time.sleep(0.005)  # driver work that takes a while: a second run would overlap
            out.append(torch.rand(2).tolist())
            threads.append(torch.get_num_threads())
            assert working == [seed], f"run {seed} worked while {working} did"
            working.remove(seed)
            if turns is not None:
                with turns.away():
                    time.sleep(0.02)
        return out, threads

    alone = {seed: draws(seed)[0] for seed in (1, 2)}
    turns = Turns()
    got, errors = {}, []

    def run(seed, threads):
        try:
            with turns.turn(threads):
                got[seed] = draws(seed, turns)
        except BaseException as exc:  # a thread's failure must fail the test
            errors.append(exc)

    before = torch.get_num_threads()
    workers = [threading.Thread(target=run, args=a) for a in ((1, 1), (2, 0))]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    torch.set_num_threads(before)
    assert not errors, errors
    assert got[1][0] == alone[1] and got[2][0] == alone[2]
    assert got[1][1] == [1, 1, 1]
    assert got[2][1] == [os.cpu_count() or 1] * 3


# -- a worker process that dies -------------------------------------------------
def test_a_unit_whose_worker_process_dies_runs_again_in_a_fresh_pool(tmp_path):
    """The out-of-memory killer, or a `kill`, takes a worker: the pool is broken for good,
    so the unit runs again in a fresh one and its future, the one the ledger holds, gives
    the value; the tries are counted in a file the worker writes."""
    from sigkill import die_on_first_try
    marker = tmp_path / "tries"
    ex = LocalExecutor(1)
    try:
        fut = ex.submit(unit_key("r", 0, 0, "flat"), die_on_first_try, str(marker), 42)
        assert fut.result(timeout=120) == 42
        assert marker.read_bytes() == b"xx"
        assert ex.submit(unit_key("r", 0, 0, "flat"), die_on_first_try, str(marker), 42) is fut
        # the fresh pool serves later units as well
        assert ex.submit(unit_key("r", 0, 1, "flat"), pow, 2, 5).result(timeout=120) == 32
    finally:
        ex.close()


def test_units_in_flight_when_a_worker_dies_run_again_and_give_their_values(tmp_path):
    from sigkill import die_on_first_try, slow_value
    ex = LocalExecutor(2)
    try:
        slow = [ex.submit(unit_key("r", 0, s, "flat"), slow_value, 1.0, s) for s in range(2)]
        time.sleep(0.3)
        dying = ex.submit(unit_key("r", 0, 2, "flat"), die_on_first_try, str(tmp_path / "t"), 7)
        assert [f.result(timeout=120) for f in slow] == [0, 1]
        assert dying.result(timeout=120) == 7
    finally:
        ex.close()


def test_a_unit_that_kills_its_worker_every_time_fails_with_one_line_after_its_retries(
        tmp_path):
    from sigkill import die_always
    marker = tmp_path / "tries"
    ex = LocalExecutor(1, max_retries=2)
    try:
        fut = ex.submit(unit_key("runs/x", 3, 1, "flat"), die_always, str(marker))
        with pytest.raises(ExecutorError) as err:
            fut.result(timeout=180)
        assert len(marker.read_bytes()) == 3  # the first try and two retries
        message = str(err.value)
        assert "died 3 times" in message and "episode 3, slot 1 (flat)" in message
        assert "moghs resume runs/x" in message and "\n" not in message
    finally:
        ex.close()


def test_a_unit_that_raises_is_not_run_again(tmp_path):
    ex = LocalExecutor(1)
    try:
        fut = ex.submit(unit_key("r", 0, 0, "flat"), int, "not a number")
        assert isinstance(fut.exception(timeout=120), ValueError)
    finally:
        ex.close()


def test_an_interrupt_fails_a_unit_in_flight_at_once():
    from sigkill import slow_value
    ex = LocalExecutor(1)
    try:
        fut = ex.submit(unit_key("r", 0, 0, "flat"), slow_value, 3.0, 1)
        time.sleep(0.5)
        started = time.monotonic()
        ex.interrupt()
        with pytest.raises(KeyboardInterrupt):
            fut.result(timeout=2)
        assert time.monotonic() - started < 2
    finally:
        ex.close()


def test_a_unit_whose_worker_dies_as_the_executor_closes_is_not_started_again(tmp_path):
    """Ctrl-C reaches the workers too, and they die as the search closes: closing must not
    start their units again in a fresh pool (and then wait for them)."""
    from sigkill import die_always
    marker = tmp_path / "tries"
    ex = LocalExecutor(1)
    fut = ex.submit(unit_key("r", 0, 0, "flat"), die_always, str(marker))
    deadline = time.monotonic() + 120
    while not marker.exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    ex.close()
    assert isinstance(fut.exception(timeout=30), KeyboardInterrupt)
    time.sleep(1.0)
    assert marker.read_bytes() == b"x"


def test_a_unit_that_a_breaking_pool_forgets_runs_again_with_the_ones_it_failed():
    """Python's process pool can lose a unit submitted just as the pool breaks: it fails the
    units it knows of, then forgets them all, and that unit's future never ends. Such a
    unit must run again with the others, not leave the search waiting for ever."""
    from concurrent.futures.process import BrokenProcessPool

    class Breaking:  # a process pool that breaks as the second unit arrives
        def __init__(self):
            self.futures = []

        def submit(self, fn, *args):
            self.futures.append(futures.Future())
            return self.futures[-1]

        def shutdown(self, wait=True, cancel_futures=False):
            pass

    ex = LocalExecutor(1)
    breaking = Breaking()
    fresh = ex._pool.executor
    handed = [breaking, breaking]
    ex._pool.executor = lambda: handed.pop(0) if handed else fresh()
    try:
        failed = ex.submit(unit_key("r", 0, 0, "flat"), pow, 2, 3)
        forgotten = ex.submit(unit_key("r", 0, 1, "flat"), pow, 2, 4)
        breaking.futures[0].set_exception(BrokenProcessPool("a worker died"))
        assert failed.result(timeout=120) == 8
        assert forgotten.result(timeout=120) == 16
        assert not breaking.futures[1].done()  # the pool never ended it
    finally:
        ex.close()
