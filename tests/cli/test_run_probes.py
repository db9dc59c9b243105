"""Regressions for what probing a run directory found: settings refused only after the run
existed, tracebacks where one line belongs (unwritable or full disks, damaged databases),
read-only mounts, and checkpoints that were unpickled.

Every failure must be one ``moghs: error:`` line, and a bad setting must leave nothing
on disk. The mount tests need root and mount rights (CI has both); elsewhere they skip.
"""

from __future__ import annotations

import os
import pickle
import shutil
import sqlite3
import subprocess
import zlib
from pathlib import Path

import pytest

from cli_helpers import SEARCH, run
from cli_helpers import assert_one_line_error as one_line_error
from conftest import stored_evaluations
from moghs.cli.main import main
from moghs.experiments.store import RunStore
from moghs.search import SearchSettings, build, run_search



@pytest.fixture(scope="module")
def made_run(tmp_path_factory):
    """A finished 4-episode run and an unfinished one (2 of 6 episodes, resumable)."""
    root = tmp_path_factory.mktemp("runs")
    assert main([*SEARCH, "--episodes", "4", "--out", str(root / "done")]) == 0
    settings = SearchSettings(algo="moghs", tasks=["design", "height"], episodes=6,
                              evaluator="mock", workers=1, algo_overrides=dict(
                                  num_samples=2, opt_iter=1, batch_size=4, torch_threads=1))
    store = RunStore.create(root / "half", settings.to_json())
    algo, evaluator = build(settings)
    run_search(algo, evaluator, store, stop_after=2)
    store.close()
    return root


def copy_run(made_run, name, tmp_path) -> Path:
    dst = tmp_path / name
    shutil.copytree(made_run / name, dst)
    return dst


# ------------------------------------------------------------------ settings before anything is written

@pytest.mark.parametrize("extra, fragment", [
    (["--seed", "-1"], "field 'seed' must be between 0 and"),
    (["--seed", "99999999999999999999"], "field 'seed' must be between 0 and"),
    (["--set", "lr=nan"], "field 'lr' must be a finite number above 0"),
    (["--set", "lr=-1"], "field 'lr' must be a finite number above 0"),
    (["--set", "eps_schedule=foo"], "field 'eps_schedule' must be one of exp, linear"),
    (["--set", "eps_start=2"], "field 'eps_start' must be a probability in [0, 1]"),
    (["--set", "invalid_reward=inf"], "field 'invalid_reward' must be a finite number"),
    (["--planner-set", "kappa=nan"], "kappa"),
    (["--checkpoint-every", "0"], "checkpoint_every"),
])
def test_a_bad_setting_is_refused_before_the_run_exists(capsys, tmp_path, extra, fragment):
    out = tmp_path / "run"
    code, _, err = run(capsys, *SEARCH, "--episodes", "3", *extra, "--out", out)
    one_line_error(code, err, fragment)
    assert not out.exists()


def test_workers_above_the_cores_are_lowered_with_a_warning(capsys, tmp_path):
    code, _, err = run(capsys, *SEARCH[:-2], "--workers", "100000", "--episodes", "1",
                       "--out", tmp_path / "run")
    assert code == 0, err
    assert f"using {os.cpu_count()}" in err and "Traceback" not in err


# ------------------------------------------------------------------ disks that refuse writes

def test_out_under_a_regular_file_is_one_line(capsys, tmp_path):
    (tmp_path / "file").write_text("x")
    code, _, err = run(capsys, *SEARCH, "--episodes", "2", "--out", tmp_path / "file" / "run")
    one_line_error(code, err, "cannot create the run there")


def _mount(*args) -> bool:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    return subprocess.run(["mount", *args], capture_output=True).returncode == 0


@pytest.fixture
def tiny_disk(tmp_path):
    """An 8 MB tmpfs: a run (about 1.5 MB of checkpoint per episode) fills it in a few episodes."""
    d = tmp_path / "disk"
    d.mkdir()
    if not _mount("-t", "tmpfs", "-o", "size=8m", "tmpfs", str(d)):
        pytest.skip("cannot mount a tmpfs here (needs root and mount rights)")
    yield d
    subprocess.run(["umount", "-l", str(d)], check=False)


