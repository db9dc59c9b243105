"""Saved inputs given to evaluate_design / evaluate_robot are checked against the design
and the planner (moghs.tasks.evaluate.check_inputs, shared with ``moghs render``).

An empty replay once scored NaN as valid, and a replay of any length was scored.
"""

from __future__ import annotations

import numpy as np
import pytest

from moghs.config import ConfigError
from moghs.control import planner_preset
from moghs.grammar import DesignTooLargeError
from moghs.tasks.evaluate import InputsError, check_inputs, evaluate_design, open_inputs

BIPED = [0, 7, 6, 2, 17, 8, 5]  # 2 joints
QUICK = planner_preset("tiny")  # episode_len 16


def evaluate(inputs, rules=BIPED, tasks=("flat",), **kw):
    return evaluate_design(rules, list(tasks), planner=QUICK, threads=1, inputs=inputs,
                           parallel=False, **kw)


@pytest.mark.parametrize("shape", [(0, 2), (15, 2), (17, 2), (16, 3), (32,)])
def test_arrays_of_the_wrong_shape_are_refused_naming_the_task(shape):
    with pytest.raises(InputsError, match=rf"the inputs for task 'flat' have shape "
                                          rf"\[{', '.join(map(str, shape))}\]; expected \[16, 2\]"):
        evaluate({"flat": np.zeros(shape)})


def test_the_right_shape_replays():
    (r,) = evaluate({"flat": np.zeros((16, 2))})
    assert r.valid and r.physics_steps == 16 * 16


def test_non_finite_and_non_numeric_arrays_are_refused():
    a = np.zeros((16, 2))
    a[3, 0] = np.inf
    with pytest.raises(InputsError, match="non-finite value .inf. at row 3, column 0"):
        evaluate({"flat": a})
    with pytest.raises(InputsError, match="hold bool values; expected real numbers"):
        evaluate({"flat": np.zeros((16, 2), dtype=bool)})


def test_inputs_for_a_task_that_is_not_planned_are_an_error():
    with pytest.raises(InputsError, match="task 'design', which is not one of the planner tasks"):
        evaluate({"design": np.zeros((16, 2))}, tasks=("flat", "design"))


def test_a_missing_file_fails_before_any_work(tmp_path):
    # the design is incomplete, so nothing would ever read the file: it is checked first
    with pytest.raises(InputsError, match="cannot read saved inputs .*missing.npy"):
        evaluate({"flat": tmp_path / "missing.npy"}, rules=[0])


def test_paths_are_checked_against_the_design_naming_the_file(tmp_path):
    path = tmp_path / "in.npy"
    np.save(path, np.zeros((4, 2)))
    with pytest.raises(InputsError, match=rf"saved inputs {path} have shape \[4, 2\]"):
        evaluate({"flat": path})
    np.save(path, np.zeros((16, 2)))
    (r,) = evaluate({"flat": str(path)})
    assert r.valid


def test_seed_and_size_limits_are_checked():
    with pytest.raises(ConfigError, match="seed must be a whole number from 0"):
        evaluate(None, seed=-1)
    with pytest.raises(DesignTooLargeError, match="max_nodes=2"):
        evaluate(None, max_nodes=2)
    with pytest.raises(DesignTooLargeError, match="max_rules=6"):
        evaluate(None, max_rules=6)


def test_one_joint_may_be_a_column_and_ranges_bound_the_rows(tmp_path):
    assert check_inputs(np.zeros(5), 1, 5, "x").shape == (5, 1)
    assert check_inputs(np.zeros((3, 2), dtype=np.int32), 2, (1, 10), "x").dtype == float
    with pytest.raises(InputsError, match=r"x have shape \[11, 2\]; expected \[steps, 2\]: 1 to 10"):
        check_inputs(np.zeros((11, 2)), 2, (1, 10), "x")


def test_open_inputs_maps_without_reading_and_refuses_pickles(tmp_path):
    path = tmp_path / "big.npy"
    np.lib.format.open_memmap(path, mode="w+", dtype=float, shape=(1_000_000, 2)).flush()
    arr = open_inputs(path)
    assert isinstance(arr, np.memmap) and arr.shape == (1_000_000, 2)
    np.save(path, np.array([None], dtype=object), allow_pickle=True)
    with pytest.raises(InputsError, match="pickled data is not loaded"):
        open_inputs(path)
