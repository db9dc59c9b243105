"""``--batch B`` on ``moghs search`` and ``moghs compare``, and ``moghs resume`` of a batched run.

Bad values fail before anything is written, with one ``moghs: error:`` line. The runs use
the mock evaluator and tiny settings, in-process, in a temporary working directory.
"""

from __future__ import annotations

import csv
import json
import os

import pytest

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch is first imported, if it is not yet

from cli_helpers import SEARCH, TINY, assert_one_line_error, run  # noqa: E402
from conftest import stored_evaluations  # noqa: E402



@pytest.fixture(autouse=True)
def in_tmp_dir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


# ------------------------------------------------------------------ bad values

BAD = [("0", "batch must be a whole number of designs per episode, at least 1, got 0"),
       ("-2", "got -2"),
       ("2.5", "--batch: expected a whole number of designs per episode, got '2.5'"),
       ("four", "--batch: expected a whole number of designs per episode, got 'four'"),
       ("", "--batch: expected a whole number")]


@pytest.mark.parametrize("value, fragment", BAD)
def test_search_refuses_a_bad_batch(capsys, in_tmp_dir, value, fragment):
    code, out, err = run(capsys, *SEARCH, "--episodes", 2, "--batch", value, "--out", "r")
    assert_one_line_error(code, err, fragment)
    assert list(in_tmp_dir.iterdir()) == []


@pytest.mark.parametrize("value, fragment", BAD)
def test_compare_refuses_a_bad_batch(capsys, in_tmp_dir, value, fragment):
    code, out, err = run(capsys, "compare", "--combo", "design-height", "--mock", "--algos",
                         "random,moghs", "--episodes", 2, "--seeds", 1, "--batch", value,
                         *TINY, "--quiet", "--out", "e")
    assert_one_line_error(code, err, fragment)
    assert list(in_tmp_dir.iterdir()) == []


def test_batch_is_not_a_set_setting(capsys, in_tmp_dir):
    code, out, err = run(capsys, *SEARCH, "--episodes", 2, "--set", "batch=3", "--out", "r")
    assert_one_line_error(code, err, "set batch with --batch")
    assert list(in_tmp_dir.iterdir()) == []


def test_an_algorithm_without_batches_is_a_one_line_error(capsys, in_tmp_dir):
    code, out, err = run(capsys, "search", "--algo", "nsga2", "--tasks", "design,height",
                         "--mock", "--episodes", 2, "--batch", 2, "--out", "r")
    assert_one_line_error(code, err, "nsga2 takes no batch (got 2)", "pop_size")
    assert list(in_tmp_dir.iterdir()) == []


# ------------------------------------------------------------------ search, show, resume

def test_a_batched_search_and_its_resume(capsys, in_tmp_dir):
    """A B = 4 run stopped after two of its five episodes (and inside the third: two of its
    slots committed, the others not) resumes with `moghs resume` to the same evaluations
    as the uninterrupted run, and keeps B = 4."""
    from moghs.experiments.store import RunStore
    from moghs.search import SearchSettings, build, run_search
    code, out, err = run(capsys, *SEARCH, "--episodes", 5, "--batch", 4, "--out", "straight")
    assert code == 0, err
    assert "5 episodes (20 evaluations)" in out
    straight = stored_evaluations(in_tmp_dir / "straight")
    assert [(e, s) for e, s, *_ in straight] == [(e, s) for e in range(5) for s in range(4)]
    assert all(len({k for e, _, k, *_ in straight if e == ep}) == 4 for ep in range(5))
    code, out, err = run(capsys, "runs", "show", in_tmp_dir / "straight")
    assert "learning   Adam at 0.0004 (lr 0.0001 x 4 designs per episode: batch_lr linear)" in out

    # the same run, cut: two episodes, then episode 2 with slots 0 and 2 only
    settings = SearchSettings.from_json(RunStore.open(in_tmp_dir / "straight",
                                                      readonly=True).settings)
    assert settings.batch == 4
    store = RunStore.create(in_tmp_dir / "cut", settings.to_json())
    algo, evaluator = build(settings)
    run_search(algo, evaluator, store, stop_after=2)
    episode, blob = store.latest_checkpoint()
    algo, evaluator = build(settings)
    run_search(algo, evaluator, store, stop_after=1)
    with store.conn:
        store.conn.execute("DELETE FROM episodes WHERE episode = 2")
        store.conn.execute("DELETE FROM evaluations WHERE episode = 2 AND slot IN (1, 3)")
        store.conn.execute("UPDATE checkpoints SET episode = ?, state = ? WHERE slot = 0",
                           (episode, blob))
    store.close()

    code, out, err = run(capsys, "runs", "show", in_tmp_dir / "cut")
    assert code == 0, err
    assert "2 / 5 episodes (in progress or interrupted, 4 designs per episode: 10 evaluations)" in out
    # made outside drive(), as a moghs before runs recorded their defaults made runs
    assert ("learning   Adam at 0.0001 (lr 0.0001 at any batch: batch_lr fixed, the run made "
            "before the default became linear)") in out
    code, out, err = run(capsys, "resume", in_tmp_dir / "cut", "--quiet")
    assert code == 0, err
    assert "5 episodes (20 evaluations)" in out
    cut = stored_evaluations(in_tmp_dir / "cut")
    assert [row[:5] for row in cut] == [row[:5] for row in straight]
    assert [json.loads(row[5]) for row in cut] == [json.loads(row[5]) for row in straight]

    code, out, err = run(capsys, "runs", "show", in_tmp_dir / "cut", "--json")
    info = json.loads(out)
    assert info["settings"]["batch"] == 4
    assert info["episodes_done"] == 5 and info["evaluations_done"] == 20
    assert info["adam_lr"] == 1e-4
    with (in_tmp_dir / "cut" / "designs.csv").open(newline="") as f:
        table = list(csv.DictReader(f))
    assert [(int(r["episode"]), int(r["slot"])) for r in table] == [(e, s) for e, s, *_ in straight]


