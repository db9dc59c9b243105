"""World versions (issue 12): every run records the world version its rewards come from,
runs that record none read as version 1, and the tables and reports built from runs of
another version than this moghs simulates (or of mixed versions) say so. Mock runs
simulate nothing: they never get the note.

The physics experiment is real but tiny (random search on design,height, two seeds, three
episodes: passive height episodes only, about a second); other world versions are made by
changing ``moghs.sim.world.WORLD_VERSION`` or the ``world_version`` meta row of a copy.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
from pathlib import Path

import pytest

from report_fixtures import parse_html, tiny_mock_experiment

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch is first imported, if it is not yet

import moghs.sim.world as world  # noqa: E402
from moghs.experiments.compare import CompareSpec, Experiment  # noqa: E402
from moghs.experiments.report import write_report  # noqa: E402
from moghs.experiments.results import (  # noqa: E402
    MetricsResult,
    compute_metrics,
    table_markdown,
    world_version_note,
    write_results,
)
from moghs.experiments.runs import drive, read_run  # noqa: E402
from moghs.experiments.store import (  # noqa: E402
    DB_NAME,
    RunDamagedError,
    RunError,
    RunStore,
    current_world_version,
)
from moghs.search import SearchSettings, build, run_search  # noqa: E402

NOW = world.WORLD_VERSION
WHY = "planner and height rewards differ between versions"


def physics_spec(**changes) -> CompareSpec:
    base = dict(combo="design-height", tasks=["design", "height"], algos=["random"], seeds=[0, 1],
                episodes=3, workers=1, algo_overrides={"depth": 15})
    return CompareSpec(**(base | changes))


@pytest.fixture(scope="module")
def physics_exp(tmp_path_factory) -> Path:
    """A finished design-height experiment of the real evaluator (do not modify it: copy it)."""
    root = tmp_path_factory.mktemp("world") / "exp"
    Experiment.create(root, physics_spec()).run()
    return root


def copy_of(src: Path, tmp_path: Path, name: str = "exp") -> Path:
    dst = tmp_path / name
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("run.lock"))
    return dst


def set_world(run_dir: Path, version: int | str | None) -> None:
    """Write the run's world_version meta row (None: delete it, as in runs made before it)."""
    conn = sqlite3.connect(run_dir / DB_NAME)
    with conn:
        if version is None:
            conn.execute("DELETE FROM meta WHERE name = 'world_version'")
        else:
            conn.execute("INSERT OR REPLACE INTO meta VALUES ('world_version', ?)", (str(version),))
    conn.close()


def meta_row(run_dir: Path) -> str | None:
    conn = sqlite3.connect(run_dir / DB_NAME)
    try:
        row = conn.execute("SELECT value FROM meta WHERE name = 'world_version'").fetchone()
    finally:
        conn.close()
    return None if row is None else row[0]


def world_line(md: str) -> str:
    """The line right under table.md's header paragraph (line 3: title, blank, header, blank)."""
    return md.splitlines()[4]


# ------------------------------------------------------------------ runs

def test_a_new_run_records_the_current_world_version(physics_exp, tmp_path, monkeypatch):
    for name in ("random-s0", "random-s1"):
        run = physics_exp / "runs" / name
        assert meta_row(run) == str(NOW)
        store = RunStore.open(run, readonly=True)
        assert store.world_version == NOW
        store.close()
        assert read_run(run).world_version == NOW
    monkeypatch.setattr(world, "WORLD_VERSION", NOW + 4)
    assert current_world_version() == NOW + 4
    store = RunStore.create(tmp_path / "r", SearchSettings(algo="random", tasks=["a", "b"], evaluator="mock").to_json())
    assert store.world_version == NOW + 4 and store.meta("world_version") == str(NOW + 4)
    store.close()


@pytest.mark.parametrize("format_version", ["1", "2"])
def test_a_run_without_the_row_is_world_version_1(physics_exp, tmp_path, format_version):
    """Runs of either format made before runs recorded a world version."""
    run = copy_of(physics_exp / "runs" / "random-s0", tmp_path, "run")
    want = read_run(run)
    set_world(run, None)
    conn = sqlite3.connect(run / DB_NAME)
    with conn:
        conn.execute("UPDATE meta SET value = ? WHERE name = 'format_version'", (format_version,))
    conn.close()
    store = RunStore.open(run, readonly=True)
    assert store.format_version == int(format_version)
    assert store.world_version == 1
    store.close()
    got = read_run(run)  # everything else reads unchanged
    assert got.world_version == 1
    assert got.episodes_done == want.episodes_done and got.keys == want.keys
    assert (got.front == want.front).all() and (got.vectors == want.vectors).all()


