"""RoboGrammar's README designs: rule sequences of the default grammar, by the terrain each
was found for (spec grammar.md §8).

They are the reference designs of the calibration against the original controller and of
the planner frontier (``benchmarks/planner_frontier.py``), so tests and benchmarks read them
from here rather than each keeping a copy.
"""

README_DESIGNS: dict[str, list[int]] = {
    "Ridged": [0, 7, 1, 13, 1, 2, 16, 12, 13, 6, 4, 19, 4, 17, 5, 3, 2, 16, 4, 5, 18, 9, 8, 9, 9, 8],
    "Flat": [0, 12, 7, 1, 12, 3, 10, 1, 3, 1, 12, 12, 1, 3, 10, 2, 16, 8, 1, 3, 12, 4, 1, 3, 2,
             12, 18, 9, 18, 8, 5, 5, 1, 12, 6, 3],
    "Gap": [0, 1, 1, 7, 1, 6, 10, 3, 2, 4, 10, 10, 3, 16, 4, 16, 18, 2, 5, 16, 8, 4, 8, 8, 18, 4,
            5, 15, 9, 8, 8],
    "FrozenLake": [0, 1, 1, 1, 6, 7, 10, 11, 13, 2, 4, 3, 4, 16, 8, 14, 4, 8, 3, 15, 15, 5, 3, 9, 8],
}
