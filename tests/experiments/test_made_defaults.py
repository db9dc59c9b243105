"""Runs continue under the defaults they were made with (experiments/runs.py,
CHANGED_DEFAULTS): a run records the defaults it was made under, and one made before it
recorded them (no meta row) continues at the old ones, here ``batch_lr=fixed`` (the
learning rate at any B, before lr x B became the default)."""

from __future__ import annotations

import json
import sqlite3

import pytest

from conftest import run_fresh
from moghs.experiments.runs import (CHANGED_DEFAULTS, MADE_DEFAULTS_META, drive, made_defaults,
                                    with_made_defaults)
from moghs.experiments.store import DB_NAME, RunStore
from moghs.search import SearchSettings

NET = dict(num_samples=4, opt_iter=2, batch_size=8, depth=15, torch_threads=1)
# 33 episodes: 11 discrete-weights sub-runs of three episodes, so a sub-run's later episodes
# propose from what its earlier ones learnt
EPISODES = 33


def settings(algo="dweights", batch=4, **overrides) -> SearchSettings:
    tasks = ["a"] if algo == "ghs" else ["a", "b"]
    return SearchSettings(algo=algo, tasks=tasks, episodes=EPISODES, evaluator="mock",
                          workers=1, batch=batch, algo_overrides=dict(NET, **overrides))


def evaluated(recorder) -> list[tuple]:
    return [(e.episode, e.slot, e.key, tuple(e.outcome.rewards)) for e in recorder.evaluations()]


def straight(s: SearchSettings) -> list[tuple]:
    return evaluated(run_fresh(s)[1])


def old_style_run(path, s: SearchSettings, episodes: int) -> None:
    """A run as a moghs before the meta row left it: its first ``episodes`` learnt at the
    fixed rate, and no made-defaults row."""
    store = RunStore.create(path, s.to_json())
    fixed = SearchSettings.from_json(s.to_json())
    fixed.algo_overrides = dict(fixed.algo_overrides, batch_lr="fixed")
    try:
        run_fresh(fixed, recorder=store, stop_after=episodes)
    finally:
        store.close()
    with sqlite3.connect(path / DB_NAME) as conn:
        assert conn.execute("SELECT count(*) FROM meta WHERE name=?",
                            (MADE_DEFAULTS_META,)).fetchone() == (0,)


def test_a_new_run_records_the_defaults_it_was_made_under(tmp_path):
    store = RunStore.create(tmp_path / "run", settings(batch=2).to_json())
    try:
        drive(store, settings(batch=2))
        assert json.loads(store.meta(MADE_DEFAULTS_META)) == {"batch_lr": "linear"}
        assert made_defaults(store) == {"batch_lr": "linear"}
        assert with_made_defaults(store, settings(batch=2)).algo_overrides == NET
    finally:
        store.close()


def test_a_run_without_the_row_is_pinned_to_the_old_defaults(tmp_path):
    path = tmp_path / "old"
    old_style_run(path, settings(), 3)
    store = RunStore.open(path)
    try:
        assert made_defaults(store) == CHANGED_DEFAULTS
        pinned = with_made_defaults(store, settings())
        assert pinned.algo_overrides == dict(NET, batch_lr="fixed")
        # what the run set itself stays; an algorithm without the field gets nothing
        mine = settings(batch_lr="linear")
        assert with_made_defaults(store, mine) is mine
        random = settings("random")
        random.algo_overrides = {"depth": 15}
        assert with_made_defaults(store, random) is random
    finally:
        store.close()


def test_an_old_batched_run_resumes_exactly_at_the_fixed_rate(tmp_path):
    """Stopped after its first sub-run and resumed, the old-style run gives the evaluations
    of a straight fixed-rate run, not of a linear one: the later sub-runs build their
    optimisers after the resume."""
    fixed, linear = straight(settings(batch_lr="fixed")), straight(settings())
    assert fixed[12:] != linear[12:]
    path = tmp_path / "old"
    old_style_run(path, settings(), 3)
    store = RunStore.open(path)
    try:
        drive(store, settings())
        assert store.is_complete()
        assert evaluated(store) == fixed
        assert store.meta(MADE_DEFAULTS_META) is None  # it was made under the old ones
    finally:
        store.close()


@pytest.mark.parametrize("algo", ["ghs", "moghs"])
def test_a_new_batched_run_learns_at_the_linear_rate(tmp_path, algo):
    s = settings(algo, num_weights=3) if algo == "moghs" else settings(algo)
    s.episodes = 4
    store = RunStore.create(tmp_path / "run", s.to_json())
    try:
        drive(store, s)
        assert evaluated(store) == straight(s)
    finally:
        store.close()


def experiment_spec(**changes):
    from moghs.experiments.compare import CompareSpec
    base = dict(combo="design-height", tasks=["design", "height"], algos=["moghs", "random"],
                seeds=[0], episodes=2, workers=1, evaluator="mock", batch=2,
                algo_overrides=dict(NET, num_weights=3))
    return CompareSpec(**(base | changes))


def run_meta(path) -> dict:
    store = RunStore.open(path, readonly=True)
    try:
        return json.loads(store.meta(MADE_DEFAULTS_META))
    finally:
        store.close()


def test_an_experiment_makes_its_runs_under_the_defaults_it_was_made_under(tmp_path):
    """A run an experiment makes later (the next of its plan, a seed added with --resume)
    is made as its first runs were: at today's defaults for an experiment made today, at
    the old ones for an experiment whose compare.json is from before it recorded them."""
    from moghs.experiments.compare import SPEC_NAME, Experiment
    new = Experiment.create(tmp_path / "new", experiment_spec())
    assert json.loads((new.root / SPEC_NAME).read_text())["made_defaults"] == {"batch_lr": "linear"}
    new.run()
    assert run_meta(new.run_dir("moghs", 0)) == {"batch_lr": "linear"}

    old = Experiment.create(tmp_path / "old", experiment_spec())
    data = json.loads((old.root / SPEC_NAME).read_text())
    del data["made_defaults"]  # as an experiment of a moghs before the field wrote it
    (old.root / SPEC_NAME).write_text(json.dumps(data))
    old = Experiment.open(old.root)
    old.run()
    assert old.extend([], [1]) == "seeds 1"
    old.run()
    for seed in (0, 1):
        assert run_meta(old.run_dir("moghs", seed)) == {"batch_lr": "fixed"}
    assert "made_defaults" not in json.loads((old.root / SPEC_NAME).read_text())
