"""Run directories: one SQLite database (WAL) per run, plus CSV exports.

Everything a run needs to be inspected or continued lives in ``run.sqlite``:
its settings, every evaluation (committed the moment it finishes), every
episode record, the latest checkpoint (network, optimiser, RNG states; the
design DAG is rebuilt from the episode records) and the Pareto archive.
WAL journaling keeps each commit atomic and durable when the process is
killed at any moment, and lets ``moghs runs show`` read a run in progress.

Format 3 keys evaluations by (episode, slot): an episode of a batched run
(``--batch B``) evaluates B designs, slots 0..B-1, each committed as it finishes.
Format 2 stores checkpoints as data (search/checkpoint.py), never pickles;
format 1 runs are still read (runs show, metrics, report) but their pickled
checkpoints are never loaded. Runs of formats 1 and 2 have one evaluation per
episode (no slot column): they read as slot 0, and a format 2 run continued by
this version keeps its format and its table (its settings have no batch, so
B = 1 and only slot 0 is ever written). A run records the world version it was created
with (``moghs.sim.world.WORLD_VERSION``: which physics its rewards come from) in
a ``world_version`` meta row; runs made before that row existed, of either
format, read as world version 1. Readers open the database read-only
(:meth:`RunStore.open` with ``readonly=True``), so a run on a read-only mount
or in a received archive can be inspected without writing a byte.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import sqlite3
import time
import weakref
import zlib
from pathlib import Path
from typing import Iterable

from moghs.errors import MoghsError
from moghs import __version__
from moghs.search.evaluator import EvalOutcome
from moghs.search.pareto import ParetoArchive
from moghs.search.run import StoredEvaluation, slot_info
from moghs.sim import world as _world

DB_NAME = "run.sqlite"
FORMAT_VERSION = 3
# format 1: pickled checkpoints, never loaded; formats 1 and 2: one evaluation per episode
READABLE_FORMATS = ("1", "2", "3")
SLOTTED_FORMAT = 3  # the first format whose evaluations have a slot
HISTORY_EVERY = 100  # also keep the checkpoint of every 100th episode
UNRECORDED_WORLD_VERSION = 1  # runs made before runs recorded a world version


def current_world_version() -> int:
    """The world version this moghs simulates (read at call time, so tests can change it)."""
    return int(_world.WORLD_VERSION)

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (name TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS evaluations (
    episode INTEGER NOT NULL, slot INTEGER NOT NULL, design_key TEXT NOT NULL,
    rules TEXT NOT NULL, rewards TEXT NOT NULL, reasons TEXT NOT NULL, seeds TEXT NOT NULL,
    valid INTEGER NOT NULL, seconds REAL NOT NULL, physics_steps INTEGER NOT NULL,
    created REAL NOT NULL, PRIMARY KEY (episode, slot));
CREATE TABLE IF NOT EXISTS episodes (
    episode INTEGER PRIMARY KEY, info TEXT NOT NULL, record BLOB NOT NULL,
    timings TEXT NOT NULL, front_size INTEGER NOT NULL, created REAL NOT NULL);
CREATE TABLE IF NOT EXISTS checkpoints (slot INTEGER PRIMARY KEY, episode INTEGER NOT NULL,
    state BLOB NOT NULL);
CREATE TABLE IF NOT EXISTS pareto (design_key TEXT PRIMARY KEY, rules TEXT NOT NULL,
    rewards TEXT NOT NULL);
"""


def _wal_size(db: Path) -> int:
    wal = db.with_name(db.name + "-wal")
    return wal.stat().st_size if wal.exists() else 0


class RunError(MoghsError, ValueError):
    """A directory that is not a run, or one this version cannot read."""


class RunBusyError(RunError):
    """Another process is driving this run right now."""


class RunDamagedError(RunError):
    """The database opened but part of it cannot be read as a run."""


class RunWriteError(RunError):
    """A commit failed (disk full, unwritable, ...); everything committed before it is intact."""


LOCK_NAME = "run.lock"

# The run locks this process holds. A forked child (a design worker, a pool worker) would
# otherwise share each lock's open file description and so keep the run locked after the
# driver is killed, and `moghs resume` would refuse it while an orphaned child lives. Weak,
# so that a store dropped without close() still lets go of its lock when it is collected.
_HELD_LOCKS: "weakref.WeakSet" = weakref.WeakSet()


