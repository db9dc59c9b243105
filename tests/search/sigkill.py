"""Kill a real search process with SIGKILL at several points, resume it, and compare.

Shared by the resume tests: a straight run and a killed-and-resumed run of the
same settings run side by side (two processes, each on a core of its own when alone),
and the resumed run's evaluations must equal the straight run's, row for row.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE"}


def moghs(*args: str) -> list[str]:
    return [sys.executable, "-m", "moghs", *args]


def episodes_done(run: Path) -> int:
    db = run / "run.sqlite"
    if not db.exists():
        return 0
    try:
        conn = sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro", uri=True, timeout=5)
        try:
            row = conn.execute("SELECT MAX(episode) FROM episodes").fetchone()
        finally:
            conn.close()
    except sqlite3.OperationalError:
        return 0
    return 0 if row[0] is None else row[0] + 1


def evaluations(run: Path) -> list[tuple]:
    conn = sqlite3.connect(f"{(run / 'run.sqlite').resolve().as_uri()}?mode=ro", uri=True)
    try:
        return conn.execute("SELECT episode, slot, design_key, rules, rewards, seeds "
                            "FROM evaluations ORDER BY episode, slot").fetchall()
    finally:
        conn.close()


def _kill_at(proc: subprocess.Popen, run: Path, episode: int, timeout: float) -> bool:
    """SIGKILL ``proc`` once the run has ``episode`` episodes; False if it ended first."""
    deadline = time.monotonic() + timeout
    while proc.poll() is None:
        if episodes_done(run) >= episode:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            return True
        if time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            raise TimeoutError(f"{run}: episode {episode} not reached in {timeout} s")
        time.sleep(0.05)
    return False


def straight_and_killed(search_args: list[str], tmp: Path, kill_points: list[int],
                        timeout: float = 900) -> tuple[list[tuple], list[tuple], int]:
    """(straight evaluations, killed-and-resumed evaluations, kills that landed)."""
    a, b = tmp / "straight", tmp / "killed"
    straight = subprocess.Popen(moghs("search", *search_args, "--out", str(a), "--quiet"),
                                env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    kills = 0
    proc = subprocess.Popen(moghs("search", *search_args, "--out", str(b), "--quiet"), env=ENV,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for point in kill_points:
        if _kill_at(proc, b, point, timeout):
            kills += 1
        proc = subprocess.Popen(moghs("resume", str(b), "--quiet"), env=ENV,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err.decode()
    _, err = straight.communicate(timeout=timeout)
    assert straight.returncode == 0, err.decode()
    return evaluations(a), evaluations(b), kills


def _tries(marker: str) -> int:
    """One more try of a unit, counted in ``marker`` (a byte per try): how many so far."""
    with open(marker, "ab") as f:
        f.write(b"x")
    return os.path.getsize(marker)


def die_on_first_try(marker: str, value):
    """A unit whose first try kills its own worker process (as the out-of-memory killer
    would) and whose later tries return ``value``."""
    if _tries(marker) == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return value


def die_always(marker: str):
    """A unit that kills its worker process on every try."""
    _tries(marker)
    os.kill(os.getpid(), signal.SIGKILL)


def slow_value(seconds: float, value):
    """A unit that is in flight for ``seconds`` when another kills the pool's worker."""
    time.sleep(seconds)
    return value
