"""Exploration schedules of GHS (spec search.md §2.2).

The episode count N is part of the formula, so a shorter run decays
proportionally faster; the discrete-weights sub-runs rely on that.
"""

from __future__ import annotations

import math

SCHEDULES = ("exp", "linear")


def epsilon(j: int, n: int, start: float, end: float, decay: float, schedule: str = "exp") -> float:
    """ε at 0-based episode j of n."""
    if schedule == "exp":
        return end + (start - end) * math.exp(-j / (n * decay))
    if schedule == "linear":
        return start + (j / n) * (end - start)
    raise ValueError(f"unknown epsilon schedule '{schedule}'; known: {', '.join(SCHEDULES)}")
