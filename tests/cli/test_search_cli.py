"""``moghs search``, ``moghs resume`` and ``moghs runs show`` (README "Commands").

Searches run as subprocesses of the console module with the mock evaluator and tiny
settings; bad input is checked in-process (it must fail before any search work).
OMP_WAIT_POLICY=PASSIVE keeps torch's OpenMP threads from spinning against the
other processes of a busy machine (without it a mock episode can take 20x longer).
"""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cli_helpers import assert_one_line_error, run

DB = "run.sqlite"
ENV = dict(os.environ, OMP_WAIT_POLICY="PASSIVE")
SEARCH = ["search", "--algo", "moghs", "--tasks", "design,height", "--episodes", "3", "--mock",
          "--quiet", "--set", "num_samples=2", "--set", "opt_iter=1"]
KILL_SEARCH = ["search", "--algo", "moghs", "--tasks", "design,height", "--episodes", "12",
               "--mock", "--quiet", "--set", "num_samples=3", "--set", "opt_iter=2",
               "--set", "batch_size=8"]


def moghs_cmd(*args) -> list[str]:
    return [sys.executable, "-m", "moghs.cli.main", *map(str, args)]


def run_cli(*args, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run(moghs_cmd(*args), env=ENV, capture_output=True, text=True,
                          timeout=timeout)


def snapshot(path: Path) -> dict[str, bytes]:
    """Every file of a directory with its bytes; SQLite's transient -wal/-shm excluded."""
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*"))
            if p.is_file() and not p.name.endswith(("-wal", "-shm"))}


def db_rows(path: Path, sql: str):
    conn = sqlite3.connect(path / DB, timeout=30)
    try:
        return conn.execute(sql).fetchall()
    finally:
        conn.close()


def evaluations(path: Path):
    return [(e, k, json.loads(r), json.loads(s), json.loads(w)) for e, k, r, s, w in db_rows(
        path, "SELECT episode, design_key, rules, seeds, rewards FROM evaluations ORDER BY episode")]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """The acceptance command: a 3-episode MOGHS search on design,height (mock)."""
    out = tmp_path_factory.mktemp("search") / "run"
    proc = run_cli(*SEARCH, "--out", out)
    assert proc.returncode == 0, proc.stderr
    return out, proc


# ------------------------------------------------------------------ success path