@pytest.mark.parametrize("value", ["x", "0", "1.5"])
def test_a_bad_world_version_is_a_one_line_error(physics_exp, tmp_path, value):
    run = copy_of(physics_exp / "runs" / "random-s0", tmp_path, "run")
    set_world(run, value)
    store = RunStore.open(run, readonly=True)
    with pytest.raises(RunDamagedError, match="world version") as info:
        store.world_version
    store.close()
    assert "\n" not in str(info.value)


def test_compact_keeps_the_world_version(physics_exp, tmp_path):
    run = copy_of(physics_exp / "runs" / "random-s0", tmp_path, "run")
    set_world(run, 3)
    store = RunStore.open(run)
    store.compact()
    store.close()
    assert meta_row(run) == "3"
    assert read_run(run).world_version == 3


# ------------------------------------------------------------------ continuing a run

def _physics_settings(episodes=3) -> SearchSettings:
    return SearchSettings(algo="random", tasks=["design", "height"], episodes=episodes,
                          algo_overrides={"depth": 15}, workers=1)


def _unfinished(path: Path, settings: SearchSettings, stop_after=1) -> None:
    store = RunStore.create(path, settings.to_json())
    algo, evaluator = build(settings)
    run_search(algo, evaluator, store, stop_after=stop_after)
    evaluator.close()
    store.close()


def test_a_run_of_another_world_version_is_not_continued(tmp_path, monkeypatch):
    settings = _physics_settings()
    _unfinished(tmp_path / "r", settings)
    monkeypatch.setattr(world, "WORLD_VERSION", NOW + 1)
    store = RunStore.open(tmp_path / "r")
    with pytest.raises(RunError) as info:
        drive(store, settings)
    msg = str(info.value)
    assert "\n" not in msg
    assert f"made with world version {NOW} and this moghs simulates version {NOW + 1}" in msg
    assert "start a new run" in msg
    assert store.episodes_done() == 1 and len(store.evaluations()) == 1  # nothing added
    assert store.world_version == NOW
    store.close()


def test_a_run_with_nothing_evaluated_takes_this_world_version(tmp_path, monkeypatch):
    settings = _physics_settings(episodes=2)
    RunStore.create(tmp_path / "r", settings.to_json()).close()
    monkeypatch.setattr(world, "WORLD_VERSION", NOW + 1)
    store = RunStore.open(tmp_path / "r")
    drive(store, settings)
    assert store.episodes_done() == 2 and store.world_version == NOW + 1
    store.close()


def test_a_mock_run_continues_in_any_world_version(tmp_path, monkeypatch):
    settings = SearchSettings(algo="random", tasks=["mock_a", "mock_b"], episodes=3,
                              evaluator="mock", algo_overrides={"depth": 15})
    _unfinished(tmp_path / "r", settings)
    monkeypatch.setattr(world, "WORLD_VERSION", NOW + 1)
    store = RunStore.open(tmp_path / "r")
    drive(store, settings)
    assert store.episodes_done() == 3 and store.world_version == NOW  # the mock simulates nothing
    store.close()


# ------------------------------------------------------------------ the note

def test_the_note_in_words():
    assert world_version_note({}, 2) is None
    assert world_version_note({"runs/a": 2, "runs/b": 2}, 2) == (False, "World version 2.")
    assert world_version_note({"runs/a": 1, "runs/b": 1}, 2) == (True, (
        f"made with world version 1; this moghs simulates version 2 — {WHY}, so rerun before "
        "comparing with new results."))
    assert world_version_note({"runs/a": 1, "runs/b": 2, "runs/c": 1}, 2) == (True, (
        f"made with world versions 1 (runs/a, runs/c) and 2 (runs/b); this moghs simulates "
        f"version 2 — {WHY}, so these runs do not compare with one another: rerun those not "
        "made with version 2."))
    warn, text = world_version_note({"runs/a": 3, "runs/b": 1, "runs/c": 2}, 3)
    assert warn and "world versions 1 (runs/b), 2 (runs/c) and 3 (runs/a);" in text