def test_a_run_that_designs_ahead_shows_it_and_resumes_from_the_command_line(capsys, in_tmp_dir):
    """``--set design_ahead=true``: `runs show` tells the design thread's seconds from what
    the driver waited for, and a run stopped after two episodes resumes with `moghs
    resume` to the uninterrupted run's evaluations."""
    from moghs.experiments.store import RunStore
    from moghs.search import SearchSettings, build, run_search
    ahead = ["--episodes", 4, "--batch", 3, "--set", "design_ahead=true"]
    code, out, err = run(capsys, *SEARCH, *ahead, "--out", "straight")
    assert code == 0, err
    code, out, err = run(capsys, "runs", "show", in_tmp_dir / "straight")
    line = next(x for x in out.splitlines() if x.startswith("time"))
    assert "(designed ahead beside the evaluations: " in line
    assert "design is what the driver waited for)" in line
    code, out, err = run(capsys, "runs", "show", in_tmp_dir / "straight", "--json")
    seconds = json.loads(out)["seconds"]
    assert seconds["design_ahead"] > 0 and set(seconds) == {"design", "evaluate", "learn",
                                                            "design_ahead"}
    settings = SearchSettings.from_json(RunStore.open(in_tmp_dir / "straight",
                                                      readonly=True).settings)
    assert settings.algorithm_config().design_ahead is True
    store = RunStore.create(in_tmp_dir / "cut", settings.to_json())
    algo, evaluator = build(settings)
    try:
        run_search(algo, evaluator, store, stop_after=2)
    finally:
        evaluator.close()
        store.close()
    code, out, err = run(capsys, "resume", in_tmp_dir / "cut", "--quiet")
    assert code == 0, err
    assert stored_evaluations(in_tmp_dir / "cut") == stored_evaluations(in_tmp_dir / "straight")


def test_a_batched_compare_skips_what_takes_no_batch_and_resumes_with_its_batch(capsys, in_tmp_dir):
    code, out, err = run(capsys, "compare", "--combo", "design-height", "--mock", "--algos",
                         "random,moghs,nsga2", "--episodes", 2, "--seeds", 1, "--batch", 3,
                         *TINY, "--quiet", "--out", "e")
    assert code == 0, err
    assert "moghs: note: nsga2 skipped: nsga2 takes no batch (got 3)" in err
    assert "2 runs of 2 episodes of 3 designs" in err
    spec = json.loads((in_tmp_dir / "e" / "compare.json").read_text())
    assert spec["batch"] == 3
    for name in ("random-s0", "moghs-s0"):
        rows = stored_evaluations(in_tmp_dir / "e" / "runs" / name)
        assert [(e, s) for e, s, *_ in rows] == [(e, s) for e in range(2) for s in range(3)]
    assert not (in_tmp_dir / "e" / "runs" / "nsga2-s0").exists()
    code, out, err = run(capsys, "compare", "--resume", in_tmp_dir / "e", "--quiet")
    assert code == 0, err
    assert err.count(": complete") == 2
