"""``moghs compare`` and ``moghs metrics`` (README "Commands").

Bad input must fail before any run starts: exit code 2, one ``moghs: error:`` line on
stderr, nothing created. One tiny mock experiment (three objectives, so that ghs, which
optimises one, skips itself) runs end to end in-process and is shared by the module. Every test runs in a
temporary working directory, so a default ``--out`` (exp/COMBO) could never land in the
repository.
"""

from __future__ import annotations

import contextlib
import io
import json
import os

import pytest

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch is first imported, if it is not yet

from cli_helpers import TINY, assert_one_line_error, run  # noqa: E402
from moghs.cli.main import main  # noqa: E402
from moghs.experiments.combos import COMBOS  # noqa: E402

MOCK = ["compare", "--combo", "mock_a,mock_b,mock_c", "--mock", "--algos", "random,moghs,ghs",
        "--episodes", "3", "--seeds", "2", *TINY, "--quiet"]


@pytest.fixture(autouse=True)
def in_tmp_dir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    """``moghs compare`` on a tiny mock experiment; returns (dir, exit code, stdout, stderr)."""
    root = tmp_path_factory.mktemp("cli-compare")
    out = root / "exp"
    mp = pytest.MonkeyPatch()
    mp.chdir(root)
    try:
        o, e = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
            code = main([*MOCK, "--out", str(out)])
    finally:
        mp.undo()
    return out, code, o.getvalue(), e.getvalue()


# ------------------------------------------------------------------ bad input

@pytest.mark.parametrize("argv, fragments", [
    (["--combo", "flat-desing"], ["unknown combo 'flat-desing'", *COMBOS]),
    (["--combo", "flat,nope"], ["unknown task 'nope'", "known tasks", "flat", "design"]),
    (["--combo", "flat,flat"], ["named twice"]),
    # a mock combo of one objective: refused before running (it used to crash after the runs)
    (["--combo", "flat-design,", "--mock"], ["at least two tasks"]),
    (["--combo", "design-height", "--algos", "moghs,nope"],
     ["unknown algorithm 'nope'", "known algorithms", "random"]),
    (["--combo", "design-height", "--algos", "moghs,moghs"], ["named twice"]),
    (["--combo", "flat-jump-spin", "--algos", "dweights"],
     ["nothing to run", "two objectives"]),
    (["--combo", "design-height", "--episodes", "0"], ["episodes must be at least 1, got 0"]),
    (["--combo", "design-height", "--episodes", "-3"], ["episodes must be at least 1"]),
    (["--combo", "design-height", "--seeds", "0"], ["--seeds: the count must be at least 1, got 0"]),
    (["--combo", "design-height", "--seeds", "a,b"], ["--seeds: expected a count"]),
    (["--combo", "design-height", "--seeds", "1,1"], ["--seeds: give distinct seeds"]),
    (["--combo", "design-height", "--set", "no_such_field=1"], ["no_such_field"]),
    (["--combo", "design-height", "--preset", "nope"], ["nope"]),
    ([], ["give --combo NAME (or --resume DIR)"]),
])
def test_compare_bad_input(capsys, in_tmp_dir, argv, fragments):
    out_dir = in_tmp_dir / "exp-out"
    code, out, err = run(capsys, "compare", *argv, "--out", out_dir, "--quiet")
    assert_one_line_error(code, err, *fragments)
    assert not out_dir.exists()
    assert list(in_tmp_dir.iterdir()) == []  # nothing anywhere (no default exp/ either)


def test_compare_out_not_empty(capsys, in_tmp_dir):
    (in_tmp_dir / "busy").mkdir()
    (in_tmp_dir / "busy" / "mine.txt").write_text("x")
    code, out, err = run(capsys, *MOCK, "--out", in_tmp_dir / "busy")
    assert_one_line_error(code, err, "not an empty directory", "--out")
    assert [p.name for p in (in_tmp_dir / "busy").iterdir()] == ["mine.txt"]