def test_a_full_disk_stops_the_search_with_one_line_and_it_resumes_exactly(capsys, tiny_disk,
                                                                          tmp_path):
    run_dir, budget = tiny_disk / "run", 14
    code, _, err = run(capsys, *SEARCH, "--episodes", budget, "--out", run_dir)
    line = one_line_error(code, err, "could not write", "intact (", f"moghs resume {run_dir}")
    assert "disk is full" in line or "No space left on device" in line
    assert "designs.csv" not in line  # the export after the failure does not hide its cause
    done = int(line.split("intact (")[1].split(" episodes")[0])
    assert 1 <= done < budget
    assert _mount("-o", "remount,size=256m", str(tiny_disk))  # free the disk
    code, _, err = run(capsys, "resume", run_dir, "--quiet")
    assert code == 0, err
    assert main([*SEARCH, "--episodes", str(budget), "--out", str(tmp_path / "straight")]) == 0

    assert len(stored_evaluations(run_dir)) == budget
    assert stored_evaluations(run_dir) == stored_evaluations(tmp_path / "straight")


@pytest.fixture
def read_only_copy(made_run, tmp_path):
    src = copy_run(made_run, "done", tmp_path)
    for p in src.glob("run.sqlite-*"):
        p.unlink()
    ro = tmp_path / "ro"
    ro.mkdir()
    if not (_mount("--bind", str(src), str(ro)) and _mount("-o", "remount,bind,ro", str(ro))):
        subprocess.run(["umount", str(ro)], check=False)
        pytest.skip("cannot make a read-only bind mount here (needs root and mount rights)")
    yield ro
    subprocess.run(["umount", "-l", str(ro)], check=False)


def test_reading_commands_open_a_run_on_a_read_only_mount(capsys, read_only_copy, tmp_path):
    code, out, err = run(capsys, "runs", "show", read_only_copy)
    assert code == 0, err
    assert "4 / 4 episodes (complete)" in out
    code, out, err = run(capsys, "report", read_only_copy, "-o", tmp_path / "rep", "--no-video")
    assert code == 0, err
    assert (tmp_path / "rep" / "index.html").is_file()
    assert sorted(p.name for p in read_only_copy.iterdir()) == sorted(
        ["run.sqlite", "designs.csv", "pareto.csv", "run.lock"] if (read_only_copy / "run.lock").exists()
        else ["run.sqlite", "designs.csv", "pareto.csv"])


# ------------------------------------------------------------------ damage found after opening

def _damage_settings(db):
    db.execute("UPDATE meta SET value = '{not json' WHERE name = 'settings'")


def _drop_evaluations(db):
    db.execute("DROP TABLE evaluations")


def _nan_reward(db):
    db.execute("UPDATE evaluations SET rewards = '[NaN, 1.0]' WHERE episode = 1")


def _bad_record(db):
    db.execute("UPDATE episodes SET record = ? WHERE episode = 0", (b"garbage",))


def _drop_front(db):
    db.execute("DROP TABLE pareto")


def _nan_front(db):
    db.execute("UPDATE pareto SET rewards = '[NaN, 1.0]'")


SHOW = ["runs", "show", "RUN"]
REPORT = ["report", "RUN", "-o", "REPORT", "--no-video"]


@pytest.mark.parametrize("damage, fragment, command", [
    (_damage_settings, "the run's settings is not valid", SHOW),
    (_damage_settings, "the run's settings is not valid", REPORT),
    (_drop_front, "cannot read the Pareto front", SHOW),
    (_nan_front, "has rewards [nan, 1.0]; expected finite numbers", SHOW),
    (_drop_evaluations, "cannot read the evaluations", REPORT),
    (_nan_reward, "episode 1 has rewards", REPORT),
])
def test_damage_is_one_line_for_reading_commands(capsys, made_run, tmp_path, damage, fragment,
                                                 command):
    run_dir = copy_run(made_run, "done", tmp_path)
    conn = sqlite3.connect(run_dir / "run.sqlite")
    with conn:
        damage(conn)
    conn.close()
    names = {"RUN": str(run_dir), "REPORT": str(tmp_path / "report")}
    code, _, err = run(capsys, *[names.get(c, c) for c in command])
    one_line_error(code, err, fragment)


def test_a_malformed_page_is_one_line(capsys, made_run, tmp_path):
    run_dir = copy_run(made_run, "done", tmp_path)
    db = run_dir / "run.sqlite"
    conn = sqlite3.connect(db)
    conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    conn.close()
    data = bytearray(db.read_bytes())
    page = 4096
    for i in range(2 * page + 100, min(len(data), 6 * page)):  # wreck pages 3-6, keep the header
        data[i] = 0xA5
    db.write_bytes(bytes(data))
    code, _, err = run(capsys, "runs", "show", run_dir)
    one_line_error(code, err, str(db))


