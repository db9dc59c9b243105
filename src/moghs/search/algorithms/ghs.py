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

from ..config import GHSConfig, RandomConfig
from ..evaluator import EvalOutcome, EvalRequest
from ..schedule import epsilon
from .base import (Algorithm, Proposal, register_algorithm, torch_state_bytes, torch_state_load)
from .rollouts import lockstep_rollouts


@register_algorithm("random", "random rule choices until a valid design; no learning")
class RandomSearch(Algorithm):
    config_class = RandomConfig

    def propose(self, episode: int) -> Proposal:
        key, rules, path = self.random_design(self.config.depth, self.config.max_tries)
        return Proposal(EvalRequest(key, tuple(rules), self.draw_seeds()), {}, path)

    def observe(self, episode, proposal, outcome) -> dict:
        return {}


class _Learner:
    """A heuristic network with its optimiser, sharing torch settings."""

    def __init__(self, net, lr: float, seed: int, threads: int):
        import os
        torch.set_num_threads(threads if threads > 0 else (os.cpu_count() or 1))
        self.net = net
        self.opt = torch.optim.Adam(net.parameters(), lr=lr)

    def state(self) -> bytes:
        return torch_state_bytes({"net": self.net.state_dict(), "opt": self.opt.state_dict()})

    def load(self, data: bytes) -> None:
        st = torch_state_load(data)
        self.net.load_state_dict(st["net"])
        self.opt.load_state_dict(st["opt"])


def _encodings(space, encoder, keys):
    return [encoder.encode(space.graph(k), key=k) for k in keys]


class LearningAlgorithm(Algorithm):
    """An algorithm with a heuristic network (``self.learner``): checkpoints hold the
    network, the optimiser and both RNG states."""

    learner: _Learner
    _eps: tuple[float, float] = (1.0, 1.0)

    def state(self):
        return {"rng": self.rng.bit_generator.state, "learner": self.learner.state(),
                "torch_rng": torch.get_rng_state()}

    def load_state(self, state):
        self.rng.bit_generator.state = state["rng"]
        self.learner.load(state["learner"])
        torch.set_rng_state(state["torch_rng"])

    def progress(self) -> dict:
        return {"eps": self._eps[0]}


@register_algorithm("ghs", "graph heuristic search on one objective or a fixed weighted sum")
class GHS(LearningAlgorithm):
    config_class = GHSConfig

    def __init__(self, config, objectives, space, encoder=None):
        super().__init__(config, objectives, space)
        from moghs.heuristic import FeatureEncoder, ScalarHeuristic
        if config.weight is None:
            if self.m != 1:
                raise ValueError(f"ghs optimises one objective; got {self.m} ({', '.join(objectives)}): "
                                 "give --weight to optimise a weighted sum")
            self.weight = np.ones(1)
        else:
            if len(config.weight) != self.m:
                raise ValueError(f"the weight vector has {len(config.weight)} entries for "
                                 f"{self.m} objectives")
            self.weight = np.asarray(config.weight, dtype=float)
        torch.manual_seed(config.seed)
        self.encoder = encoder or FeatureEncoder(space.grammar)
        self.learner = _Learner(ScalarHeuristic(self.encoder, config.max_nodes), config.lr,
                                config.seed, config.torch_threads)
        self.v_hat: dict[str, float] = {}
        self.pool: list[str] = []
        self.counts: dict = {}
        self._eps = (1.0, 1.0)

    def _schedules(self, j: int) -> tuple[float, float]:
        c = self.config
        return (epsilon(j, c.episodes, c.eps_start, c.eps_end, c.eps_decay, c.eps_schedule),
                epsilon(j, c.episodes, c.eps_sample_start, c.eps_sample_end, c.eps_sample_decay,
                        c.eps_sample_schedule))

    def _score(self, keys: list[str]) -> np.ndarray:
        self.learner.net.eval()
        return self.learner.net.predict(_encodings(self.space, self.encoder, keys))

    def propose(self, episode: int) -> Proposal:
        c = self.config
        eps, eps_sample = self._eps = self._schedules(episode)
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

    def learn(self) -> float | None:
        c = self.config
        if not self.pool or c.opt_iter == 0:
            return None
        net = self.learner.net
        net.train()
        losses = []
        for _ in range(c.opt_iter):
            n = min(len(self.pool), c.batch_size)
            idx = self.rng.choice(len(self.pool), size=n, replace=False)
            keys = [self.pool[i] for i in idx]
            targets = np.array([self.v_hat[k] for k in keys], dtype=np.float32)
            losses.append(net.train_step(self.learner.opt, _encodings(self.space, self.encoder, keys),
                                         targets))
        return float(np.mean(losses))
