"""The shared checks of moghs.config: thread/worker counts, random seeds and number lists.

``--threads 100000`` exhausted the process table and ``--seed -1`` ended in a numpy
traceback; both are user input and get one-line errors (or, above the cores, a warning).
"""

from __future__ import annotations

import dataclasses
import os
import warnings

import numpy as np
import pytest

from moghs.config import (SEED_MAX, ConfigError, ParallelismWarning, check_parallelism,
                          check_seed, with_overrides)
from moghs.errors import MoghsError


@pytest.fixture
def four_cores(monkeypatch):
    monkeypatch.setattr(os, "cpu_count", lambda: 4)


def test_counts_up_to_the_cores_are_kept(four_cores):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert [check_parallelism("--threads", n) for n in (0, 1, 4)] == [0, 1, 4]
        assert check_parallelism("workers", np.int64(3)) == 3


def test_counts_above_the_cores_are_lowered_with_a_warning(four_cores):
    with pytest.warns(ParallelismWarning, match=r"--threads 100000 is more than the 4 cores"):
        assert check_parallelism("--threads", 100000) == 4


@pytest.mark.parametrize("bad", [-1, -100000])
def test_negative_counts_are_errors(bad):
    with pytest.raises(ConfigError, match=rf"^workers must be 0 \(all cores\) or more, got {bad}$"):
        check_parallelism("workers", bad)


@pytest.mark.parametrize("bad", [True, 2.0, "2", None])
def test_counts_that_are_not_whole_numbers_are_errors(bad):
    with pytest.raises(ConfigError, match="workers must be a whole number"):
        check_parallelism("workers", bad)


@pytest.mark.parametrize("seed", [0, 1, 2**32, SEED_MAX, np.int64(7), np.uint64(2**63 - 1)])
def test_seeds_in_range_are_returned_as_ints(seed):
    out = check_seed("--seed", seed)
    assert out == int(seed) and type(out) is int


@pytest.mark.parametrize("seed", [-1, SEED_MAX + 1, 99999999999999999999, True, 1.0, "3", None])
def test_seeds_out_of_range_or_not_whole_are_errors_naming_the_range(seed):
    with pytest.raises(ConfigError) as exc:
        check_seed("--seed", seed)
    assert str(exc.value).startswith("--seed must be a whole number from 0 to "
                                     "9223372036854775807 (2**63 - 1), got ")
    assert isinstance(exc.value, MoghsError)


def test_the_seed_bound_is_what_numpy_and_torch_take():
    np.random.default_rng(SEED_MAX)
    torch = pytest.importorskip("torch")
    torch.manual_seed(SEED_MAX)


# ------------------------------------------------------------------ number lists

@dataclasses.dataclass(frozen=True)
class _Listed:
    scales: tuple[float, ...] | None = None


@pytest.mark.parametrize("text, expected", [("1,10", (1.0, 10.0)), (" 0.5 , 2 ", (0.5, 2.0)),
                                            ("3", (3.0,)), ("none", None), ((1, 2), (1.0, 2.0))])
def test_number_lists_are_read_from_commas_or_sequences(text, expected):
    assert with_overrides(_Listed(), {"scales": text}).scales == expected


@pytest.mark.parametrize("bad", ["1,x", "1,,2", "", [True, 1.0]])
def test_a_bad_number_list_names_its_field(bad):
    with pytest.raises(ConfigError, match="'scales'"):
        with_overrides(_Listed(), {"scales": bad})
