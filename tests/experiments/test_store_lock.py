"""The run lock (src/moghs/experiments/store.py): it goes with the process that took it.

A batched design phase forks children (search/forked.py); a killed driver's children may
outlive it for a while. They must not keep the run locked, or `moghs resume` refuses it.
"""

from __future__ import annotations

import os
import signal
import time

import pytest

from moghs.experiments.store import RunBusyError, RunStore


def _store(tmp_path):
    return RunStore.create(tmp_path / "run", {"algo": "random", "tasks": ["a"]})


def test_a_killed_drivers_forked_child_does_not_hold_the_run(tmp_path):
    store = _store(tmp_path)
    store.close()
    ready_r, ready_w = os.pipe()
    driver = os.fork()
    if driver == 0:  # the driver: take the lock, fork a long-lived child, then die
        try:
            s = RunStore.open(tmp_path / "run")
            s.lock()
            child = os.fork()
            if child == 0:
                time.sleep(60)
                os._exit(0)
            os.write(ready_w, str(child).encode())
        finally:
            os.kill(os.getpid(), signal.SIGKILL)
    os.close(ready_w)
    child = int(os.read(ready_r, 64).decode())
    os.close(ready_r)
    os.waitpid(driver, 0)
    try:
        os.kill(child, 0)  # the orphan is still alive
        again = RunStore.open(tmp_path / "run")
        again.lock()  # ... and the run is free all the same
        again.close()
    finally:
        os.kill(child, signal.SIGKILL)


def test_the_lock_still_holds_against_other_processes_after_a_fork(tmp_path):
    """Dropping the child's copy must not release the parent's lock."""
    store = _store(tmp_path)
    store.lock()
    child = os.fork()
    if child == 0:
        os._exit(0)
    os.waitpid(child, 0)
    probe = os.fork()
    if probe == 0:  # another process: it must see the run as busy
        try:
            other = RunStore.open(tmp_path / "run")
            try:
                other.lock()
            except RunBusyError:
                os._exit(3)
            os._exit(0)
        except BaseException:
            os._exit(1)
    _, status = os.waitpid(probe, 0)
    assert os.waitstatus_to_exitcode(status) == 3
    store.close()
    with pytest.raises(RunBusyError):
        store2 = RunStore.open(tmp_path / "run")
        store2.lock()
        store3 = RunStore.open(tmp_path / "run")
        try:
            store3.lock()
        finally:
            store3.close()
            store2.close()