def test_a_table_of_current_runs_names_the_version(physics_exp):
    res = compute_metrics(Experiment.open(physics_exp))
    assert res.world_versions == (NOW,) and res.current_world_version == NOW
    assert [r.world_version for r in res.runs] == [NOW, NOW]
    md = table_markdown(res)
    assert world_line(md) == f"World version {NOW}."
    assert md.count("World version") == 1


def test_a_table_of_older_runs_says_so(physics_exp, tmp_path, monkeypatch):
    exp = Experiment.open(copy_of(physics_exp, tmp_path))
    monkeypatch.setattr(world, "WORLD_VERSION", NOW + 1)
    res = compute_metrics(exp)
    write_results(exp, res, plots=False)
    md = (exp.root / "table.md").read_text()
    assert world_line(md) == (
        f"**World version**: made with world version {NOW}; this moghs simulates version "
        f"{NOW + 1} — {WHY}, so rerun before comparing with new results.")
    assert md.splitlines()[5] == ""  # a paragraph of its own
    data = json.loads((exp.root / "metrics.json").read_text())
    assert data["current_world_version"] == NOW + 1 and data["world_versions"] == [NOW]
    assert [r["world_version"] for r in data["runs"]] == [NOW, NOW]
    # metrics.json holds what the table says, whatever moghs reads it back
    monkeypatch.setattr(world, "WORLD_VERSION", NOW)
    back = MetricsResult.read(exp.root / "metrics.json")
    assert table_markdown(back) == md
    assert json.dumps(back.to_json(), indent=1) + "\n" == (exp.root / "metrics.json").read_text()


def test_a_table_of_runs_without_a_recorded_version_says_version_1(physics_exp, tmp_path, monkeypatch):
    exp = Experiment.open(copy_of(physics_exp, tmp_path))
    for name in ("random-s0", "random-s1"):
        set_world(exp.root / "runs" / name, None)
    monkeypatch.setattr(world, "WORLD_VERSION", 2)
    line = world_line(table_markdown(compute_metrics(exp)))
    assert line.startswith("**World version**: made with world version 1; this moghs simulates "
                           "version 2 — ")


def test_a_table_of_mixed_versions_names_which_runs(physics_exp, tmp_path, monkeypatch):
    exp = Experiment.open(copy_of(physics_exp, tmp_path))
    set_world(exp.root / "runs" / "random-s1", NOW + 1)
    monkeypatch.setattr(world, "WORLD_VERSION", NOW + 1)
    res = compute_metrics(exp)
    assert res.world_versions == (NOW, NOW + 1)
    assert world_line(table_markdown(res)) == (
        f"**World version**: made with world versions {NOW} (runs/random-s0) and {NOW + 1} "
        f"(runs/random-s1); this moghs simulates version {NOW + 1} — {WHY}, so these runs do "
        f"not compare with one another: rerun those not made with version {NOW + 1}.")
    # mixed even where this moghs simulates the older version
    monkeypatch.setattr(world, "WORLD_VERSION", NOW)
    assert "world versions" in world_line(table_markdown(compute_metrics(exp)))


def test_an_equal_budget_cut_has_the_note_too(physics_exp, tmp_path, monkeypatch):
    exp = Experiment.open(copy_of(physics_exp, tmp_path))
    monkeypatch.setattr(world, "WORLD_VERSION", NOW + 1)
    assert world_line(table_markdown(compute_metrics(exp, upto=2))).startswith("**World version**:")


def test_mock_runs_never_get_the_note(tmp_path_factory, tmp_path, monkeypatch):
    exp = Experiment.open(copy_of(tiny_mock_experiment(tmp_path_factory), tmp_path))
    runs = sorted((exp.root / "runs").iterdir())
    set_world(runs[0], None)
    set_world(runs[1], NOW + 2)
    monkeypatch.setattr(world, "WORLD_VERSION", NOW + 1)
    res = compute_metrics(exp)
    assert res.world_versions == () and res.world_note is None
    assert all(r.world_version is None for r in res.runs)
    md = table_markdown(res)
    assert "World version" not in md and "world version" not in md
    assert world_line(md).startswith("| algorithm |")
    data = res.to_json()
    assert data["world_versions"] == [] and data["current_world_version"] == NOW + 1
    assert all(r["world_version"] is None for r in data["runs"])
    assert table_markdown(MetricsResult.from_json(data)) == md


