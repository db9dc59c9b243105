"""The run store with batched episodes (src/moghs/experiments/store.py, run format 3).

Format 3 keys evaluations by (episode, slot). Runs of formats 1 and 2 (one evaluation per
episode, no slot column) must still read, as slot 0, and a format 2 run must still
resume, in its own table. Every run here uses the mock evaluator and tiny settings.
"""

from __future__ import annotations

import csv
import shutil
import sqlite3

import pytest

from moghs.experiments.runs import drive, open_or_create, read_run
from moghs.experiments.store import (DB_NAME, FORMAT_VERSION, READABLE_FORMATS, RunStore,
                                     RunWriteError)
from moghs.search import MemoryRecorder, SearchSettings, build, run_search

B = 3
TASKS = ["a", "b"]
NET = dict(num_samples=3, opt_iter=2, batch_size=8, depth=15, torch_threads=1, num_weights=3)


def settings(batch=B, episodes=4, algo="moghs"):
    ov = dict(NET) if algo == "moghs" else {"depth": 15}
    return SearchSettings(algo=algo, tasks=list(TASKS), episodes=episodes, evaluator="mock",
                          workers=1, batch=batch, algo_overrides=ov)


def fill(store, s, stop_after=None):
    algo, evaluator = build(s)
    try:
        run_search(algo, evaluator, store, stop_after=stop_after)
    finally:
        evaluator.close()
    return algo


def rows(recorder):
    return [(e.episode, e.slot, e.key, e.rules, e.seeds, e.outcome.rewards)
            for e in recorder.evaluations()]


@pytest.fixture(scope="module")
def memory_run():
    """The uninterrupted batched run, in memory."""
    recorder = MemoryRecorder()
    fill(recorder, settings())
    return recorder


@pytest.fixture(scope="module")
def batched_run(tmp_path_factory, memory_run):
    path = tmp_path_factory.mktemp("batched") / "run"
    s = settings()
    store = RunStore.create(path, s.to_json())
    algo = fill(store, s)
    store.export_csv(TASKS, algo.config.invalid_reward)
    store.close()
    return path


def test_format_3_keys_evaluations_by_episode_and_slot(batched_run, memory_run):
    assert FORMAT_VERSION == 3 and READABLE_FORMATS == ("1", "2", "3")
    store = RunStore.open(batched_run, readonly=True)
    assert store.format_version == 3
    assert rows(store) == rows(memory_run)
    assert [(e.episode, e.slot) for e in store.evaluations()] == [
        (e, s) for e in range(4) for s in range(B)]
    assert [e.slot for e in store.episode_evaluations(2)] == [0, 1, 2]
    assert store.evaluation(2, 1).key == memory_run.evals[2, 1].key
    assert store.evaluation(2).key == memory_run.evals[2, 0].key
    assert store.evaluation(2, B) is None and store.episode_evaluations(9) == []
    assert [e.episode for e in store.evaluations(upto=1)] == [0, 0, 0, 1, 1, 1]
    assert store.episodes_done() == 4  # episodes, not evaluations
    # the episode info covers the batch: one entry per slot
    infos = store.episode_infos()
    assert all(len(info["slots"]) == B for _, info, _ in infos)
    conn = sqlite3.connect(batched_run / DB_NAME)
    with pytest.raises(sqlite3.IntegrityError):  # one row per (episode, slot)
        conn.execute("INSERT INTO evaluations SELECT * FROM evaluations WHERE episode=0 AND slot=1")
    conn.close()
    store.close()


def test_a_batched_run_s_csv_has_a_slot_column_and_each_slot_s_weight(batched_run):
    store = RunStore.open(batched_run, readonly=True)
    infos = {e: info for e, info, _ in store.episode_infos()}
    evals = store.evaluations()
    store.close()
    with (batched_run / "designs.csv").open(newline="") as f:
        table = list(csv.DictReader(f))
    assert len(table) == len(evals) == 4 * B
    assert list(table[0])[-1] == "slot"
    for row, ev in zip(table, evals):
        assert (int(row["episode"]), int(row["slot"]), row["design_key"]) == (ev.episode, ev.slot, ev.key)
        weight = infos[ev.episode]["slots"][ev.slot]["weight"]
        assert [float(row[f"w_{t}"]) for t in TASKS] == pytest.approx(weight)


def test_a_run_of_one_design_per_episode_keeps_its_csv_columns(tmp_path):
    s = settings(batch=1, episodes=2, algo="random")
    store = RunStore.create(tmp_path / "r", s.to_json())
    algo = fill(store, s)
    designs, _ = store.export_csv(TASKS, algo.config.invalid_reward)
    store.close()
    header = designs.read_text().splitlines()[0].split(",")
    assert header[-3:] == ["num_samples", "valid", "reason"]


def test_read_run_counts_evaluations_and_cuts_at_episodes(batched_run):
    summary = read_run(batched_run)
    assert summary.batch == B and summary.episodes_done == 4
    assert summary.vectors.shape == (4 * B, 2) and len(summary.keys) == 4 * B
    assert len(summary.episode_seconds) == 4
    short = summary.truncated(2)
    assert short.episodes_done == 2 and len(short.vectors) == 2 * B
    assert short.keys == summary.keys[:2 * B] and len(short.episode_seconds) == 2


