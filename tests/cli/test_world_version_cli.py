"""World versions on the command line: ``moghs runs show`` prints a run's world version
(and says when this moghs simulates another one), ``moghs runs compact`` keeps it, and
``moghs resume`` does not continue a run in other physics than its first episodes'.

Runs are tiny and in-process: random search on design,height (passive height episodes,
under a second) and on mock objectives.
"""

from __future__ import annotations

import json
import os
import sqlite3
from pathlib import Path

import pytest

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch is first imported, if it is not yet

import moghs.sim.world as world  # noqa: E402
from moghs.cli.main import main  # noqa: E402
from moghs.experiments.store import RunStore  # noqa: E402
from moghs.search import SearchSettings, build, run_search  # noqa: E402

NOW = world.WORLD_VERSION
DB = "run.sqlite"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def make_run(path: Path, evaluator="tasks", episodes=3, stop_after=None) -> Path:
    tasks = ["design", "height"] if evaluator == "tasks" else ["mock_a", "mock_b"]
    settings = SearchSettings(algo="random", tasks=tasks, episodes=episodes, evaluator=evaluator,
                              algo_overrides={"depth": 15}, workers=1)
    store = RunStore.create(path, settings.to_json())
    algo, ev = build(settings)
    run_search(algo, ev, store, stop_after=stop_after)
    ev.close()
    store.close()
    return path


def set_world(run_dir: Path, version) -> None:
    conn = sqlite3.connect(run_dir / DB)
    with conn:
        if version is None:
            conn.execute("DELETE FROM meta WHERE name = 'world_version'")
        else:
            conn.execute("INSERT OR REPLACE INTO meta VALUES ('world_version', ?)", (str(version),))
    conn.close()


def world_line(out: str) -> str:
    (line,) = [ln for ln in out.splitlines() if ln.startswith("world ")]
    return line


def test_runs_show_prints_the_world_version(capsys, tmp_path, monkeypatch):
    path = make_run(tmp_path / "r")
    code, out, err = run(capsys, "runs", "show", path)
    assert code == 0, err
    assert world_line(out) == f"world      version {NOW}"
    code, out, _ = run(capsys, "runs", "show", path, "--json")
    data = json.loads(out)
    assert data["world_version"] == NOW and data["current_world_version"] == NOW

    set_world(path, None)  # a run made before runs recorded it
    monkeypatch.setattr(world, "WORLD_VERSION", 2)
    code, out, _ = run(capsys, "runs", "show", path)
    assert world_line(out) == ("world      version 1 (this moghs simulates version 2: planner and "
                               "height rewards differ between versions)")
    code, out, _ = run(capsys, "runs", "show", path, "--json")
    data = json.loads(out)
    assert data["world_version"] == 1 and data["current_world_version"] == 2


def test_runs_show_of_a_mock_run_says_the_world_is_unused(capsys, tmp_path, monkeypatch):
    path = make_run(tmp_path / "r", evaluator="mock")
    monkeypatch.setattr(world, "WORLD_VERSION", NOW + 1)
    code, out, err = run(capsys, "runs", "show", path)
    assert code == 0, err
    assert world_line(out) == f"world      version {NOW} (unused: the mock evaluator simulates nothing)"


@pytest.mark.parametrize("stop_after", [None, 2])
def test_runs_compact_keeps_the_world_version(capsys, tmp_path, stop_after):
    path = make_run(tmp_path / "r", episodes=4, stop_after=stop_after)
    set_world(path, 5)
    code, out, err = run(capsys, "runs", "compact", path)
    assert code == 0, err
    code, out, _ = run(capsys, "runs", "show", path, "--json")
    assert json.loads(out)["world_version"] == 5


def test_resume_refuses_a_run_of_another_world_version(capsys, tmp_path, monkeypatch):
    path = make_run(tmp_path / "r", episodes=4, stop_after=2)
    monkeypatch.setattr(world, "WORLD_VERSION", NOW + 1)
    code, out, err = run(capsys, "resume", path, "--quiet")
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("moghs: error:"), err
    assert f"made with world version {NOW} and this moghs simulates version {NOW + 1}" in err
    monkeypatch.setattr(world, "WORLD_VERSION", NOW)
    code, out, err = run(capsys, "resume", path, "--quiet")  # in its own physics it continues
    assert code == 0, err
    assert "4 episodes" in out


def test_runs_show_prints_the_recorded_planner(tmp_path, capsys, monkeypatch):
    """A run with planner tasks records its resolved planner; runs show prints how it differs
    from the original's, and says when its preset has since been redefined."""
    import dataclasses

    import moghs.control.config as config

    run = tmp_path / "r"
    assert main(["search", "--algo", "random", "--tasks", "flat,design", "--preset", "tiny",
                 "--episodes", "1", "--workers", "1", "--set", "depth=15", "--quiet",
                 "--out", str(run)]) == 0
    capsys.readouterr()
    assert main(["runs", "show", str(run)]) == 0
    (line,) = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("planner ")]
    assert line == ("planner    first_samples 16, samples 16, horizon 4, episode_len 16 "
                    "(the original's otherwise)")
    monkeypatch.setattr(config, "PRESETS", dict(
        config.PRESETS, tiny=dataclasses.replace(config.PRESETS["tiny"], samples=8)))
    assert main(["runs", "show", str(run), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["planner"]["samples"] == 16
    assert main(["runs", "show", str(run)]) == 0
    (line,) = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("planner ")]
    assert line.endswith("; preset 'tiny' now means another planner, so this run is not continued")


def test_runs_show_writes_a_tasks_own_noise_as_it_is_set(tmp_path, capsys):
    """``--planner-set task_warm_start_std=spin:1.5`` reads back in the same words, and only
    for the tasks the run plans (a flat run with a spin entry records none)."""
    run = tmp_path / "spin"
    assert main(["search", "--algo", "random", "--tasks", "spin,design", "--preset", "tiny",
                 "--episodes", "1", "--workers", "1", "--set", "depth=15", "--quiet",
                 "--planner-set", "task_warm_start_std=spin:1.5,flat:0.5",
                 "--out", str(run)]) == 0
    capsys.readouterr()
    assert main(["runs", "show", str(run)]) == 0
    (line,) = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("planner ")]
    assert line == ("planner    first_samples 16, samples 16, horizon 4, episode_len 16, "
                    "task_warm_start_std spin:1.5 (the original's otherwise)")
