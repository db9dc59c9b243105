"""Random search and single-objective Graph Heuristic Search (spec search.md §2, §5.1).

GHS follows RoboGrammar's final code: double ε-greedy design phase, one
evaluation per episode, targets V̂(s) = max reward of the evaluations whose
sampled path passed through s, and 25 Adam steps on uniformly sampled pool
states. Two recorded deviations: the K rollouts run in lockstep (same
choices, batched scoring), and the unbounded "retry until valid" loop is
capped at ``max_trials`` (spec §8 row 6). With ``objective_scales`` a weighted GHS (and so
each discrete-weights sub-run) sums w_i · r_i / s_i (see moghs.py for why).

Batches (``--batch B``). Random search draws B designs independently, each as
with B = 1; a design already in the batch is redrawn (up to ``max_tries`` draws
per slot), so the B are distinct. GHS runs one design phase per episode: the
ε-greedy rollouts of B = 1 (K of them, or one with probability ε_sample), then,
while they hold fewer than B distinct designs, as many more rollouts as designs
are missing (up to ``max_trials`` rounds). The B distinct candidates with the
highest predicted value are evaluated, best first, each with its own planner
seeds, and V̂ is updated with all B rewards in slot order before the one
learning step of the episode. K rollouts, not B, remain the design phase: with
ε_sample's single rollout, the batch is B rollouts taken as they come. B = 1 is
the loop as it always was, draw for draw, and its records keep their B = 1 form;
a batch's record lists its slots.
"""

from __future__ import annotations

import numpy as np

from moghs.config import ConfigError

from ..config import GHSConfig, RandomConfig
from ..evaluator import EvalOutcome, EvalRequest
from .base import Algorithm, Proposal, SearchError, register_algorithm
from .learning import Learner, LearningAlgorithm, encodings, schedules
from .rollouts import EpisodeMemo, lockstep_rollouts


@register_algorithm("random", "random rule choices until a valid design; no learning")
class RandomSearch(Algorithm):
    config_class = RandomConfig

    def propose_batch(self, episode: int) -> list[Proposal]:
        c = self.config
        out, taken = [], set()
        for slot in range(c.batch):
            for _ in range(c.max_tries):
                key, rules, path = self.random_design(c.depth, c.max_tries)
                if key not in taken:
                    break
            else:
                raise SearchError(f"episode {episode}: {c.max_tries} random designs in a row "
                                  f"were already in the batch; found {slot} distinct designs "
                                  f"of the {c.batch} asked for (lower --batch)")
            taken.add(key)
            out.append(Proposal(EvalRequest(key, tuple(rules), self.draw_seeds()), {}, path))
        return out

    def observe_batch(self, episode, proposals, outcomes) -> dict:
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
        import torch  # here, not at import: listing the algorithms (--help) needs no torch
        torch.manual_seed(config.seed)
        self.encoder = encoder or FeatureEncoder(space.grammar)
        self.learner = Learner(ScalarHeuristic(self.encoder, config.max_nodes),
                               config.adam_lr)
        self.v_hat: dict[str, float] = {}
        self.pool: list[str] = []
        self.counts: dict = {}
        self._eps = (1.0, 1.0)

    def _score(self, keys: list[str]) -> np.ndarray:
        self.learner.net.eval()
        return self.learner.net.predict(encodings(self.space, self.encoder, keys))

    def propose_batch(self, episode: int) -> list[Proposal]:
        c = self.config
        eps, eps_sample = self._eps = schedules(c, episode)
        k = 1 if self.rng.random() < eps_sample else c.num_samples
        memo, values = EpisodeMemo(), {}  # the rounds share rule applications and scores
        cands = lockstep_rollouts(self.space, self.rng, k, c.depth, eps, self._score, c.max_trials,
                                  stats=self.counts, memo=memo, values=values)
        rounds = 0
        while len({cd.key for cd in cands}) < c.batch:
            rounds += 1
            if rounds > c.max_trials:
                raise SearchError(f"episode {episode}: {len({cd.key for cd in cands})} distinct "
                                  f"designs in {len(cands)} rollouts, fewer than the batch of "
                                  f"{c.batch} (lower --batch)")
            missing = c.batch - len({cd.key for cd in cands})
            cands += lockstep_rollouts(self.space, self.rng, missing, c.depth, eps, self._score,
                                       c.max_trials, stats=self.counts, memo=memo, values=values)
        preds = np.asarray(self._score([cd.key for cd in cands]))
        out, open_ = [], np.ones(len(cands), dtype=bool)
        for _ in range(c.batch):
            # strictly highest of the designs not yet in the batch; first wins ties
            left = np.flatnonzero(open_)
            best = int(left[np.argmax(preds[left])])
            chosen = cands[best]
            open_ &= np.array([cd.key != chosen.key for cd in cands])
            info = {"eps": eps, "eps_sample": eps_sample, "num_samples": k,
                    "predicted": float(preds[best]), "repeated": chosen.key in self.v_hat}
            if c.batch > 1:
                info["rollouts"] = len(cands)
            out.append(Proposal(EvalRequest(chosen.key, tuple(chosen.rules), self.draw_seeds()),
                                info, chosen.path))
        return out

    def scalar_reward(self, outcome: EvalOutcome) -> float:
        return float(self.weight @ self.search_units(outcome.vector(self.config.invalid_reward)))

    def observe_batch(self, episode, proposals, outcomes) -> dict:
        slots = [{"path": p.path, "rules": list(p.request.rules), "reward": self.scalar_reward(o)}
                 for p, o in zip(proposals, outcomes)]
        record = slots[0] if len(slots) == 1 else {"slots": slots}
        self.replay(episode, record)
        record["loss"] = self.learn()
        return record

    def replay(self, episode, record) -> None:
        for slot in record.get("slots", (record,)):
            reward = slot["reward"]
            for i, key in enumerate(slot["path"]):
                self.space.register(key, slot["rules"][:i])
                old = self.v_hat.get(key)
                if old is None:
                    self.pool.append(key)
                    self.v_hat[key] = reward
                elif reward > old:
                    self.v_hat[key] = reward

    def batch_inputs(self, keys):
        return (encodings(self.space, self.encoder, keys),
                np.array([self.v_hat[k] for k in keys], dtype=np.float32))

    def inputs_loss(self, inputs):
        encs, targets = inputs
        return self.learner.net.loss(encs, targets)
