"""A toy algorithm, the whole of it in this one file: each episode draws three random
designs and proposes the one with the most links. It proves that a new algorithm needs
no edit anywhere else: it says itself what it fits (``check``), keeps its state in the
base class's RNG (so resume is exact), and search, compare and metrics run it by name."""

import dataclasses

from moghs.config import ConfigError
from moghs.search.algorithms import Algorithm, Proposal, register_algorithm
from moghs.search.config import RandomConfig
from moghs.search.evaluator import EvalRequest


@dataclasses.dataclass(frozen=True)
class BestOfThreeConfig(RandomConfig):
    draws: int = 3

    def __post_init__(self):
        super().__post_init__()
        if self.draws < 1:
            raise ConfigError(f"field 'draws' must be at least 1, got {self.draws}")


@register_algorithm("best-of-three", "toy: the largest of three random designs")
class BestOfThree(Algorithm):
    config_class = BestOfThreeConfig
    max_objectives = 4

    def propose(self, episode):
        c = self.config
        draws = [self.random_design(c.depth, c.max_tries) for _ in range(c.draws)]
        key, rules, path = max(draws, key=lambda d: len(self.space.graph(d[0]).nodes))
        return Proposal(EvalRequest(key, tuple(rules), self.draw_seeds()), {"draws": c.draws}, path)

    def observe(self, episode, proposal, outcome):
        return {}
