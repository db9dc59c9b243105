"""Search layer: algorithms (random, GHS, discrete weights, MOGHS), the design DAG,
the Pareto archive, evaluation dispatch and the resumable episode loop."""

from .algorithms import ALGORITHMS, Algorithm, SearchError, UnknownAlgorithmError, algorithm_class
from .evaluator import EvalOutcome, EvalRequest, Evaluator, MockEvaluator, TaskEvaluator
from .pareto import ParetoArchive
from .run import MemoryRecorder, Progress, ResumeError, run_search
from .session import SearchSettings, build

__all__ = ["ALGORITHMS", "Algorithm", "SearchError", "UnknownAlgorithmError", "algorithm_class",
           "EvalOutcome", "EvalRequest", "Evaluator", "MockEvaluator", "TaskEvaluator",
           "ParetoArchive", "MemoryRecorder", "Progress", "ResumeError", "run_search",
           "SearchSettings", "build"]

# last, so that a plugin importing moghs.search finds every name above
from moghs.plugins import load_plugins as _load_plugins  # noqa: E402

_load_plugins("moghs.algorithms")