def test_a_corrupt_episode_record_is_one_line_on_resume(capsys, made_run, tmp_path):
    run_dir = copy_run(made_run, "half", tmp_path)
    conn = sqlite3.connect(run_dir / "run.sqlite")
    with conn:
        _bad_record(conn)
    conn.close()
    code, _, err = run(capsys, "resume", run_dir, "--quiet")
    one_line_error(code, err, "the record of episode 0 is corrupt")


def test_a_damaged_checkpoint_is_one_line_on_resume(capsys, made_run, tmp_path):
    run_dir = copy_run(made_run, "half", tmp_path)
    conn = sqlite3.connect(run_dir / "run.sqlite")
    with conn:
        blob = conn.execute("SELECT state FROM checkpoints WHERE slot = 0").fetchone()[0]
        conn.execute("UPDATE checkpoints SET state = ? WHERE slot = 0", (blob[:len(blob) // 2],))
    conn.close()
    code, _, err = run(capsys, "resume", run_dir, "--quiet")
    one_line_error(code, err, "the checkpoint is damaged")


# ------------------------------------------------------------------ received run directories

class _Payload:
    """Unpickling this writes a file: what a hostile run directory would do."""

    def __init__(self, target: Path):
        self.target = str(target)

    def __reduce__(self):
        return (Path.write_text, (Path(self.target), "pwned"))


def _plant(run_dir: Path, target: Path, where: str) -> None:
    conn = sqlite3.connect(run_dir / "run.sqlite")
    evil = pickle.dumps({"rng": _Payload(target)})
    with conn:
        if where == "pickle-checkpoint":
            conn.execute("INSERT OR REPLACE INTO checkpoints VALUES (0, 1, ?)", (evil,))
        elif where == "torch-checkpoint":  # the new format's magic, then a torch file with the payload
            import io

            import torch

            from moghs.search.checkpoint import MAGIC
            buf = io.BytesIO()
            torch.save({"rng": _Payload(target)}, buf)
            conn.execute("INSERT OR REPLACE INTO checkpoints VALUES (0, 1, ?)",
                         (MAGIC + buf.getvalue(),))
        elif where == "record":
            conn.execute("UPDATE episodes SET record = ? WHERE episode = 0", (zlib.compress(evil),))
        conn.execute("INSERT OR REPLACE INTO checkpoints VALUES (100, 1, ?)", (evil,))
    conn.close()


@pytest.mark.parametrize("where", ["pickle-checkpoint", "torch-checkpoint", "record"])
def test_a_malicious_run_directory_executes_nothing(capsys, made_run, tmp_path, where):
    target = tmp_path / "pwned.txt"
    for name in ("half", "done"):
        run_dir = copy_run(made_run, name, tmp_path / where)
        _plant(run_dir, target, where)
        exp = tmp_path / where / f"exp-{name}"
        (exp / "runs").mkdir(parents=True)
        shutil.copytree(run_dir, exp / "runs" / "moghs-s0")
        (exp / "compare.json").write_text(
            '{"combo": "design-height", "tasks": ["design", "height"], "algos": ["moghs"], '
            '"seeds": [0], "episodes": 4, "evaluator": "mock", "workers": 1, '
            '"algo_overrides": {"num_samples": 2, "opt_iter": 1, "batch_size": 4, '
            '"torch_threads": 1}}')
        for argv in (["resume", run_dir, "--quiet"], ["runs", "show", run_dir],
                     ["metrics", exp, "--no-plots"],
                     ["report", run_dir, "-o", tmp_path / where / f"rep-{name}", "--no-video"]):
            run(capsys, *argv)
            assert not target.exists(), (where, name, argv)
    if where != "record":
        code, _, err = run(capsys, "resume", copy_run(made_run, "half", tmp_path / "again"),
                           "--quiet")
        assert code == 0  # an honest run still resumes


def test_a_format_1_run_with_a_pickled_checkpoint_is_refused_on_resume_but_still_read(
        capsys, made_run, tmp_path):
    run_dir = copy_run(made_run, "half", tmp_path)
    conn = sqlite3.connect(run_dir / "run.sqlite")
    with conn:
        conn.execute("UPDATE meta SET value = '1' WHERE name = 'format_version'")
        conn.execute("UPDATE checkpoints SET state = ? WHERE slot = 0", (pickle.dumps({"rng": 1}),))
    conn.close()
    code, _, err = run(capsys, "resume", run_dir, "--quiet")
    one_line_error(code, err, "is a pickle", "not loaded", "cannot be resumed")
    code, out, err = run(capsys, "runs", "show", run_dir)
    assert code == 0, err and "2 / 6 episodes" in out
