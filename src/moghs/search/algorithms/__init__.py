"""Search algorithms behind one interface and one registry (``moghs search --algo NAME``)."""

from .base import (ALGORITHMS, Algorithm, Proposal, SearchError, UnknownAlgorithmError,
                   algorithm_class, register_algorithm)
from . import dweights, ghs, moghs, nsga2  # noqa: F401  (register the built-in algorithms)

__all__ = ["ALGORITHMS", "Algorithm", "Proposal", "SearchError", "UnknownAlgorithmError",
           "algorithm_class", "register_algorithm"]
