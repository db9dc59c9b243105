"""Hyper-parameters of every algorithm, with the paper's values as defaults (spec search.md §2.1, §4)."""

from __future__ import annotations

import dataclasses

from moghs.config import ConfigError


@dataclasses.dataclass(frozen=True)
class RandomConfig:
    episodes: int = 2000
    seed: int = 0
    depth: int = 40
    max_tries: int = 1000  # random derivations per episode before giving up
    invalid_reward: float = -2.0  # what an invalid or above-bound objective scores

    def __post_init__(self):
        if self.episodes < 1:
            raise ConfigError(f"field 'episodes' must be at least 1, got {self.episodes}")
        if self.depth < 1:
            raise ConfigError(f"field 'depth' must be at least 1, got {self.depth}")


@dataclasses.dataclass(frozen=True)
class GHSConfig(RandomConfig):
    """Graph heuristic search (RoboGrammar's run values)."""
    num_samples: int = 16  # K candidates per episode
    opt_iter: int = 25  # Adam steps per episode
    batch_size: int = 32
    lr: float = 1e-4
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

    def __post_init__(self):
        super().__post_init__()
        if self.num_samples < 1 or self.opt_iter < 0 or self.batch_size < 1:
            raise ConfigError("num_samples and batch_size must be >= 1, opt_iter >= 0")


@dataclasses.dataclass(frozen=True)
class DWeightsConfig(GHSConfig):
    """Discrete weights: one GHS sub-run per weight on the L1 grid (spec §5.2)."""
    grid_steps: int = 10  # 11 weights


@dataclasses.dataclass(frozen=True)
class MOGHSConfig(GHSConfig):
    num_weights: int = 10  # N_w weights per learning step
    weight_norm: str = "l1"
    greedy_children_in_dag: bool = False  # also record every child scored in greedy steps

    def __post_init__(self):
        super().__post_init__()
        if self.num_weights < 1:
            raise ConfigError(f"field 'num_weights' must be at least 1, got {self.num_weights}")
        if self.weight_norm not in ("l1", "l2"):
            raise ConfigError(f"field 'weight_norm' must be l1 or l2, got {self.weight_norm!r}")
