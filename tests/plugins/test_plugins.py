"""Third-party tasks, algorithms and combos (README "Plugins").

The example package under ``example_plugin/`` is installed for real (pip, into a
temporary target, no network) and found through its entry points by a fresh
``moghs`` process. The toy algorithm in it is also run in-process through search,
compare and metrics: a new algorithm is one file and touches nothing else.
"""

from __future__ import annotations

import importlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from moghs.cli.main import main

EXAMPLE = Path(__file__).parent / "example_plugin"
TINY = ["--workers", "1", "--quiet"]


def moghs(*args, env=None, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "moghs", *map(str, args)], env=env,
                          capture_output=True, text=True, timeout=timeout)


def with_path(*paths) -> dict:
    old = os.environ.get("PYTHONPATH")
    return {**os.environ, "OMP_WAIT_POLICY": "PASSIVE", "COLUMNS": "2000",  # help unwrapped
            "PYTHONPATH": os.pathsep.join([*map(str, paths), *([old] if old else [])])}


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    target = tmp_path_factory.mktemp("site")
    source = tmp_path_factory.mktemp("src") / "example_plugin"
    shutil.copytree(EXAMPLE, source)  # a build writes build/ and egg-info next to the sources
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                           "--no-build-isolation", "--no-index", "--disable-pip-version-check",
                           "--target", str(target), str(source)], capture_output=True, text=True,
                          timeout=600, cwd=source.parent)
    assert proc.returncode == 0, proc.stderr
    assert (target / "moghs_example" / "algorithm.py").is_file()
    return target


def test_an_installed_plugin_is_listed_everywhere(installed):
    env = with_path(installed)
    tasks = moghs("tasks", env=env)
    assert tasks.returncode == 0, tasks.stderr
    assert "limbs" in tasks.stdout and "flat" in tasks.stdout
    search = moghs("search", "--help", env=env)
    assert "best-of-three (1-4 objectives)" in search.stdout
    compare = moghs("compare", "--help", env=env)
    flat = compare.stdout
    assert "limbs-design (limbs,design)" in flat and "best-of-three" in flat
    assert tasks.stderr == "" and search.stderr == ""


def test_an_installed_plugin_runs_a_search_with_its_task_and_algorithm(installed, tmp_path):
    env = with_path(installed)
    proc = moghs("search", "--algo", "best-of-three", "--tasks", "limbs,design", "--episodes", "3",
                 "--out", tmp_path / "run", *TINY, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "3 episodes" in proc.stdout
    proc = moghs("compare", "--combo", "limbs-design", "--algos", "best-of-three,random",
                 "--episodes", "2", "--seeds", "1", "--out", tmp_path / "exp", *TINY, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "| best-of-three | 1 |" in (tmp_path / "exp" / "table.md").read_text()


def _broken_distribution(root: Path) -> Path:
    """A distribution whose entry point raises on import (as a plugin with a bug would)."""
    (root / "broken_moghs_plugin.py").write_text("raise RuntimeError('this plugin is broken')\n")
    info = root / "broken_moghs_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-moghs-plugin\n"
                                   "Version: 0.1\n")
    (info / "entry_points.txt").write_text("[moghs.tasks]\nbroken = broken_moghs_plugin\n\n"
                                           "[moghs.algorithms]\nalso-broken = no_such_module\n")
    return root


def test_a_broken_plugin_is_one_warning_and_the_built_ins_still_work(installed, tmp_path):
    env = with_path(_broken_distribution(tmp_path), installed)
    proc = moghs("tasks", env=env)
    assert proc.returncode == 0, proc.stderr
    assert "flat" in proc.stdout and "limbs" in proc.stdout  # built-ins and the good plugin
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("moghs: warning: plugin 'broken' (moghs.tasks")
    assert "RuntimeError: this plugin is broken" in lines[0]
    proc = moghs("search", "--algo", "random", "--tasks", "design,limbs", "--episodes", "2",
                 "--out", tmp_path / "run", *TINY, env=env)
    assert proc.returncode == 0, proc.stderr
    warned = [ln for ln in proc.stderr.splitlines() if ln.startswith("moghs: warning: plugin")]
    assert len(warned) == 2 and "'also-broken' (moghs.algorithms" in " ".join(warned)


# ------------------------------------------------------------------ the toy algorithm, in-process

@pytest.fixture
def toy_algorithm():
    from moghs.search import ALGORITHMS
    sys.path.insert(0, str(EXAMPLE))
    try:
        module = importlib.import_module("moghs_example.algorithm")
        yield module
    finally:
        ALGORITHMS.pop("best-of-three", None)
        for name in [n for n in sys.modules if n.startswith("moghs_example")]:
            del sys.modules[name]
        sys.path.remove(str(EXAMPLE))


def test_a_toy_algorithm_in_one_file_runs_through_search_compare_and_metrics(
        toy_algorithm, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["search", "--algo", "best-of-three", "--tasks", "design,height", "--mock",
                 "--episodes", "4", "--out", str(run), *TINY]) == 0
    # it checks itself whether it fits: five objectives are more than it declares
    assert main(["search", "--algo", "best-of-three", "--tasks", "a,b,c,d,e", "--mock",
                 "--episodes", "4", "--out", str(tmp_path / "no"), *TINY]) == 2
    assert "best-of-three is defined for 1 to 4 objectives, got 5" in capsys.readouterr().err
    exp = tmp_path / "exp"
    assert main(["compare", "--combo", "design-height", "--mock", "--algos",
                 "best-of-three,random", "--episodes", "4", "--seeds", "2", "--out", str(exp),
                 *TINY]) == 0
    assert main(["metrics", str(exp), "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "| best-of-three | 2 |" in out
    # its runs resume like any other: the state is the base class's RNG
    assert main(["resume", str(exp / "runs" / "best-of-three-s1"), "--quiet"]) == 0
