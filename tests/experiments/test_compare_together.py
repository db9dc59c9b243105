"""``Experiment.run_together``: every run of a compare at once from one process (what
``moghs compare --executor ray`` does on a cluster), checked here without Ray, on this
machine's executor: each run makes the evaluations it makes when the runs go one after
the other, and an error in one run is raised once all have stopped, leaving the executor
usable. On a real cluster: tests/search/test_ray_executor.py."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from conftest import stored_evaluations  # noqa: E402
from moghs.experiments.compare import CompareSpec, Experiment  # noqa: E402
from moghs.experiments.runs import open_or_create  # noqa: E402
from moghs.experiments.store import RunError  # noqa: E402
from moghs.search.executors import LocalExecutor, unit_key  # noqa: E402

SPEC = dict(combo="design-height", tasks=["design", "height"], algos=["moghs", "random"],
            seeds=[0, 1], episodes=3, evaluator="mock", workers=1, batch=2,
            algo_overrides=dict(opt_iter=1, num_samples=2, batch_size=4, depth=15,
                                torch_threads=1))


def test_runs_driven_together_make_the_evaluations_of_runs_driven_in_turn(tmp_path):
    executor = LocalExecutor(1)
    try:
        together = Experiment.create(tmp_path / "together", CompareSpec(**SPEC))
        together.run_together(executor)
    finally:
        executor.close()
    in_turn = Experiment.create(tmp_path / "in-turn", CompareSpec(**SPEC))
    in_turn.run()
    for algo, seed in together.spec.planned():
        rows = stored_evaluations(together.run_dir(algo, seed))
        assert len(rows) == 6 and rows == stored_evaluations(in_turn.run_dir(algo, seed)), (algo, seed)


def test_an_error_in_one_run_is_raised_after_all_stop_and_the_executor_serves_again(tmp_path):
    exp = Experiment.create(tmp_path / "exp", CompareSpec(**SPEC))
    other = exp.spec.settings("random", 1)
    other.episodes = 5  # another experiment's run where this one's random-s1 goes
    open_or_create(exp.run_dir("random", 1), other).close()
    executor = LocalExecutor(1)
    try:
        with pytest.raises(RunError, match="holds a different run"):
            exp.run_together(executor)
        assert executor.turns is None
        assert executor.submit(unit_key("after", 0, 0), int, 7).result() == 7
    finally:
        executor.close()
