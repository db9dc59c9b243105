"""Run directories: the SQLite run store and its CSV exports (src/moghs/experiments/store.py)."""

from __future__ import annotations

import csv
import shutil
import sqlite3
from pathlib import Path

import pytest

from moghs.experiments.store import DB_NAME, FORMAT_VERSION, RunError, RunStore
from moghs.search import MemoryRecorder, SearchSettings, build, run_search

TASKS = ["a", "b"]


def settings(algo="random", episodes=4, **overrides):
    ov = dict(depth=15)
    if algo != "random":
        ov.update(num_samples=4, opt_iter=2, batch_size=8, torch_threads=1)
    if algo == "moghs":
        ov["num_weights"] = 3
    ov.update(overrides)
    return SearchSettings(algo=algo, tasks=list(TASKS), episodes=episodes, evaluator="mock",
                          algo_overrides=ov)


def fill(store: RunStore, s: SearchSettings, stop_after=None):
    algo, evaluator = build(s)
    archive = run_search(algo, evaluator, store, stop_after=stop_after)
    evaluator.close()
    return algo, archive


def _evaluated(recorder) -> list[tuple]:
    return [(e.key, e.rules, e.seeds, e.outcome.rewards) for e in recorder.evaluations()]


def snapshot(path: Path) -> dict[str, bytes]:
    """Every file under path with its bytes (SQLite's transient -wal/-shm files excluded)."""
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*"))
            if p.is_file() and not p.name.endswith(("-wal", "-shm"))}


@pytest.fixture(scope="module")
def moghs_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("store") / "run"
    s = settings("moghs", episodes=3)
    store = RunStore.create(path, s.to_json())
    algo, archive = fill(store, s)
    store.export_csv(TASKS, algo.config.invalid_reward)
    store.close()
    return path, s, archive


def test_create_open_round_trip(tmp_path):
    s = settings()
    store = RunStore.create(tmp_path / "r", s.to_json())
    assert (tmp_path / "r" / DB_NAME).is_file()
    assert store.episodes_done() == 0
    assert store.latest_checkpoint() is None
    assert store.evaluation(0) is None
    _, archive = fill(store, s)
    evals = store.evaluations()
    store.close()

    again = RunStore.open(tmp_path / "r")
    assert again.settings == s.to_json()
    assert SearchSettings.from_json(again.settings) == s
    assert again.meta("format_version") == str(FORMAT_VERSION)
    assert again.meta("moghs_version")
    assert again.episodes_done() == 4
    reread = again.evaluations()
    assert [(e.episode, e.key, e.rules, e.seeds, e.outcome.rewards) for e in reread] == \
        [(e.episode, e.key, e.rules, e.seeds, e.outcome.rewards) for e in evals]
    assert [e.episode for e in again.evaluations(upto=1)] == [0, 1]
    assert again.evaluation(2).key == evals[2].key
    episode, blob = again.latest_checkpoint()
    assert episode == 3 and isinstance(blob, bytes) and blob
    assert sorted((k, tuple(r), tuple(v)) for k, r, v in again.pareto_members()) == \
        sorted((k, tuple(r), tuple(v)) for k, r, v in archive.members())
    assert [e for e, _ in again.episode_records(10)] == [0, 1, 2, 3]
    infos = again.episode_infos()
    assert [e for e, _, _ in infos] == [0, 1, 2, 3]
    assert all(set(t) == {"design", "evaluate", "learn"} for _, _, t in infos)
    again.set_meta("note", "hello")
    assert again.meta("note") == "hello"
    assert again.meta("missing") is None
    again.close()


def test_store_resume_equals_memory_run(tmp_path):
    """The store as recorder: a run continued from the database (JSON episode records)
    reproduces an uninterrupted in-memory run."""
    s = settings("moghs", episodes=4)
    memory = MemoryRecorder()
    algo, evaluator = build(s)
    run_search(algo, evaluator, memory)
    store = RunStore.create(tmp_path / "r", s.to_json())
    fill(store, s, stop_after=2)
    store.close()
    store = RunStore.open(tmp_path / "r")
    fill(store, s)
    assert _evaluated(store) == _evaluated(memory)
    store.close()


