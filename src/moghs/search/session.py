"""Build an algorithm and its evaluator from a run's settings (new runs and resumed ones alike).

The settings are plain JSON (stored in the run), so a resumed run is rebuilt
exactly as it was started.
"""

from __future__ import annotations

import dataclasses
import os

from moghs.config import ConfigError, check_parallelism, with_overrides
from moghs.control.config import planner_preset
from moghs.grammar import load_grammar

from .algorithms import algorithm_class
from .evaluator import Evaluator, MockEvaluator, TaskEvaluator
from .space import DesignSpace

EVALUATORS = ("tasks", "mock")


@dataclasses.dataclass
class SearchSettings:
    algo: str
    tasks: list[str]
    episodes: int = 2000
    seed: int = 0
    grammar: str = "terrestrial"
    preset: str = "paper"
    planner_overrides: dict = dataclasses.field(default_factory=dict)
    algo_overrides: dict = dataclasses.field(default_factory=dict)
    workers: int = 0
    evaluator: str = "tasks"
    checkpoint_every: int = 1
    # designs per episode (--batch); runs stored before batches existed have none: 1
    batch: int = 1

    def validate(self) -> None:
        """Every check that can fail, before anything is written: a run that exists can run."""
        from moghs.tasks import TASKS, UnknownTaskError, check_planner_tasks
        cls = algorithm_class(self.algo)  # raises UnknownAlgorithmError
        if not self.tasks:
            raise ConfigError("at least one task is needed")
        if len(set(self.tasks)) != len(self.tasks):
            raise ConfigError("a task is named twice")
        if self.evaluator not in EVALUATORS:
            raise ConfigError(f"unknown evaluator '{self.evaluator}'; known: {', '.join(EVALUATORS)}")
        if self.evaluator == "tasks":
            for t in self.tasks:
                if t not in TASKS:
                    raise UnknownTaskError(t)
        if self.episodes < 1:
            raise ConfigError(f"episodes must be at least 1, got {self.episodes}")
        check_batch(self.batch)
        check_parallelism("workers", self.workers)  # above the cores: lowered, with a warning
        if self.checkpoint_every < 1:
            raise ConfigError("checkpoint_every must be at least 1")
        check_planner_tasks(planner_preset(self.preset, self.planner_overrides))
        cls.check(self.algorithm_config(), tuple(self.tasks))

    def algorithm_config(self):
        cls = algorithm_class(self.algo)
        overrides = dict(self.algo_overrides)
        for name in ("episodes", "seed", "batch"):
            if name in overrides:
                raise ConfigError(f"set {name} with --{name}, not --set {name}=...")
        fixed = {"episodes": self.episodes, "seed": self.seed}
        if "batch" in {f.name for f in dataclasses.fields(cls.config_class)}:
            fixed["batch"] = self.batch
        elif self.batch != 1:  # a plugin's config without the field: one design per episode
            raise ConfigError(f"{self.algo} proposes one design per episode and takes no batch; "
                              f"run it with --batch 1 (got {self.batch})")
        return with_overrides(cls.config_class(**fixed), overrides)

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> "SearchSettings":
        return cls(**data)


def check_batch(batch) -> None:
    """``--batch``: a whole number of designs per episode, at least one."""
    if not isinstance(batch, int) or isinstance(batch, bool) or batch < 1:
        raise ConfigError(f"batch must be a whole number of designs per episode, at least 1, "
                          f"got {batch!r}")


def build(settings: SearchSettings, executor=None, run: str = ""):
    """(algorithm, evaluator) for the settings; the caller closes the evaluator. ``executor``
    (:mod:`moghs.search.executors`): where evaluations run, this machine's worker processes
    when None; the caller owns it. ``run`` names the run in the keys of its work there."""
    grammar = load_grammar(settings.grammar)
    space = DesignSpace(grammar)
    cls = algorithm_class(settings.algo)
    algo = cls(settings.algorithm_config(), tuple(settings.tasks), space)
    evaluator: Evaluator
    if settings.evaluator == "mock":
        evaluator = MockEvaluator(settings.tasks, settings.grammar, executor=executor, run=run)
    else:
        cores = os.cpu_count() or 1
        evaluator = TaskEvaluator(settings.tasks, settings.grammar,
                                  planner_preset(settings.preset, settings.planner_overrides),
                                  min(settings.workers, cores), settings.batch,
                                  executor=executor, run=run)
    return algo, evaluator