def test_search_succeeds(finished_run):
    out, proc = finished_run
    assert (out / DB).is_file()
    assert (out / "designs.csv").is_file() and (out / "pareto.csv").is_file()
    assert "3 episodes" in proc.stdout and "Pareto front" in proc.stdout
    assert [e[0] for e in evaluations(out)] == [0, 1, 2]
    header = (out / "designs.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["rule_seq", "reward", "opt_seed"]
    assert "reward_design" in header and "reward_height" in header
    assert len((out / "designs.csv").read_text().splitlines()) == 4


def test_runs_show_text(finished_run, capsys):
    out, _ = finished_run
    code, text, err = run(capsys, "runs", "show", out)
    assert code == 0, err
    assert "moghs" in text and "design,height" in text  # config
    assert "3 / 3 episodes (complete)" in text  # progress
    assert "hypervolume" in text
    members = db_rows(out, "SELECT design_key, rules, rewards FROM pareto")
    assert f"front      {len(members)} designs" in text
    for _, rules, _ in members:  # the front, one line per member
        assert ", ".join(map(str, json.loads(rules))) in text


def test_runs_show_json(finished_run, capsys):
    out, _ = finished_run
    code, text, err = run(capsys, "runs", "show", out, "--json")
    assert code == 0, err
    info = json.loads(text)
    assert info["settings"]["algo"] == "moghs"
    assert info["settings"]["tasks"] == ["design", "height"]
    assert info["settings"]["episodes"] == 3 and info["settings"]["evaluator"] == "mock"
    assert {k: str(v) for k, v in info["settings"]["algo_overrides"].items()} == \
        {"num_samples": "2", "opt_iter": "1"}
    assert info["episodes_done"] == 3
    assert info["hypervolume"] > 0
    assert set(info["seconds"]) == {"design", "evaluate", "learn"}
    pareto = info["pareto"]
    assert pareto and all(set(p) == {"design_key", "rules", "rewards"} for p in pareto)
    assert all(len(p["rewards"]) == 2 for p in pareto)
    keys = {e[1] for e in evaluations(out)}
    assert {p["design_key"] for p in pareto} <= keys


def test_resume_of_a_complete_run_is_a_no_op(finished_run, capsys):
    out, _ = finished_run
    before = snapshot(out)
    code, text, err = run(capsys, "resume", out, "--quiet")
    assert code == 0, err
    assert "complete" in text
    assert snapshot(out) == before


# ------------------------------------------------------------------ bad input

def test_unknown_algorithm(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, "search", "--algo", "nope", "--tasks", "design,height", "--episodes", 3,
                 "--mock", "--out", tmp_path / "r")
    assert_one_line_error(code, err, "unknown algorithm", "nope")
    assert not (tmp_path / "r").exists() and not (tmp_path / "runs").exists()


def test_unknown_task(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, "search", "--algo", "moghs", "--tasks", "design,nosuchtask",
                 "--episodes", 3, "--out", tmp_path / "r")
    assert_one_line_error(code, err, "nosuchtask")
    assert not (tmp_path / "r").exists() and not (tmp_path / "runs").exists()


def test_zero_episodes(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, "search", "--algo", "moghs", "--tasks", "design,height", "--episodes", 0,
                 "--mock", "--out", tmp_path / "r")
    assert_one_line_error(code, err, "episodes")
    assert not (tmp_path / "r").exists()


def test_ghs_weight_of_wrong_length(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, "search", "--algo", "ghs", "--tasks", "design,height", "--set",
                 "weight=1,2,3", "--out", tmp_path / "r")
    assert_one_line_error(code, err, "weight")
    assert not (tmp_path / "r").exists()


def test_ghs_two_tasks_without_weight(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, "search", "--algo", "ghs", "--tasks", "design,height", "--mock",
                 "--out", tmp_path / "r")
    assert_one_line_error(code, err, "one objective")


def test_unknown_setting(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, "search", "--tasks", "design,height", "--mock", "--set", "nosuch=1",
                 "--out", tmp_path / "r")
    assert_one_line_error(code, err, "nosuch")
    assert not (tmp_path / "r").exists()


def test_out_pointing_at_an_existing_run(finished_run, tmp_path, capsys):
    src, _ = finished_run
    path = tmp_path / "existing"
    shutil.copytree(src, path)
    before = snapshot(path)
    code, _, err = run(capsys, *SEARCH, "--out", path)
    assert_one_line_error(code, err, "already holds a run", "moghs resume")
    assert snapshot(path) == before


def test_out_pointing_at_a_non_empty_directory(tmp_path, capsys):
    path = tmp_path / "busy"
    path.mkdir()
    (path / "mine.txt").write_text("data")
    before = snapshot(path)
    code, _, err = run(capsys, *SEARCH, "--out", path)
    assert_one_line_error(code, err, "not an empty directory")
    assert snapshot(path) == before


def test_resume_on_a_non_run(tmp_path, capsys):
    (tmp_path / "x.txt").write_text("hello")
    before = snapshot(tmp_path)
    code, _, err = run(capsys, "resume", tmp_path)
    assert_one_line_error(code, err, "not a run directory")
    assert snapshot(tmp_path) == before


def test_resume_on_an_incompatible_version(finished_run, tmp_path, capsys):
    src, _ = finished_run
    path = tmp_path / "old"
    shutil.copytree(src, path)
    conn = sqlite3.connect(path / DB)
    with conn:
        conn.execute("UPDATE meta SET value='999' WHERE name='format_version'")
    conn.close()
    before = snapshot(path)
    code, _, err = run(capsys, "resume", path, "--quiet")
    assert_one_line_error(code, err, "incompatible version", "999")
    assert snapshot(path) == before
    code, _, err = run(capsys, "runs", "show", path)
    assert_one_line_error(code, err, "incompatible version")
    assert snapshot(path) == before


def test_runs_show_on_a_non_run(tmp_path, capsys):
    before = snapshot(tmp_path)
    code, _, err = run(capsys, "runs", "show", tmp_path)
    assert_one_line_error(code, err, "not a run directory")
    code, _, err = run(capsys, "runs", "show", tmp_path / "missing", "--json")
    assert_one_line_error(code, err, "not a run directory")
    assert snapshot(tmp_path) == before


def test_runs_compact(finished_run, tmp_path, capsys):
    src, _ = finished_run
    path = tmp_path / "copy"
    shutil.copytree(src, path)
    code, shown, err = run(capsys, "runs", "show", path, "--json")
    assert code == 0, err
    code, text, err = run(capsys, "runs", "compact", path)
    assert code == 0, err
    assert str(path) in text and "MB ->" in text and "(complete)" in text
    assert db_rows(path, "SELECT COUNT(*) FROM checkpoints") == [(0,)]
    code, again, err = run(capsys, "runs", "show", path, "--json")
    assert code == 0, err
    assert json.loads(again) == json.loads(shown)


def test_runs_compact_on_a_non_run_touches_nothing(finished_run, tmp_path, capsys):
    src, _ = finished_run
    path = tmp_path / "copy"
    shutil.copytree(src, path)
    before = snapshot(path)
    code, _, err = run(capsys, "runs", "compact", path, tmp_path / "missing")
    assert_one_line_error(code, err, "not a run directory")
    assert snapshot(path) == before


# ------------------------------------------------------------------ SIGKILL and resume

def _count(path: Path, table: str) -> int | None:
    try:
        conn = sqlite3.connect(f"file:{path / DB}?mode=ro", uri=True, timeout=2)
        try:
            return conn.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0]
        finally:
            conn.close()
    except sqlite3.Error:
        return None


def _created(path: Path) -> bool:
    try:
        conn = sqlite3.connect(f"file:{path / DB}?mode=ro", uri=True, timeout=2)
        try:
            return conn.execute("SELECT value FROM meta WHERE name='settings'").fetchone() is not None
        finally:
            conn.close()
    except sqlite3.Error:
        return False


