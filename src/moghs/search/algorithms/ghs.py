"""Random search and single-objective Graph Heuristic Search (spec search.md §2, §5.1).

GHS follows RoboGrammar's final code: double ε-greedy design phase, one
evaluation per episode, targets V̂(s) = max reward of the evaluations whose
sampled path passed through s, and 25 Adam steps on uniformly sampled pool
states. Two recorded deviations: the K rollouts run in lockstep (same
choices, batched scoring), and the unbounded "retry until valid" loop is
capped at ``max_trials`` (spec §8 row 6).
"""

from __future__ import annotations

import numpy as np
import torch

from moghs.config import ConfigError

from ..config import GHSConfig, RandomConfig
from ..evaluator import EvalOutcome, EvalRequest
from .base import Algorithm, Proposal, register_algorithm
from .learning import Learner, LearningAlgorithm, encodings, schedules
from .rollouts import lockstep_rollouts


@register_algorithm("random", "random rule choices until a valid design; no learning")
class RandomSearch(Algorithm):
    config_class = RandomConfig

    def propose(self, episode: int) -> Proposal:
        key, rules, path = self.random_design(self.config.depth, self.config.max_tries)
        return Proposal(EvalRequest(key, tuple(rules), self.draw_seeds()), {}, path)

    def observe(self, episode, proposal, outcome) -> dict:
        return {}


@register_algorithm("ghs", "graph heuristic search on one objective or a fixed weighted sum")
class GHS(LearningAlgorithm):
    config_class = GHSConfig

    @classmethod
    def check(cls, config, objectives):
        super().check(config, objectives)
        m = len(objectives)
        if config.weight is None and m != 1:
            raise ConfigError(f"ghs optimises one objective, got {m} ({', '.join(objectives)}): "
                              "name one task, or give a weight vector (--set weight=0.5,0.5)")
        if config.weight is not None and len(config.weight) != m:
            raise ConfigError(f"the weight vector has {len(config.weight)} entries but there are "
                              f"{m} objectives")

    def __init__(self, config, objectives, space, encoder=None):
        super().__init__(config, objectives, space)
        from moghs.heuristic import FeatureEncoder, ScalarHeuristic
        self.weight = np.ones(1) if config.weight is None else np.asarray(config.weight, dtype=float)
        torch.manual_seed(config.seed)
        self.encoder = encoder or FeatureEncoder(space.grammar)
        self.learner = Learner(ScalarHeuristic(self.encoder, config.max_nodes), config.lr)
        self.v_hat: dict[str, float] = {}
        self.pool: list[str] = []
        self.counts: dict = {}
        self._eps = (1.0, 1.0)

    def _score(self, keys: list[str]) -> np.ndarray:
        self.learner.net.eval()
        return self.learner.net.predict(encodings(self.space, self.encoder, keys))

    def propose(self, episode: int) -> Proposal:
        c = self.config
        eps, eps_sample = self._eps = schedules(c, episode)
        k = 1 if self.rng.random() < eps_sample else c.num_samples
        cands = lockstep_rollouts(self.space, self.rng, k, c.depth, eps, self._score, c.max_trials,
                                  stats=self.counts)
        preds = self._score([cd.key for cd in cands])
        best = int(np.argmax(preds))  # strictly highest; first wins ties
        chosen = cands[best]
        info = {"eps": eps, "eps_sample": eps_sample, "num_samples": k,
                "predicted": float(preds[best]), "repeated": chosen.key in self.v_hat}
        return Proposal(EvalRequest(chosen.key, tuple(chosen.rules), self.draw_seeds()), info,
                        chosen.path)

    def scalar_reward(self, outcome: EvalOutcome) -> float:
        return float(self.weight @ outcome.vector(self.config.invalid_reward))

    def observe(self, episode, proposal, outcome) -> dict:
        reward = self.scalar_reward(outcome)
        record = {"path": proposal.path, "rules": list(proposal.request.rules), "reward": reward}
        self.replay(episode, record)
        record["loss"] = self.learn()
        return record

    def replay(self, episode, record) -> None:
        reward = record["reward"]
        for i, key in enumerate(record["path"]):
            self.space.register(key, record["rules"][:i])
            old = self.v_hat.get(key)
            if old is None:
                self.pool.append(key)
                self.v_hat[key] = reward
            elif reward > old:
                self.v_hat[key] = reward

    def batch_loss(self, keys):
        targets = np.array([self.v_hat[k] for k in keys], dtype=np.float32)
        return self.learner.net.loss(encodings(self.space, self.encoder, keys), targets)