def test_wal_journal_mode(moghs_run):
    path, _, _ = moghs_run
    store = RunStore.open(path)
    assert store.conn.execute("PRAGMA journal_mode").fetchone()[0].lower() == "wal"
    store.close()
    # persistent in the file: a plain connection sees WAL too
    conn = sqlite3.connect(path / DB_NAME)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0].lower() == "wal"
    conn.close()


def test_create_refuses_an_existing_run(moghs_run, tmp_path):
    src, s, _ = moghs_run
    path = tmp_path / "copy"
    shutil.copytree(src, path)
    before = snapshot(path)
    with pytest.raises(RunError, match="already holds a run"):
        RunStore.create(path, s.to_json())
    assert snapshot(path) == before


def test_create_refuses_a_non_empty_directory(tmp_path):
    path = tmp_path / "stuff"
    path.mkdir()
    (path / "notes.txt").write_text("keep me\n")
    (path / "sub").mkdir()
    (path / "sub" / "data.bin").write_bytes(b"\x00\x01\x02")
    before = snapshot(path)
    with pytest.raises(RunError, match="not an empty directory"):
        RunStore.create(path, settings().to_json())
    assert snapshot(path) == before
    assert not (path / DB_NAME).exists()
    # a file where the directory should be
    f = tmp_path / "afile"
    f.write_text("x")
    with pytest.raises(RunError):
        RunStore.create(f, settings().to_json())
    assert f.read_text() == "x"


def test_create_accepts_an_empty_directory(tmp_path):
    path = tmp_path / "empty"
    path.mkdir()
    RunStore.create(path, settings().to_json()).close()
    RunStore.open(path).close()


def test_open_refuses_a_non_run_directory(tmp_path):
    (tmp_path / "x.txt").write_text("hello")
    before = snapshot(tmp_path)
    with pytest.raises(RunError, match="not a run directory") as info:
        RunStore.open(tmp_path)
    assert "\n" not in str(info.value)
    assert snapshot(tmp_path) == before
    with pytest.raises(RunError):
        RunStore.open(tmp_path / "does-not-exist")


def test_open_refuses_a_garbage_database(tmp_path):
    (tmp_path / DB_NAME).write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(RunError) as info:
        RunStore.open(tmp_path)
    assert "\n" not in str(info.value)