def _wait(proc, until, timeout=120.0, poll=0.005) -> bool:
    """Poll until ``until()`` holds (True) or the process ends (False)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            return False
        if until():
            return True
        time.sleep(poll)
    raise AssertionError("the search made no progress")


# The most expensive test here: 35-45 s on a 2-core machine with one other busy process
# (every resume imports torch again). Not marked slow: it stays under a minute there.
def test_sigkill_at_random_moments_then_resume_loses_and_repeats_nothing(tmp_path):
    """Issue acceptance: SIGKILL a 12-episode search at least 5 times at random moments
    (seeded; some right after an evaluation was committed, i.e. before its episode
    record, some at random delays), resume each time, and compare with an uninterrupted
    run of the same settings."""
    ref_dir, run_dir = tmp_path / "reference", tmp_path / "killed"
    reference = subprocess.Popen(moghs_cmd(*KILL_SEARCH, "--out", ref_dir), env=ENV,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    rng = random.Random(1234)
    kills = []  # (mode, evaluations, episodes) at each kill
    exits = []
    proc = subprocess.Popen(moghs_cmd(*KILL_SEARCH, "--out", run_dir), env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # a kill before the run's database exists would only test the operating system
    assert _wait(proc, lambda: _created(run_dir)), proc.communicate()
    started = time.monotonic()
    modes = rng.sample(["after-evaluation", "after-episode", "random-delay"], 3)
    try:
        while True:
            in_window = sum(1 for _, ev, ep in kills if ev > ep)
            want_kill = len(kills) < 5 or (in_window == 0 and len(kills) < 10)
            if want_kill:
                evals_now = _count(run_dir, "evaluations") or 0
                if len(kills) < len(modes):
                    mode = modes[len(kills)]
                elif in_window == 0:
                    mode = "after-evaluation"
                else:
                    mode = rng.choice(["after-evaluation", "after-episode", "random-delay"])
                if mode in ("after-evaluation", "after-episode"):
                    # one or two new evaluations, so that the kills spread over the run
                    target = evals_now + rng.randint(1, 2)
                    alive = _wait(proc, lambda: (_count(run_dir, "evaluations") or 0) >= target)
                    if alive and mode == "after-episode":
                        # its episode record is committed: the next design phase runs
                        alive = _wait(proc, lambda: (_count(run_dir, "episodes") or 0) >= target)
                    if alive:
                        time.sleep(rng.uniform(0.0, 0.05) if mode == "after-evaluation"
                                   else rng.uniform(0.0, 0.5))
                else:
                    delay = rng.uniform(0.5, 4.0) - (time.monotonic() - started)
                    end = time.monotonic() + max(0.0, delay)
                    while proc.poll() is None and time.monotonic() < end:
                        time.sleep(0.01)
                if proc.poll() is None:
                    proc.send_signal(signal.SIGKILL)
                    proc.wait()
                    kills.append((mode, _count(run_dir, "evaluations"), _count(run_dir, "episodes")))
            else:
                proc.wait(timeout=600)
            out, err = proc.communicate()
            exits.append(proc.returncode)
            assert proc.returncode in (0, -signal.SIGKILL), err
            if proc.returncode == 0:
                break
            proc = subprocess.Popen(moghs_cmd("resume", run_dir, "--quiet"), env=ENV,
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            started = time.monotonic()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    ref_out, ref_err = reference.communicate(timeout=600)
    assert reference.returncode == 0, ref_err

    print(f"kills (mode, evaluations, episodes): {kills}; exits: {exits}")
    assert len(kills) >= 5, kills
    assert any(ev > ep for _, ev, ep in kills), \
        f"no kill landed between an evaluation commit and its episode commit: {kills}"
    got, want = evaluations(run_dir), evaluations(ref_dir)
    assert [e[0] for e in got] == list(range(12)), "an evaluation was lost or repeated"
    assert [e for e, in db_rows(run_dir, "SELECT episode FROM episodes ORDER BY episode")] == \
        list(range(12))
    assert got == want, "the interrupted run diverged from the uninterrupted one"
    assert db_rows(run_dir, "SELECT design_key, rules, rewards FROM pareto ORDER BY design_key") == \
        db_rows(ref_dir, "SELECT design_key, rules, rewards FROM pareto ORDER BY design_key")


def test_sigterm_stops_a_search_cleanly_and_it_resumes(tmp_path):
    """SIGTERM (kill, batch schedulers) ends a search like Ctrl-C: exit 130, a resume hint."""
    import signal
    import subprocess
    import sys
    import time
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "moghs.cli.main", "search", "--algo", "random", "--mock",
           "--tasks", "mock_a,mock_b", "--episodes", "100000", "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not (out / "designs.csv").exists():
            db = out / "run.sqlite"
            if db.exists():
                import sqlite3
                try:
                    n = sqlite3.connect(db, timeout=5).execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
                except sqlite3.OperationalError:
                    n = 0
                if n >= 3:
                    break
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert f"moghs resume {out}" in err
    assert (out / "designs.csv").exists()
