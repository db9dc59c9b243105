"""``--executor local|ray`` and ``--ray-address`` on ``moghs search``, ``resume`` and ``compare``.

What needs no cluster: bad values and a missing Ray are one ``moghs: error:`` line before
anything is written; the local executor is the default and takes no address; a run is
continued with any executor. The Ray executor on a cluster: tests/search/test_ray_executor.py.
"""

from __future__ import annotations

import os
import sys

import pytest

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from cli_helpers import SEARCH, assert_one_line_error, run  # noqa: E402



@pytest.fixture(autouse=True)
def in_tmp_dir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.mark.parametrize("argv, fragment", [
    (["--executor", "dask"], "unknown executor 'dask'; known: local, ray"),
    (["--ray-address", "10.0.0.1:6379"], "--ray-address is for --executor ray"),
    (["--executor", "ray", "--ray-address", " "], "the Ray address must be HOST:PORT or auto"),
])
def test_bad_executor_options_are_one_line_and_write_nothing(capsys, tmp_path, argv, fragment):
    code, _, err = run(capsys, *SEARCH, "--episodes", 2, "--out", tmp_path / "run", *argv)
    assert_one_line_error(code, err, fragment)
    assert not (tmp_path / "run").exists()


def test_without_ray_the_ray_executor_says_pip_install_moghs_ray(capsys, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # Ray not installed
    for argv in ([*SEARCH, "--episodes", 2, "--out", tmp_path / "run"],
                 ["compare", "--combo", "design,height", "--mock", "--episodes", 1, "--seeds", 1,
                  "--quiet", "--out", tmp_path / "exp"]):
        code, _, err = run(capsys, *argv, "--executor", "ray")
        assert_one_line_error(code, err, "pip install 'moghs[ray]'")
    assert not (tmp_path / "run").exists() and not (tmp_path / "exp").exists()


def test_a_run_is_resumed_with_the_executor_asked_for(capsys, tmp_path):
    code, _, err = run(capsys, *SEARCH, "--episodes", 3, "--out", tmp_path / "run",
                       "--executor", "local")
    assert code == 0, err
    code, out, _ = run(capsys, "resume", tmp_path / "run", "--executor", "local")
    assert code == 0 and "complete" in out
    code, _, err = run(capsys, "resume", tmp_path / "run", "--ray-address", "auto")
    assert_one_line_error(code, err, "--ray-address is for --executor ray")


def test_compare_takes_the_local_executor(capsys, tmp_path):
    code, out, err = run(capsys, "compare", "--combo", "design,height", "--mock", "--algos",
                         "random", "--episodes", 2, "--seeds", 1, "--quiet", "--workers", 1,
                         "--executor", "local", "--out", tmp_path / "exp")
    assert code == 0, err
    assert "| random |" in out