def test_open_refuses_another_format_version(moghs_run, tmp_path):
    src, _, _ = moghs_run
    path = tmp_path / "old"
    shutil.copytree(src, path)
    conn = sqlite3.connect(path / DB_NAME)
    with conn:
        conn.execute("UPDATE meta SET value=? WHERE name='format_version'", (str(FORMAT_VERSION + 1),))
    conn.close()
    before = snapshot(path)
    with pytest.raises(RunError, match="incompatible version") as info:
        RunStore.open(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert str(FORMAT_VERSION + 1) in msg
    assert snapshot(path) == before


def test_export_csv(moghs_run):
    path, s, archive = moghs_run
    designs, pareto = path / "designs.csv", path / "pareto.csv"
    assert designs.is_file() and pareto.is_file()
    with designs.open(newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    assert header[:3] == ["rule_seq", "reward", "opt_seed"]  # RoboGrammar-compatible
    for t in TASKS:
        assert f"reward_{t}" in header and f"opt_seed_{t}" in header and f"w_{t}" in header
    assert len(rows) == 1 + 3
    store = RunStore.open(path)
    evals = store.evaluations()
    col = {name: i for i, name in enumerate(header)}
    for row, ev in zip(rows[1:], evals):
        assert row[0] == str(list(ev.rules))
        assert int(row[2]) == ev.seeds[0]
        assert int(row[col["episode"]]) == ev.episode
        assert row[col["design_key"]] == ev.key
        vec = [float(row[col[f"reward_{t}"]]) for t in TASKS]
        assert vec == pytest.approx(list(ev.outcome.vector(-2.0)))
        w = [float(row[col[f"w_{t}"]]) for t in TASKS]
        assert sum(w) == pytest.approx(1.0, abs=1e-6)
        assert float(row[1]) == pytest.approx(sum(a * b for a, b in zip(w, vec)))
    with pareto.open(newline="") as f:
        prow = list(csv.reader(f))
    assert prow[0][:2] == ["rule_seq", "design_key"]
    assert prow[0][2:] == [f"reward_{t}" for t in TASKS]
    assert {r[1] for r in prow[1:]} == set(archive.keys())
    store.close()


def test_export_csv_single_objective_reward_column(tmp_path):
    s = SearchSettings(algo="random", tasks=["a"], episodes=2, evaluator="mock",
                       algo_overrides={"depth": 15})
    store = RunStore.create(tmp_path / "r", s.to_json())
    algo, _ = fill(store, s)
    designs, _ = store.export_csv(["a"], algo.config.invalid_reward)
    with designs.open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2
    for row in rows:
        assert float(row["reward"]) == float(row["reward_a"])
        assert row["opt_seed"] == row["opt_seed_a"]
    store.close()


# ------------------------------------------------------------------ compaction

def _content(store: RunStore):
    """What metrics, reports and exports read from a run."""
    return ([(e.episode, e.key, e.rules, e.seeds, e.outcome.rewards, e.outcome.valid)
             for e in store.evaluations()], store.episode_infos(), sorted(store.pareto_members()))


def test_compact_of_a_complete_run_keeps_what_metrics_read(moghs_run, tmp_path):
    src, s, _ = moghs_run
    path = tmp_path / "copy"
    shutil.copytree(src, path)
    store = RunStore.open(path)
    want = _content(store)
    assert store.latest_checkpoint() is not None
    before, after = store.compact()
    assert after < before
    assert store.conn.execute("SELECT COUNT(*) FROM checkpoints").fetchone()[0] == 0
    assert all(rec == {} for _, rec in store.episode_records(s.episodes))
    store.close()
    again = RunStore.open(path)
    assert _content(again) == want
    assert again.episodes_done() == s.episodes
    again.close()


def test_compact_of_a_compact_run_leaves_its_bytes_alone(moghs_run, tmp_path):
    """A committed, compact database must not show as modified after a second compact."""
    src, _, _ = moghs_run
    path = tmp_path / "copy"
    shutil.copytree(src, path)
    store = RunStore.open(path)
    store.compact()
    store.close()
    db = path / "run.sqlite"
    first = db.read_bytes()
    store = RunStore.open(path)
    before, after = store.compact()
    store.close()
    assert before == after
    assert db.read_bytes() == first


@pytest.mark.parametrize("every", [1, 2])
def test_compact_of_an_unfinished_run_still_resumes_exactly(tmp_path, every):
    """The latest checkpoint and the records it replays survive; later records
    (re-run on resume anyway) and history checkpoints go."""
    s = settings("moghs", episodes=6)
    memory = MemoryRecorder()
    algo, evaluator = build(s)
    run_search(algo, evaluator, memory)
    evaluator.close()
    store = RunStore.create(tmp_path / "r", s.to_json())
    algo, evaluator = build(s)
    run_search(algo, evaluator, store, stop_after=3, checkpoint_every=every)
    evaluator.close()
    kept = store.latest_checkpoint()[0]
    assert kept == (2 if every == 1 else 1)
    store.compact()
    assert store.latest_checkpoint()[0] == kept
    records = dict(store.episode_records(10))
    assert all(records[e] != {} for e in range(kept + 1))
    assert all(records[e] == {} for e in range(kept + 1, 3))
    store.close()
    store = RunStore.open(tmp_path / "r")
    fill(store, s)
    assert _evaluated(store) == _evaluated(memory)
    store.close()