def test_a_metrics_json_from_before_world_versions_reads_as_version_1(physics_exp, tmp_path_factory):
    for root, want in ((physics_exp, (1,)), (tiny_mock_experiment(tmp_path_factory), ())):
        data = compute_metrics(Experiment.open(root)).to_json()
        del data["current_world_version"], data["world_versions"]
        for r in data["runs"]:
            del r["world_version"]
        old = MetricsResult.from_json(data)
        assert old.current_world_version == 1 and old.world_versions == want
        assert old.world_note == (None if not want else (False, "World version 1."))


# ------------------------------------------------------------------ the report

def _world_node(index: Path):
    nodes = [n for n in parse_html(index.read_text()).iter() if n.attrs.get("id") == "world-version"]
    assert len(nodes) <= 1
    return nodes[0] if nodes else None


def test_the_report_shows_the_note(physics_exp, tmp_path, monkeypatch):
    exp = copy_of(physics_exp, tmp_path)
    index = write_report(exp, tmp_path / "current", videos=False, max_cards=1, threads=1, min_cards=0)
    node = _world_node(index)
    assert node is not None and node.text == f"World version {NOW}." and "note" not in node.attrs["class"]

    set_world(exp / "runs" / "random-s1", NOW + 1)
    monkeypatch.setattr(world, "WORLD_VERSION", NOW + 1)
    index = write_report(exp, tmp_path / "mixed", videos=False, max_cards=1, threads=1, min_cards=0)
    node = _world_node(index)
    table = world_line((table_markdown(compute_metrics(Experiment.open(exp)))))
    assert node.attrs["class"] == "note"
    assert "**" + node.text.replace(": ", "**: ", 1) == table  # the same words as table.md
    assert "(runs/random-s0)" in node.text

    # a single run's report: its own version
    index = write_report(exp / "runs" / "random-s0", tmp_path / "run", videos=False, max_cards=1,
                         threads=1, min_cards=0)
    node = _world_node(index)
    assert node.attrs["class"] == "note"
    assert node.text == (f"World version: made with world version {NOW}; this moghs simulates "
                         f"version {NOW + 1} — {WHY}, so rerun before comparing with new results.")


def test_the_report_of_a_mock_experiment_has_no_world_version(tmp_path_factory, tmp_path, monkeypatch):
    monkeypatch.setattr(world, "WORLD_VERSION", NOW + 1)
    index = write_report(tiny_mock_experiment(tmp_path_factory), tmp_path / "rep", videos=False,
                         max_cards=1, threads=1, min_cards=0)
    assert _world_node(index) is None
    assert "World version" not in index.read_text()


# ------------------------------------------------------------------ the planner a run used

def _flat_settings(episodes=3, preset="tiny", **over) -> SearchSettings:
    return SearchSettings(algo="random", tasks=["flat", "design"], episodes=episodes,
                          preset=preset, algo_overrides={"depth": 15}, workers=1, **over)


def test_a_run_records_its_resolved_planner_and_is_not_continued_with_another(tmp_path,
                                                                              monkeypatch):
    """Presets are stored by name; a preset redefined by a later moghs must not silently
    score the rest of a run with another planner."""
    import dataclasses

    import moghs.control.config as config
    from moghs.experiments.runs import PLANNER_META, planner_fields

    settings = _flat_settings()
    RunStore.create(tmp_path / "r", settings.to_json()).close()
    _one_checked_episode(tmp_path / "r", settings)
    store = RunStore.open(tmp_path / "r")
    recorded = json.loads(store.meta(PLANNER_META))
    assert recorded == planner_fields(settings) and recorded["samples"] == 16
    assert "threads" not in recorded  # how fast, not what
    store.close()

    redefined = dict(config.PRESETS, tiny=dataclasses.replace(config.PRESETS["tiny"], samples=8))
    monkeypatch.setattr(config, "PRESETS", redefined)
    store = RunStore.open(tmp_path / "r")
    with pytest.raises(RunError) as info:
        drive(store, settings)
    msg = str(info.value)
    assert "\n" not in msg and "samples 16 then, 8 now" in msg and "start a new run" in msg
    assert store.episodes_done() == 1  # nothing added
    store.close()

    monkeypatch.undo()  # back to the definition it was made with: it continues
    store = RunStore.open(tmp_path / "r")
    drive(store, settings)
    assert store.episodes_done() == 3
    store.close()