def test_compare_resume_non_experiment_dir(capsys, in_tmp_dir):
    (in_tmp_dir / "plain").mkdir()
    code, out, err = run(capsys, "compare", "--resume", in_tmp_dir / "plain", "--quiet")
    assert_one_line_error(code, err, "is not an experiment directory", "compare.json")
    assert list((in_tmp_dir / "plain").iterdir()) == []
    code, out, err = run(capsys, "compare", "--resume", in_tmp_dir / "missing", "--quiet")
    assert_one_line_error(code, err, "is not an experiment directory")
    assert not (in_tmp_dir / "missing").exists()


@pytest.mark.parametrize("extra", [["--combo", "design-height"], ["--out", "elsewhere"]])
def test_compare_resume_with_combo_or_out(capsys, in_tmp_dir, experiment, extra):
    exp_dir = experiment[0]
    before = sorted(p.name for p in exp_dir.iterdir())
    code, out, err = run(capsys, "compare", "--resume", exp_dir, *extra, "--quiet")
    assert_one_line_error(code, err, "--resume DIR continues an experiment", "leave out --combo")
    assert sorted(p.name for p in exp_dir.iterdir()) == before
    assert list(in_tmp_dir.iterdir()) == []


def test_compare_existing_experiment_points_to_resume(capsys, experiment):
    exp_dir = experiment[0]
    code, out, err = run(capsys, *MOCK, "--out", exp_dir)
    assert_one_line_error(code, err, "already holds an experiment",
                          f"moghs compare --resume {exp_dir}")


def test_metrics_bad_input(capsys, in_tmp_dir):
    code, out, err = run(capsys, "metrics", in_tmp_dir)
    assert_one_line_error(code, err, "is not an experiment directory")
    code, out, err = run(capsys, "metrics", in_tmp_dir / "missing", "--json")
    assert_one_line_error(code, err, "is not an experiment directory")
    assert out == ""


# ------------------------------------------------------------------ end to end

def test_compare_end_to_end(experiment):
    exp_dir, code, out, err = experiment
    assert code == 0, err
    assert "moghs: note: ghs skipped: ghs optimises one objective, got 3" in err
    assert "4 runs of 3 episodes" in err
    names = {p.relative_to(exp_dir).as_posix() for p in exp_dir.rglob("*") if p.is_file()}
    assert {"compare.json", "metrics.json", "table.md", "table.csv", "plots/front.png",
            "plots/hypervolume.png"} <= names
    runs = sorted(p.name for p in (exp_dir / "runs").iterdir())
    assert runs == ["moghs-s0", "moghs-s1", "random-s0", "random-s1"]  # no ghs run
    table = (exp_dir / "table.md").read_text()
    assert table.startswith("# mock_a-mock_b-mock_c: mock_a, mock_b, mock_c")
    # the mock evaluator has no planner: the table says so instead of naming a preset
    assert "3 episodes per run, seeds 0, 1, mock evaluator. Reference set:" in table
    assert "planner preset" not in table
    assert "| ghs | 0 | skipped: ghs optimises one objective" in table
    assert "| random | 2 |" in table and "| moghs | 2 |" in table
    assert table.strip() in out  # the table is printed too
    res = json.loads((exp_dir / "metrics.json").read_text())
    assert res["evaluator"] == "mock" and res["preset"] == "paper"
    assert list(res["summary"]) == ["random", "moghs"]
    assert list(res["skipped"]) == ["ghs"]
    assert all(r["complete"] for r in res["runs"])


def test_a_registered_combo_name_works_with_mock(capsys, in_tmp_dir):
    code, out, err = run(capsys, "compare", "--combo", "flat-jump-spin", "--mock", "--algos",
                         "random,dweights", "--episodes", "2", "--seeds", "1", *TINY, "--quiet",
                         "--out", "e")
    assert code == 0, err
    assert "dweights skipped: the paper runs discrete weights on two objectives only" in err
    assert (in_tmp_dir / "e" / "runs" / "random-s0" / "run.sqlite").is_file()


def test_compare_resume_of_a_finished_experiment_redoes_nothing(capsys, experiment):
    exp_dir = experiment[0]
    sizes = {p: p.stat().st_size for p in (exp_dir / "runs").rglob("run.sqlite")}
    before = json.loads((exp_dir / "metrics.json").read_text())
    code, out, err = run(capsys, "compare", "--resume", exp_dir, "--quiet")
    assert code == 0, err
    assert "(resumed)" in err
    assert err.count(": complete") == 4
    assert {p: p.stat().st_size for p in sizes} == sizes
    after = json.loads((exp_dir / "metrics.json").read_text())
    for k in ("reference_front", "summary", "best", "hv_curves"):
        assert after[k] == before[k]