@pytest.mark.parametrize("kept", [(0,), (0, 2), (1,)])
def test_a_store_killed_inside_a_batch_resumes_exactly(tmp_path, memory_run, kept):
    """The SQLite store as the recorder of a kill inside episode 2's batch: the slots in
    ``kept`` were committed, the others, its record and its checkpoint were not."""
    s = settings()
    store = RunStore.create(tmp_path / "r", s.to_json())
    fill(store, s, stop_after=2)
    episode, blob = store.latest_checkpoint()
    assert episode == 1
    fill(store, s, stop_after=1)
    missing = [slot for slot in range(B) if slot not in kept]
    with store.conn:
        store.conn.execute("DELETE FROM episodes WHERE episode = 2")
        store.conn.execute("UPDATE checkpoints SET episode = ?, state = ? WHERE slot = 0",
                           (episode, blob))
        store.conn.executemany("DELETE FROM evaluations WHERE episode = 2 AND slot = ?",
                               [(slot,) for slot in missing])
    store.close()
    store = RunStore.open(tmp_path / "r")
    assert [e.slot for e in store.episode_evaluations(2)] == list(kept)
    fill(store, s)
    assert rows(store) == rows(memory_run)
    store.close()


# ------------------------------------------------------------------ older formats

def _to_format_2(path):
    """Rewrite a run's evaluations table as format 2 had it (episode the key, no slot)."""
    conn = sqlite3.connect(path / DB_NAME)
    with conn:
        conn.executescript("""
            CREATE TABLE old (
                episode INTEGER PRIMARY KEY, design_key TEXT NOT NULL, rules TEXT NOT NULL,
                rewards TEXT NOT NULL, reasons TEXT NOT NULL, seeds TEXT NOT NULL,
                valid INTEGER NOT NULL, seconds REAL NOT NULL, physics_steps INTEGER NOT NULL,
                created REAL NOT NULL);
            INSERT INTO old SELECT episode, design_key, rules, rewards, reasons, seeds, valid,
                seconds, physics_steps, created FROM evaluations;
            DROP TABLE evaluations;
            ALTER TABLE old RENAME TO evaluations;
            UPDATE meta SET value = '2' WHERE name = 'format_version';""")
        settings = conn.execute("SELECT value FROM meta WHERE name = 'settings'").fetchone()[0]
        # settings stored before batches have no batch
        conn.execute("UPDATE meta SET value = ? WHERE name = 'settings'",
                     (settings.replace(', "batch": 1', ""),))
    conn.close()


def test_a_format_2_run_reads_as_slot_0_and_resumes_in_its_own_table(tmp_path):
    s = settings(batch=1, episodes=5)
    memory = MemoryRecorder()
    fill(memory, s)
    path = tmp_path / "old"
    store = RunStore.create(path, s.to_json())
    fill(store, s, stop_after=2)
    store.close()
    _to_format_2(path)
    store = RunStore.open(path)
    assert store.format_version == 2 and "batch" not in store.settings
    assert [(e.episode, e.slot) for e in store.evaluations()] == [(0, 0), (1, 0)]
    assert store.evaluation(1).key == memory.evals[1, 0].key
    # continued by this version: same run, same experiment, the old table and format kept
    old = SearchSettings.from_json(store.settings)
    assert old.batch == 1
    store.close()
    store = open_or_create(path, s)  # the same experiment as a B = 1 run of today
    drive(store, old)
    assert rows(store) == rows(memory)
    assert store.meta("format_version") == "2"
    columns = [r[1] for r in store.conn.execute("PRAGMA table_info(evaluations)")]
    assert "slot" not in columns
    with pytest.raises(RunWriteError, match="format 2, which holds one evaluation per episode; "
                                            "it cannot take slot 1"):
        store.record_evaluation(9, 1, None, None)
    store.close()


def test_a_batched_run_is_another_experiment_than_its_b_1_twin(tmp_path):
    from moghs.experiments.store import RunError
    s = settings(batch=1, episodes=2, algo="random")
    RunStore.create(tmp_path / "r", s.to_json()).close()
    with pytest.raises(RunError, match="batch: 1 there, 3 asked"):
        open_or_create(tmp_path / "r", settings(batch=3, episodes=2, algo="random"))


def test_the_committed_format_1_run_reads_as_slot_0(tmp_path):
    from pathlib import Path
    src = Path(__file__).resolve().parents[2] / "results" / "design-height-2000" / "runs" / "random-s0"
    if not (src / DB_NAME).is_file():
        pytest.skip("results/ is not in this checkout")
    path = tmp_path / "run"
    shutil.copytree(src, path)
    store = RunStore.open(path, readonly=True)
    assert store.format_version == 1
    evals = store.evaluations()
    assert len(evals) == 2000 and all(e.slot == 0 for e in evals)
    assert [e.episode for e in evals] == list(range(2000))
    assert [e.slot for e in store.episode_evaluations(7)] == [0]
    store.close()
    assert read_run(path).batch == 1
