"""Preference weights for MOGHS and the discrete-weights baseline (spec search.md §4.1, §5.2).

Default L1 (Dirichlet(1, ..., 1), uniform on the simplex): the discrete
weights grid is an L1 grid and the network's weight inputs stay in [0, 1].
Both work for any number of objectives.
"""

from __future__ import annotations

import math

import numpy as np

NORMS = ("l1", "l2")
DEFAULT_STEPS_2 = 10  # the paper's 11 weights for two objectives
MAX_DEFAULT_WEIGHTS = 21  # the automatic lattice for m >= 3 has at most this many weights


def sample_weights(rng: np.random.Generator, m: int, n: int | None = None, norm: str = "l1") -> np.ndarray:
    """n weight vectors [n, m] (or one [m] when n is None), w >= 0, ||w||_p = 1."""
    shape = (1 if n is None else n, m)
    if norm == "l1":
        w = rng.standard_exponential(shape)
        w /= w.sum(axis=1, keepdims=True)
    elif norm == "l2":
        w = np.abs(rng.standard_normal(shape))
        w /= np.linalg.norm(w, axis=1, keepdims=True)
    else:
        raise ValueError(f"unknown weight norm '{norm}'; known: {', '.join(NORMS)}")
    return w[0] if n is None else w


def lattice_size(m: int, steps: int) -> int:
    """How many weights the simplex lattice with ``steps`` divisions has: C(steps + m - 1, m - 1)."""
    return math.comb(steps + m - 1, m - 1)


def default_steps(m: int) -> int:
    """10 for two objectives (the paper); otherwise the finest lattice with at most
    ``MAX_DEFAULT_WEIGHTS`` weights, so each sub-run keeps a useful share of the budget
    (m = 3: 5 steps, 21 weights; m = 4: 3, 20; m = 5 and 6: 2, 15 and 21)."""
    if m == 2:
        return DEFAULT_STEPS_2
    steps = 1
    while lattice_size(m, steps + 1) <= MAX_DEFAULT_WEIGHTS:
        steps += 1
    return steps


def weight_grid(m: int, steps: int = DEFAULT_STEPS_2) -> np.ndarray:
    """The simplex lattice {w : w_i = k_i / steps, sum k_i = steps}, [n, m].

    Ordered by the first weight ascending, then the second, ...; for two
    objectives that is the paper's (i/steps, 1 - i/steps), i = 0..steps.
    The last weight is 1 minus the others (it can differ from k/steps by a rounding).
    """
    if m < 1 or steps < 1:
        raise ValueError(f"a weight lattice needs m >= 1 and steps >= 1, got m={m}, steps={steps}")

    def parts(total: int, k: int):
        if k == 1:
            yield (total,)
            return
        for first in range(total + 1):
            for rest in parts(total - first, k - 1):
                yield (first,) + rest
    grid = np.array(list(parts(steps, m)), dtype=float) / steps
    # the last weight as 1 - the others, bit for bit the paper grid's 1 - i/steps for m = 2
    grid[:, -1] = np.maximum(1.0 - grid[:, :-1].sum(axis=1), 0.0)
    return grid


def split_budget(episodes: int, parts: int) -> list[int]:
    """Episodes per sub-run: as equal as possible, larger shares first (2000/11 -> 9x182 + 2x181)."""
    base, extra = divmod(episodes, parts)
    return [base + (1 if i < extra else 0) for i in range(parts)]
