"""Hyper-parameters of every algorithm, with the paper's values as defaults (spec search.md §2.1, §4).

Every field is checked when the config is built, so a bad ``--set`` value is
refused before a run directory exists (a run that was created must be able to
run and resume).
"""

from __future__ import annotations

import dataclasses
import math

from moghs.config import ConfigError

from .schedule import SCHEDULES

MAX_SEED = 2 ** 63 - 1  # numpy's SeedSequence and torch.manual_seed both take it
# How a batch's learning rate follows B (GHSConfig.batch_lr): a batch learns once per episode,
# with the episode's opt_iter steps, so at equal evaluations B designs per episode take 1/B of
# B = 1's Adam steps. An Adam step moves each weight by about lr whatever the gradient's size,
# so 1/B of the steps at B x lr cover B = 1's distance ("linear"); "fixed" keeps lr at any B
# (runs made before "linear" became the default, experiments/runs.py CHANGED_DEFAULTS).
BATCH_LR_RULES = ("linear", "fixed")


def _need(ok: bool, name: str, what: str, value) -> None:
    if not ok:
        raise ConfigError(f"field '{name}' must be {what}, got {value!r}")


def _whole(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclasses.dataclass(frozen=True)
class RandomConfig:
    episodes: int = 2000
    seed: int = 0
    depth: int = 40
    max_tries: int = 1000  # random derivations per episode before giving up
    invalid_reward: float = -2.0  # what an invalid or above-bound objective scores
    # designs per episode (--batch): proposed together, evaluated together, learnt from once;
    # what the B designs are is each algorithm's to say (its module docstring)
    batch: int = 1

    def __post_init__(self):
        _need(self.episodes >= 1, "episodes", "at least 1", self.episodes)
        _need(_whole(self.batch) and self.batch >= 1, "batch", "a whole number of at least 1",
              self.batch)
        _need(0 <= self.seed <= MAX_SEED, "seed", f"between 0 and {MAX_SEED}", self.seed)
        _need(1 <= self.depth <= 1000, "depth", "between 1 and 1000", self.depth)
        _need(self.max_tries >= 1, "max_tries", "at least 1", self.max_tries)
        _need(_finite(self.invalid_reward), "invalid_reward", "a finite number", self.invalid_reward)


@dataclasses.dataclass(frozen=True)
class GHSConfig(RandomConfig):
    """Graph heuristic search (RoboGrammar's run values)."""
    num_samples: int = 16  # K candidates per episode
    opt_iter: int = 25  # Adam steps per episode
    batch_size: int = 32
    lr: float = 1e-4
    batch_lr: str = "linear"  # BATCH_LR_RULES; B = 1 learns at lr either way, bit for bit
    eps_start: float = 1.0
    eps_end: float = 0.1
    eps_decay: float = 0.3
    eps_schedule: str = "exp"
    eps_sample_start: float = 1.0
    eps_sample_end: float = 0.1
    eps_sample_decay: float = 0.3
    eps_sample_schedule: str = "exp"
    max_nodes: int = 80  # only sets the DiffPool cluster counts
    max_trials: int = 1000  # invalid rollouts per candidate before the search gives up
    weight: tuple[float, ...] | None = None  # fixed weighted sum of the objectives (None: one objective)
    torch_threads: int = 0  # 0: all cores
    # the search's unit of each objective: weighted sums, the fronts' argmax and the network's
    # targets use r_i / s_i (spec §8 row 11; why: algorithms/moghs.py). None: raw rewards, as
    # the paper
    objective_scales: tuple[float, ...] | None = None

    def __post_init__(self):
        super().__post_init__()
        _need(self.num_samples >= 1, "num_samples", "at least 1", self.num_samples)
        _need(self.opt_iter >= 0, "opt_iter", "0 or more", self.opt_iter)
        _need(self.batch_size >= 1, "batch_size", "at least 1", self.batch_size)
        _need(_finite(self.lr) and self.lr > 0, "lr", "a finite number above 0", self.lr)
        _need(self.batch_lr in BATCH_LR_RULES, "batch_lr", " or ".join(BATCH_LR_RULES),
              self.batch_lr)
        for prefix in ("eps", "eps_sample"):
            for part in ("start", "end"):
                name = f"{prefix}_{part}"
                v = getattr(self, name)
                _need(_finite(v) and 0.0 <= v <= 1.0, name, "a probability in [0, 1]", v)
            name = f"{prefix}_decay"
            v = getattr(self, name)
            _need(_finite(v) and v > 0, name, "a finite number above 0", v)
            name = f"{prefix}_schedule"
            v = getattr(self, name)
            _need(v in SCHEDULES, name, f"one of {', '.join(SCHEDULES)}", v)
        _need(self.max_nodes >= 2, "max_nodes", "at least 2", self.max_nodes)
        _need(self.max_trials >= 1, "max_trials", "at least 1", self.max_trials)
        if self.weight is not None:
            _need(len(self.weight) >= 1 and all(_finite(w) for w in self.weight), "weight",
                  "finite numbers separated by commas", self.weight)
        if self.objective_scales is not None:
            _need(len(self.objective_scales) >= 1
                  and all(_finite(v) and v > 0 for v in self.objective_scales),
                  "objective_scales", "numbers above 0 separated by commas, one per objective",
                  self.objective_scales)
        # more threads than cores is clamped when the run starts (learning.torch_threads), not
        # refused: a run made on a bigger machine must still resume on a smaller one
        _need(self.torch_threads >= 0, "torch_threads", "0 (all cores) or more", self.torch_threads)

    @property
    def adam_lr(self) -> float:
        """The rate Adam runs at: ``lr`` x B under the linear rule, ``lr`` under the fixed one
        (``lr * 1`` is ``lr`` exactly, so B = 1 is unchanged)."""
        return self.lr * self.batch if self.batch_lr == "linear" else self.lr


@dataclasses.dataclass(frozen=True)
class DWeightsConfig(GHSConfig):
    """Discrete weights: one GHS sub-run per weight on the simplex lattice (spec §5.2)."""
    grid_steps: int = 0  # 0: 10 for two objectives (11 weights), else see weights.default_steps

    def __post_init__(self):
        super().__post_init__()
        _need(self.grid_steps >= 0, "grid_steps", "0 (automatic) or more", self.grid_steps)


@dataclasses.dataclass(frozen=True)
class MOGHSConfig(GHSConfig):
    num_weights: int = 10  # N_w weights per learning step
    weight_norm: str = "l1"
    # 0: a batch's slots designed one after another, each seeing what the earlier found;
    # n >= 1: each from the episode's starting state, in n forked processes (moghs.py)
    design_workers: int = 0
    # learning of episode e in a thread beside the design and evaluation of e + 1, whose
    # design phase therefore asks the network of e - 1 (run.py, learning.py)
    overlap_learning: bool = False
    # the design of e + 1 in a thread beside the evaluation of e: it sees neither e's results
    # nor e's learning (run.py, learning.py)
    design_ahead: bool = False

    def __post_init__(self):
        super().__post_init__()
        _need(self.num_weights >= 1, "num_weights", "at least 1", self.num_weights)
        _need(self.weight_norm in ("l1", "l2"), "weight_norm", "l1 or l2", self.weight_norm)
        _need(_whole(self.design_workers) and self.design_workers >= 0, "design_workers",
              "0 (slots one after another) or a number of processes", self.design_workers)
        _need(self.design_workers == 0 or self.batch > 1, "design_workers",
              "0 with --batch 1 (it forks the slots of a batch, and there is one slot)",
              self.design_workers)
        _need(isinstance(self.overlap_learning, bool), "overlap_learning", "true or false",
              self.overlap_learning)
        _need(not (self.overlap_learning and self.design_workers), "overlap_learning",
              "false with design_workers (no fork while the learning thread runs)",
              self.overlap_learning)
        _need(isinstance(self.design_ahead, bool), "design_ahead", "true or false",
              self.design_ahead)
        _need(not (self.design_ahead and self.design_workers), "design_ahead",
              "false with design_workers (no fork from the design thread)", self.design_ahead)
