"""Preference weights for MOGHS and the discrete-weights baseline (spec search.md §4.1, §5.2).

Default L1 (Dirichlet(1, ..., 1), uniform on the simplex): the discrete
weights grid is an L1 grid and the network's weight inputs stay in [0, 1].
"""

from __future__ import annotations

import numpy as np

NORMS = ("l1", "l2")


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


def weight_grid(m: int, steps: int = 10) -> np.ndarray:
    """The discrete weights (i/steps, 1 - i/steps) for two objectives (11 for steps=10)."""
    if m != 2:
        raise ValueError(f"the discrete-weights grid is defined for two objectives, not {m}")
    i = np.arange(steps + 1) / steps
    return np.stack([i, 1.0 - i], axis=1)


def split_budget(episodes: int, parts: int) -> list[int]:
    """Episodes per sub-run: as equal as possible, larger shares first (2000/11 -> 9x182 + 2x181)."""
    base, extra = divmod(episodes, parts)
    return [base + (1 if i < extra else 0) for i in range(parts)]