def test_metrics_json_equals_metrics_json_file(capsys, experiment):
    exp_dir = experiment[0]
    code, out, err = run(capsys, "metrics", exp_dir, "--json", "--no-plots")
    assert code == 0, err
    printed = json.loads(out)
    assert printed == json.loads((exp_dir / "metrics.json").read_text())
    assert printed["combo"] == "mock_a-mock_b-mock_c"
    assert printed["objectives"] == ["mock_a", "mock_b", "mock_c"]


def test_metrics_table_equals_table_md(capsys, experiment):
    exp_dir = experiment[0]
    code, out, err = run(capsys, "metrics", exp_dir, "--no-plots")
    assert code == 0, err
    assert out == (exp_dir / "table.md").read_text() + "\n"


# ------------------------------------------------------------------ --resume adds runs

@pytest.mark.parametrize("extra, flag", [
    (["--episodes", "5"], "--episodes"), (["--preset", "quick"], "--preset"),
    (["--set", "opt_iter=2"], "--set"), (["--planner-set", "samples=4"], "--planner-set"),
    (["--mock"], "--mock"), (["--batch", "2"], "--batch"), (["--workers", "1"], "--workers"),
    (["--grammar", "terrestrial"], "--grammar")])
def test_compare_resume_refuses_what_it_would_otherwise_ignore(capsys, in_tmp_dir, experiment,
                                                                extra, flag):
    """An experiment's runs were made with its own budget and settings: --resume used to drop
    --episodes 5 and the rest without a word, which reads as if they had been applied."""
    exp_dir = experiment[0]
    spec = (exp_dir / "compare.json").read_text()
    code, out, err = run(capsys, "compare", "--resume", exp_dir, *extra, "--quiet")
    assert_one_line_error(code, err, "continues an experiment as it was started", flag,
                          "only --seeds and --algos")
    assert (exp_dir / "compare.json").read_text() == spec


def test_compare_resume_adds_seeds_and_algorithms_and_keeps_the_runs(capsys, in_tmp_dir):
    base = ["compare", "--combo", "mock_a,mock_b", "--mock", "--episodes", "2", *TINY, "--quiet"]
    code, out, err = run(capsys, *base, "--algos", "random,moghs", "--seeds", "1", "--out", "e")
    assert code == 0, err
    first = in_tmp_dir / "e" / "runs" / "moghs-s0" / "run.sqlite"
    stamp = first.stat().st_mtime_ns
    code, out, err = run(capsys, "compare", "--resume", "e", "--seeds", "2", "--algos",
                         "random,dweights", "--quiet")
    assert code == 0, err
    assert "added algorithms dweights and seeds 1" in err
    spec = json.loads((in_tmp_dir / "e" / "compare.json").read_text())
    assert spec["algos"] == ["random", "moghs", "dweights"] and spec["seeds"] == [0, 1]
    assert spec["episodes"] == 2 and spec["algo_overrides"]["opt_iter"] == "1"  # kept
    runs = sorted(p.name for p in (in_tmp_dir / "e" / "runs").iterdir())
    assert runs == ["dweights-s0", "dweights-s1", "moghs-s0", "moghs-s1", "random-s0",
                    "random-s1"]
    assert first.stat().st_mtime_ns == stamp  # the finished run was not redone
    for algo in ("random", "moghs", "dweights"):
        assert f"| {algo} | 2 |" in out
    # seeds it has already: nothing to add, nothing rewritten
    code, out, err = run(capsys, "compare", "--resume", "e", "--seeds", "0,1", "--quiet")
    assert code == 0, err
    assert "added" not in err and err.count(": complete") == 6


def test_compare_resume_with_an_unknown_algorithm_changes_nothing(capsys, experiment):
    exp_dir = experiment[0]
    spec = (exp_dir / "compare.json").read_text()
    code, out, err = run(capsys, "compare", "--resume", exp_dir, "--algos", "nope", "--quiet")
    assert_one_line_error(code, err, "unknown algorithm 'nope'")
    assert (exp_dir / "compare.json").read_text() == spec