def _one_checked_episode(path: Path, settings: SearchSettings) -> None:
    """The first episode of an empty run, after drive's planner check (which records it)."""
    from moghs.experiments.runs import check_planner

    store = RunStore.open(path)
    check_planner(store, settings)
    algo, evaluator = build(settings)
    run_search(algo, evaluator, store, stop_after=1)
    evaluator.close()
    store.close()


def test_runs_whose_tasks_do_not_plan_record_no_planner(tmp_path):
    from moghs.experiments.runs import PLANNER_META, planner_fields

    assert planner_fields(_physics_settings()) is None  # design and height: no planner
    mock = SearchSettings(algo="random", tasks=["mock_a", "mock_b"], episodes=2,
                          evaluator="mock", algo_overrides={"depth": 15})
    assert planner_fields(mock) is None
    store = RunStore.create(tmp_path / "r", _physics_settings(episodes=1).to_json())
    drive(store, _physics_settings(episodes=1))
    assert store.meta(PLANNER_META) is None
    store.close()


def test_a_run_made_before_runs_recorded_their_planner_continues(tmp_path):
    settings = _flat_settings()
    _unfinished(tmp_path / "r", settings)  # run_search alone records no planner
    store = RunStore.open(tmp_path / "r")
    from moghs.experiments.runs import PLANNER_META
    assert store.meta(PLANNER_META) is None
    drive(store, settings)
    assert store.episodes_done() == 3 and store.meta(PLANNER_META) is None
    store.close()


def test_an_option_added_later_at_its_default_is_the_recorded_planner(tmp_path, monkeypatch):
    """A run recorded its planner before an option existed: the option at its default is
    what that moghs ran, so the run continues; set otherwise it is another planner."""
    import dataclasses

    import moghs.control.config as config
    from moghs.experiments.runs import PLANNER_META, recorded_planner

    settings = _flat_settings()
    RunStore.create(tmp_path / "r", settings.to_json()).close()
    _one_checked_episode(tmp_path / "r", settings)
    store = RunStore.open(tmp_path / "r")
    older = json.loads(store.meta(PLANNER_META))
    del older["warm_start_spread"]  # as recorded by a moghs without the option
    store.set_meta(PLANNER_META, json.dumps(older))
    assert recorded_planner(store)["warm_start_spread"] == 1.0
    store.close()

    spread = dict(config.PRESETS,
                  tiny=dataclasses.replace(config.PRESETS["tiny"], warm_start_spread=2.0))
    monkeypatch.setattr(config, "PRESETS", spread)
    store = RunStore.open(tmp_path / "r")
    with pytest.raises(RunError, match="warm_start_spread 1.0 then, 2.0 now"):
        drive(store, settings)
    store.close()
    monkeypatch.undo()
    store = RunStore.open(tmp_path / "r")
    drive(store, settings)
    assert store.episodes_done() == 3
    store.close()


def test_a_tasks_own_noise_counts_only_for_the_runs_tasks(tmp_path, monkeypatch):
    """A preset that gives spin its own noise plans flat-design exactly as before: the
    run records no entry for spin and continues; a run that plans spin records it."""
    import dataclasses

    import moghs.control.config as config
    from moghs.experiments.runs import PLANNER_META, planner_fields

    settings = _flat_settings()
    RunStore.create(tmp_path / "r", settings.to_json()).close()
    _one_checked_episode(tmp_path / "r", settings)
    store = RunStore.open(tmp_path / "r")
    assert json.loads(store.meta(PLANNER_META))["task_warm_start_std"] == {}
    store.close()

    own = dict(config.PRESETS, tiny=dataclasses.replace(config.PRESETS["tiny"],
                                                        task_warm_start_std="spin:1.5"))
    monkeypatch.setattr(config, "PRESETS", own)
    store = RunStore.open(tmp_path / "r")
    drive(store, settings)  # flat and design plan as they did
    assert store.episodes_done() == 3
    store.close()
    spin = SearchSettings(algo="random", tasks=["spin", "design"], episodes=1, preset="tiny",
                          algo_overrides={"depth": 15}, workers=1)
    assert planner_fields(spin)["task_warm_start_std"] == {"spin": 1.5}
    assert planner_fields(settings)["task_warm_start_std"] == {}
