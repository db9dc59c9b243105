"""The interface every search algorithm implements, and the registry that names them.

An episode has three phases: ``propose_batch`` (design phase: pick the B designs
to evaluate, B = ``config.batch``, 1 unless ``--batch`` says otherwise),
evaluation (done by the driver through an Evaluator, so that a killed run never
repeats a finished evaluation), and ``observe_batch`` (bookkeeping, and one
learning step for the whole batch). ``observe_batch`` returns a JSON-able record
of the episode; the part of the algorithm's state that is not network weights or
RNG state must be rebuildable by :meth:`Algorithm.replay` from those records,
which is how a run resumes from a small checkpoint.

An algorithm that evaluates one design per episode only writes ``propose`` and
``observe``; the batch methods wrap them, and :meth:`Algorithm.check` refuses a
batch above 1 for it, since B calls of ``observe`` would learn B times. One that
takes batches overrides both batch methods and says in its docstring what its B
designs are. Within a batch the designs are distinct: the driver refuses a batch
that names a design twice.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np

from moghs.config import ConfigError
from moghs.errors import MoghsError
from moghs.grammar import design_key

from ..evaluator import EvalOutcome, EvalRequest
from ..space import DesignSpace


class SearchError(MoghsError, RuntimeError):
    """The search cannot continue (for example: no valid design is reachable)."""


@dataclasses.dataclass
class Proposal:
    """The design an episode evaluates, and what the design phase knew about it."""
    request: EvalRequest
    info: dict  # JSON-able: weight, predictions, candidate count, ...
    path: list[str]  # state keys from the initial state to the design


MAX_OBJECTIVES = 6


class Algorithm:
    """A search algorithm. Like pymoo's ``Algorithm._setup(problem)``, it says itself whether it
    fits a problem (:meth:`check`), so nothing outside it branches on its name."""
    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    config_class: ClassVar[type] = object
    min_objectives: ClassVar[int] = 1
    max_objectives: ClassVar[int] = MAX_OBJECTIVES

    @classmethod
    def check(cls, config, objectives: tuple[str, ...]) -> None:
        """Raise :class:`ConfigError` saying why this algorithm cannot run with this config on
        these objectives. Runs before anything is written, so a run that exists can run."""
        m = len(objectives)
        if not cls.min_objectives <= m <= cls.max_objectives:
            span = (f"{cls.min_objectives}" if cls.min_objectives == cls.max_objectives
                    else f"{cls.min_objectives} to {cls.max_objectives}")
            raise ConfigError(f"{cls.name} is defined for {span} objectives, got {m}")
        scales = getattr(config, "objective_scales", None)
        if scales is not None and len(scales) != m:
            raise ConfigError(f"objective_scales has {len(scales)} entries but there are {m} "
                              f"objectives ({', '.join(objectives)})")
        batch = getattr(config, "batch", 1)
        if batch > 1 and cls.propose_batch is Algorithm.propose_batch:
            raise ConfigError(f"{cls.name} proposes one design per episode and takes no batch; "
                              f"run it with --batch 1 (got {batch})")

    def __init__(self, config, objectives: tuple[str, ...], space: DesignSpace):
        type(self).check(config, tuple(objectives))
        self.config = config
        self.objectives = tuple(objectives)
        self.m = len(objectives)
        self.space = space
        self.rng = np.random.default_rng(config.seed)

    @property
    def episodes(self) -> int:
        return self.config.episodes

    @property
    def torch_threads(self) -> int:
        """The torch threads its run needs (0: all cores); the driver sets them for the run
        (learning.torch_threads) instead of the algorithm changing a process-wide setting."""
        return getattr(self.config, "torch_threads", 0)

    @property
    def batch(self) -> int:
        """Designs per episode (B)."""
        return getattr(self.config, "batch", 1)

    def propose(self, episode: int) -> Proposal:
        """The one design of an episode, for an algorithm that takes no batches."""
        raise NotImplementedError

    def observe(self, episode: int, proposal: Proposal, outcome: EvalOutcome) -> dict:
        raise NotImplementedError

    def propose_batch(self, episode: int) -> list[Proposal]:
        """The B distinct designs of episode ``episode``, in slot order (deterministic given
        the state restored from the previous episode's checkpoint)."""
        return [self.propose(episode)]

    def observe_batch(self, episode: int, proposals: list[Proposal],
                      outcomes: list[EvalOutcome]) -> dict:
        """Learn from the whole batch at once; the episode record."""
        (proposal,), (outcome,) = proposals, outcomes
        return self.observe(episode, proposal, outcome)

    def replay(self, episode: int, record: dict) -> None:
        """Rebuild non-network state from an episode record (see module docstring)."""

    # -- checkpoints ---------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """Network, optimiser and RNG state: tensors and plain data only (see checkpoint.py)."""
        return {"rng": self.rng.bit_generator.state}

    def load_state(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["rng"]

    def progress(self) -> dict:
        """Numbers for the progress display (e.g. current epsilon)."""
        return {}

    # -- helpers -------------------------------------------------------------
    def search_units(self, vector: np.ndarray) -> np.ndarray:
        """An outcome's vector in the units the search compares objectives in (the config's
        ``objective_scales``; without them the raw rewards, the very array given)."""
        scales = getattr(self.config, "objective_scales", None)
        return vector if scales is None else vector / np.asarray(scales, dtype=float)

    def draw_seeds(self) -> tuple[int, ...]:
        return tuple(int(s) for s in self.rng.integers(0, 2 ** 31 - 1, size=self.m))

    def random_design(self, depth: int, max_tries: int) -> tuple[str, list[int], list[str]]:
        """Uniform random rule choices until complete (or depth), retried until valid."""
        space = self.space
        for _ in range(max_tries):
            key, g, rules, path = space.initial, space.initial_graph, [], [space.initial]
            for _ in range(depth):
                options = space.applicable(key, g)
                if not options:
                    break
                rule = options[int(self.rng.integers(len(options)))]
                g = space.grammar.try_apply(g, rule)
                rules.append(rule)
                key = design_key(g)
                space.remember(key, g, tuple(rules))
                path.append(key)
                if space.is_terminal(key):
                    break
            if self.space.is_valid_design(key):
                return key, rules, path
        raise SearchError(f"no valid design in {max_tries} random derivations")


ALGORITHMS: dict[str, type[Algorithm]] = {}


def register_algorithm(name: str, description: str):
    def deco(cls):
        if name in ALGORITHMS:
            raise ValueError(f"algorithm '{name}' is already registered")
        cls.name, cls.description = name, description
        ALGORITHMS[name] = cls
        return cls
    return deco


class UnknownAlgorithmError(MoghsError, KeyError, ValueError):
    def __init__(self, name):
        self.name = name
        super().__init__(name)

    def __str__(self):
        return f"unknown algorithm '{self.name}'; known algorithms: {', '.join(sorted(ALGORITHMS))}"


def algorithm_class(name: str) -> type[Algorithm]:
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise UnknownAlgorithmError(name) from None