def _drop_inherited_locks() -> None:
    """After a fork, in the child: point each inherited lock descriptor at /dev/null.

    ``dup2`` drops the child's reference to the lock (a ``flock`` lives until the last
    descriptor of its open file description closes) while the descriptor number stays
    valid, so the child's copy of the file object can never close an unrelated file.
    """
    if not _HELD_LOCKS:
        return
    null = os.open(os.devnull, os.O_RDONLY)
    try:
        for f in list(_HELD_LOCKS):
            try:
                os.dup2(null, f.fileno())
            except (OSError, ValueError):
                pass
    finally:
        os.close(null)
    _HELD_LOCKS.clear()


os.register_at_fork(after_in_child=_drop_inherited_locks)


class RunStore:
    """A run directory. Create with :meth:`create`, reopen with :meth:`open`."""

    def __init__(self, path: Path, conn: sqlite3.Connection):
        self.path = path
        self.conn = conn
        self._lock = None
        self.format_version = FORMAT_VERSION

    # -- lifecycle ---------------------------------------------------------
    @classmethod
    def create(cls, path: str | Path, settings: dict) -> "RunStore":
        path = Path(path)
        if (path / DB_NAME).exists():
            raise RunError(f"{path} already holds a run; continue it with `moghs resume {path}`")
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise RunError(f"{path} exists and is not an empty directory; choose another --out")
        try:
            path.mkdir(parents=True, exist_ok=True)
            conn = cls._connect(path / DB_NAME)
            with conn:
                conn.executescript(_SCHEMA)
                conn.executemany("INSERT INTO meta VALUES (?, ?)", [
                    ("format_version", str(FORMAT_VERSION)), ("moghs_version", __version__),
                    ("world_version", str(current_world_version())),
                    ("created", str(time.time())), ("settings", json.dumps(settings, sort_keys=True))])
        except (sqlite3.OperationalError, OSError) as exc:
            raise RunWriteError(f"{path}: cannot create the run there ({exc})") from None
        return cls(path, conn)

    @classmethod
    def open(cls, path: str | Path, readonly: bool = False) -> "RunStore":
        """Open a run; ``readonly`` for commands that only read (no ``-wal``/``-shm`` written)."""
        path = Path(path)
        db = path / DB_NAME
        if not db.is_file():
            raise RunError(f"{path} is not a run directory (no {DB_NAME})")
        try:
            conn = cls._connect_readonly(db) if readonly else cls._connect(db)
            meta = dict(conn.execute("SELECT name, value FROM meta").fetchall())
        except sqlite3.DatabaseError as exc:
            hint = ("" if readonly else "; if the directory is read-only, the reading commands "
                    "(runs show, metrics, report) still open it")
            raise RunError(f"{db} is not a readable run database ({exc}){hint}") from None
        version = meta.get("format_version")
        if version not in READABLE_FORMATS:
            raise RunError(f"{path} was written by an incompatible version of moghs (run format "
                           f"{version}, written by moghs {meta.get('moghs_version', '?')}; this "
                           f"moghs reads formats {', '.join(READABLE_FORMATS)})")
        store = cls(path, conn)
        store.format_version = int(version)
        return store

    @staticmethod
    def _connect(db: Path) -> sqlite3.Connection:
        conn = sqlite3.connect(db, timeout=30)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=NORMAL")
        return conn

    @staticmethod
    def _connect_readonly(db: Path) -> sqlite3.Connection:
        """``mode=ro`` sees a run in progress; where even the ``-shm`` file cannot be made (a
        read-only mount), ``immutable=1`` reads the file as it is."""
        uri = db.resolve().as_uri()
        try:
            conn = sqlite3.connect(f"{uri}?mode=ro", uri=True, timeout=30)
            conn.execute("SELECT count(*) FROM sqlite_master").fetchone()
            return conn
        except sqlite3.OperationalError:
            return sqlite3.connect(f"{uri}?immutable=1", uri=True, timeout=30)

    @contextlib.contextmanager
    def _reading(self, what: str):
        """Turn damage found after opening into one line that says what is wrong."""
        try:
            yield
        except sqlite3.DatabaseError as exc:
            raise RunDamagedError(f"{self.path / DB_NAME}: cannot read {what} ({exc}); the database "
                                  "is damaged (a copy may still hold it)") from None
        except (ValueError, TypeError, KeyError) as exc:
            raise RunDamagedError(f"{self.path / DB_NAME}: {what} is not valid ({exc})") from None

    @contextlib.contextmanager
    def _writing(self, what: str):
        try:
            yield
        except (sqlite3.OperationalError, OSError) as exc:
            done = self._safe_episodes_done()
            raise RunWriteError(
                f"{self.path}: could not write {what} ({exc}). Everything committed before is "
                f"intact ({done} episodes); free the disk or fix the permissions and "
                f"`moghs resume {self.path}` continues exactly") from None

    def _safe_episodes_done(self) -> str:
        try:
            return str(self.episodes_done())
        except Exception:  # noqa: BLE001 - only for the message
            return "?"

    def lock(self, wait: bool = False) -> None:
        """Claim the run for this process (an advisory ``flock`` on ``run.lock``).

        Two processes appending episodes to one run would corrupt it; with the
        lock, several ``moghs compare --resume`` processes can share one
        experiment, each taking the runs nobody else holds. The lock goes with
        the process, not with its forked children, so a killed run is free to resume
        at once.
        """
        import fcntl
        if self._lock is not None:
            return
        f = open(self.path / LOCK_NAME, "a+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "?"
            f.close()
            raise RunBusyError(f"{self.path} is being run by another process (pid {holder})") from None
        f.seek(0)
        f.truncate()
        f.write(str(os.getpid()))
        f.flush()
        self._lock = f
        _HELD_LOCKS.add(f)

    def close(self) -> None:
        self.conn.close()
        if self._lock is not None:
            _HELD_LOCKS.discard(self._lock)
            self._lock.close()
            self._lock = None

    # -- metadata ----------------------------------------------------------
    @property
    def settings(self) -> dict:
        with self._reading("the run's settings"):
            row = self.conn.execute("SELECT value FROM meta WHERE name='settings'").fetchone()
            if row is None:
                raise ValueError("they are missing")
            data = json.loads(row[0])
            if not isinstance(data, dict) or not isinstance(data.get("tasks"), list) \
                    or not isinstance(data.get("episodes"), int):
                raise ValueError("expected an object with tasks and episodes")
            return data

    @property
    def world_version(self) -> int:
        """The world version the run's rewards were measured in (1 for runs that record none)."""
        with self._reading("the run's world version"):
            value = self.meta("world_version")
            if value is None:
                return UNRECORDED_WORLD_VERSION
            version = int(value)
            if version < 1:
                raise ValueError(f"world version {value!r}; expected a positive integer")
            return version

    def set_meta(self, name: str, value: str) -> None:
        with self.conn:
            self.conn.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (name, value))

    def meta(self, name: str) -> str | None:
        row = self.conn.execute("SELECT value FROM meta WHERE name=?", (name,)).fetchone()
        return None if row is None else row[0]

    # -- Recorder interface --------------------------------------------------
    @property
    def _slotted(self) -> bool:
        return self.format_version >= SLOTTED_FORMAT

    def _select_evaluations(self) -> str:
        slot = "slot" if self._slotted else "0"  # formats 1 and 2: one evaluation per episode
        return (f"SELECT episode, {slot}, design_key, rules, rewards, reasons, seeds, seconds, "
                "physics_steps FROM evaluations")

    def evaluation(self, episode: int, slot: int = 0) -> StoredEvaluation | None:
        return next((ev for ev in self.episode_evaluations(episode) if ev.slot == slot), None)

    def episode_evaluations(self, episode: int) -> list[StoredEvaluation]:
        """The committed evaluations of one episode, by slot (a killed batch: some slots)."""
        order = " ORDER BY slot" if self._slotted else ""
        with self._reading(f"the evaluations of episode {episode}"):
            return [self._eval(r) for r in self.conn.execute(
                self._select_evaluations() + " WHERE episode=?" + order, (episode,))]

    def evaluations(self, upto: int | None = None) -> list[StoredEvaluation]:
        sql, args = self._select_evaluations(), ()
        if upto is not None:
            sql, args = sql + " WHERE episode <= ?", (upto,)
        order = " ORDER BY episode, slot" if self._slotted else " ORDER BY episode"
        with self._reading("the evaluations"):
            return [self._eval(r) for r in self.conn.execute(sql + order, args)]

    @staticmethod
    def _eval(row) -> StoredEvaluation:
        episode, slot, key, rules, rewards, reasons, seeds, seconds, steps = row
        values = json.loads(rewards)
        if not isinstance(values, list) or not all(
                v is None or (isinstance(v, (int, float)) and math.isfinite(v)) for v in values):
            where = f"episode {episode}" + (f" slot {slot}" if slot else "")
            raise ValueError(f"{where} has rewards {rewards}; expected finite numbers "
                             "or null (invalid)")
        outcome = EvalOutcome(values, json.loads(reasons), seconds, steps)
        return StoredEvaluation(episode, key, tuple(json.loads(rules)), tuple(json.loads(seeds)),
                                outcome, slot)

    def record_evaluation(self, episode, slot, proposal, outcome) -> None:
        if not self._slotted and slot != 0:
            raise RunWriteError(f"{self.path} is a run of format {self.format_version}, which "
                                f"holds one evaluation per episode; it cannot take slot {slot} "
                                "of a batch")
        r = proposal.request
        values = (episode, r.key, json.dumps(list(r.rules)), json.dumps(outcome.rewards),
                  json.dumps(outcome.reasons), json.dumps(list(r.seeds)), int(outcome.valid),
                  outcome.seconds, outcome.physics_steps, time.time())
        with self._writing(f"the evaluation of episode {episode}, slot {slot}"), self.conn:
            if self._slotted:
                self.conn.execute("INSERT INTO evaluations VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                                  values[:1] + (slot,) + values[1:])
            else:
                self.conn.execute("INSERT INTO evaluations VALUES (?,?,?,?,?,?,?,?,?,?)", values)

    def record_episode(self, episode, info, record, timings, checkpoint, archive) -> None:
        blob = zlib.compress(json.dumps(record, separators=(",", ":")).encode(), 3)
        with self._writing(f"episode {episode}"), self.conn:
            self.conn.execute("INSERT OR REPLACE INTO episodes VALUES (?,?,?,?,?,?)", (
                episode, json.dumps(info), blob, json.dumps(timings), len(archive), time.time()))
            if checkpoint is not None:
                self.conn.execute("INSERT OR REPLACE INTO checkpoints VALUES (0, ?, ?)",
                                  (episode, checkpoint))
                if (episode + 1) % HISTORY_EVERY == 0:
                    self.conn.execute("INSERT OR REPLACE INTO checkpoints VALUES (?, ?, ?)",
                                      (episode + 1, episode, checkpoint))
            self.conn.execute("DELETE FROM pareto")
            self.conn.executemany("INSERT INTO pareto VALUES (?,?,?)", [
                (str(k), json.dumps(list(rules)), json.dumps(list(v)))
                for k, rules, v in archive.members()])

    def episode_records(self, upto: int) -> Iterable[tuple[int, dict]]:
        with self._reading("the episode records"):
            rows = self.conn.execute(
                "SELECT episode, record FROM episodes WHERE episode <= ? ORDER BY episode",
                (upto,)).fetchall()
            out = []
            for episode, blob in rows:
                try:
                    out.append((episode, json.loads(zlib.decompress(blob))))
                except zlib.error as exc:
                    raise ValueError(f"the record of episode {episode} is corrupt ({exc})") from None
        return out

    def latest_checkpoint(self) -> tuple[int, bytes] | None:
        with self._reading("the checkpoint"):
            row = self.conn.execute("SELECT episode, state FROM checkpoints WHERE slot=0").fetchone()
        return None if row is None else (row[0], bytes(row[1]))

    # -- reading -----------------------------------------------------------
    def episodes_done(self) -> int:
        with self._reading("the episodes"):
            row = self.conn.execute("SELECT MAX(episode) FROM episodes").fetchone()
        return 0 if row[0] is None else row[0] + 1

    def is_complete(self) -> bool:
        """The run's whole episode budget is done."""
        return self.episodes_done() >= self.settings["episodes"]

    def episode_infos(self) -> list[tuple[int, dict, dict]]:
        with self._reading("the episodes"):
            return [(e, json.loads(i), json.loads(t)) for e, i, t in
                    self.conn.execute("SELECT episode, info, timings FROM episodes ORDER BY episode")]

    def pareto_members(self) -> list[tuple[str, list[int], list[float]]]:
        with self._reading("the Pareto front"):
            out = [(k, json.loads(r), json.loads(v)) for k, r, v in
                   self.conn.execute("SELECT design_key, rules, rewards FROM pareto")]
            for k, _, v in out:
                if not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
                    raise ValueError(f"front member {k} has rewards {v}; expected finite numbers")
            return out

    # -- archiving ---------------------------------------------------------
    def compact(self) -> tuple[int, int]:
        """Drop what only a resume needs, so a run can be kept or shared cheaply.

        A run's history checkpoints and per-episode search records (DAG
        updates) are most of its database, yet metrics, reports and exports read
        only evaluations, episode infos and the front. A complete run (its whole
        episode budget done) loses every checkpoint and record; an unfinished one
        keeps its latest checkpoint and the records up to it, so ``moghs resume``
        still continues it exactly. Returns the database size in bytes before and after.

        A run with nothing left to drop is not rewritten (VACUUM would change its
        bytes, so a committed, already compact database would show as modified).
        """
        self.lock()
        db = self.path / DB_NAME
        before = db.stat().st_size + _wal_size(db)
        empty = zlib.compress(b"{}", 3)
        with self.conn:
            if self.is_complete():
                dropped = self.conn.execute("DELETE FROM checkpoints").rowcount
                kept = -1
            else:
                dropped = self.conn.execute("DELETE FROM checkpoints WHERE slot != 0").rowcount
                row = self.conn.execute("SELECT episode FROM checkpoints WHERE slot = 0").fetchone()
                kept = -1 if row is None else row[0]
            dropped += self.conn.execute("UPDATE episodes SET record = ? WHERE episode > ? AND record != ?",
                                         (empty, kept, empty)).rowcount
        if dropped:
            self.conn.execute("VACUUM")
        self.conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        return before, db.stat().st_size + _wal_size(db)

    # -- exports -----------------------------------------------------------
    def export_csv(self, objectives: list[str], invalid_reward: float) -> tuple[Path, Path]:
        """designs.csv (one row per evaluation) and pareto.csv, RoboGrammar-compatible first columns."""
        with self._writing("designs.csv and pareto.csv"):
            return self._export_csv(objectives, invalid_reward)

    def _export_csv(self, objectives, invalid_reward):
        infos = {e: i for e, i, _ in self.episode_infos()}
        # a batched run's rows say which slot of its episode they are; a run of one design
        # per episode keeps the columns it always had
        batched = int(self.settings.get("batch", 1)) > 1
        designs = self.path / "designs.csv"
        with designs.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["rule_seq", "reward", "opt_seed", "episode", "design_key"]
                       + [f"reward_{o}" for o in objectives] + [f"opt_seed_{o}" for o in objectives]
                       + [f"w_{o}" for o in objectives] + ["num_samples", "valid", "reason"]
                       + (["slot"] if batched else []))
            for ev in self.evaluations():
                vec = ev.outcome.vector(invalid_reward)
                info = slot_info(infos.get(ev.episode, {}), ev.slot)
                weight = info.get("weight") or [""] * len(objectives)
                scalar = float(sum(a * b for a, b in zip(weight, vec))) if info.get("weight") else float(vec[0])
                reason = "; ".join(r for r in ev.outcome.reasons if r)
                w.writerow([str(list(ev.rules)), scalar, ev.seeds[0], ev.episode, ev.key]
                           + list(vec) + list(ev.seeds) + list(weight)
                           + [info.get("num_samples", ""), int(ev.outcome.valid), reason]
                           + ([ev.slot] if batched else []))
        pareto = self.path / "pareto.csv"
        with pareto.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["rule_seq", "design_key"] + [f"reward_{o}" for o in objectives])
            for key, rules, vec in sorted(self.pareto_members(), key=lambda m: m[2], reverse=True):
                w.writerow([str(rules), key] + vec)
        return designs, pareto
