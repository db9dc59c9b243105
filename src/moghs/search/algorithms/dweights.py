"""The discrete-weights baseline (spec search.md §5.2).

Eleven independent GHS runs, one per weight (i/10, 1 − i/10), each on its
share of the evaluation budget (2000 episodes: 9 × 182 + 2 × 181) and each
with its ε schedule over its own share. Every design still gets all
objectives evaluated; the run's result is the front of all vectors. For m ≥ 3
objectives the weights are a simplex lattice (:func:`weights.weight_grid`);
the paper leaves the baseline out of its three-objective combination, which is
a rule of that combination (experiments/combos.py), not of the algorithm.
A budget smaller than the lattice gives the first weights one episode each and
the rest none, as the budget split has always done.

Batches (``--batch B``) are per sub-run: each weight's GHS sub-run takes B
designs per episode of its share (GHS's batch: the B best distinct candidates
of its design phase) and learns once per episode, so the run evaluates
``episodes × B`` designs and every weight keeps its share of them.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from moghs.config import ConfigError

from ..config import DWeightsConfig
from ..weights import default_steps, split_budget, weight_grid
from .base import Algorithm, register_algorithm
from .ghs import GHS


def _steps(config, m: int) -> int:
    return config.grid_steps or default_steps(m)


@register_algorithm("dweights", "discrete weights: GHS sub-runs on fixed weighted sums of a "
                    "simplex lattice (11 for two objectives)")
class DiscreteWeights(Algorithm):
    config_class = DWeightsConfig
    min_objectives = 2

    @classmethod
    def check(cls, config, objectives):
        super().check(config, objectives)
        if config.weight is not None:
            raise ConfigError("dweights takes its weights from the lattice (grid_steps), "
                              "not from 'weight'")

    def __init__(self, config, objectives, space, encoder=None):
        super().__init__(config, objectives, space)
        from moghs.heuristic import FeatureEncoder
        self.grid = weight_grid(self.m, _steps(config, self.m))
        self.budget = split_budget(config.episodes, len(self.grid))
        self.starts = np.concatenate([[0], np.cumsum(self.budget)])
        self.encoder = encoder or FeatureEncoder(space.grammar)
        self.sub_index = -1
        self.sub: GHS | None = None

    def _locate(self, episode: int) -> tuple[int, int]:
        i = int(np.searchsorted(self.starts, episode, side="right") - 1)
        return i, episode - int(self.starts[i])

    def _sub_run(self, i: int) -> GHS:
        if i != self.sub_index:
            seed = int(np.random.SeedSequence([self.config.seed, i]).generate_state(1)[0] >> 1)
            fields = {f.name: getattr(self.config, f.name) for f in dataclasses.fields(self.config)
                      if f.name in {g.name for g in dataclasses.fields(GHS.config_class)}}
            fields.update(episodes=self.budget[i], seed=seed, weight=tuple(self.grid[i].tolist()))
            self.sub = GHS(GHS.config_class(**fields), self.objectives, self.space, self.encoder)
            self.sub_index = i
        return self.sub

    def propose_batch(self, episode):
        i, j = self._locate(episode)
        props = self._sub_run(i).propose_batch(j)
        for prop in props:
            prop.info["sub_run"] = i
            prop.info["weight"] = self.grid[i].tolist()
        return props

    def observe_batch(self, episode, proposals, outcomes):
        i, j = self._locate(episode)
        record = self._sub_run(i).observe_batch(j, proposals, outcomes)
        record["sub_run"] = i
        return record

    def replay(self, episode, record):
        i, j = self._locate(episode)
        self._sub_run(i).replay(j, record)

    def state(self):
        return {"sub_index": self.sub_index, "sub": self.sub.state() if self.sub else None}

    def load_state(self, state):
        if state["sub"] is not None:
            self._sub_run(state["sub_index"]).load_state(state["sub"])

    def progress(self):
        out = self.sub.progress() if self.sub else {}
        out["sub_run"] = self.sub_index
        return out
