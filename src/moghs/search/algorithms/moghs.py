"""MOGHS: multi-objective graph heuristic search (spec search.md §4).

Per episode: sample a preference w; roll out K candidates ε-greedily on
w·V(child, w), skipping states known to be invalid; evaluate the best
candidate on all objectives; record every rollout transition in the design
DAG, whose per-state Pareto fronts supply the learning targets
V̂(s, w) = argmax_{r in front(s)} w·r for N_w sampled weights per state.

Batches (``--batch B``): one preference per slot. Slot j samples its own w_j and
runs the design phase of B = 1 under it (its own ε_sample draw, K rollouts,
candidates ranked by w_j·V(c, w_j)), and evaluates the best candidate that no
earlier slot of the batch took; when all of its candidates are taken, it rolls
out another round (up to ``max_trials`` rounds). All B evaluations then enter
the DAG in slot order, and the episode learns once. One weight per batch would
spend B evaluations on one preference, so a run of E episodes would cover only E
directions of the front where B = 1 covers E·B; with a weight per slot every
evaluation still answers a fresh preference, as with B = 1, and the batch costs B
design phases (cheap next to B evaluations). From the same state, slot 0 draws
exactly what B = 1 would, and a batch's episode record has B = 1's form (the
DAG log covers the batch).
"""

from __future__ import annotations

import numpy as np
import torch

from moghs.config import ConfigError

from ..config import MOGHSConfig
from ..dag import DesignDAG
from ..evaluator import EvalRequest
from ..weights import sample_weights
from .base import Proposal, SearchError, register_algorithm
from .learning import Learner, LearningAlgorithm, encodings, schedules
from .rollouts import EpisodeMemo, RolloutHooks, lockstep_rollouts


@register_algorithm("moghs", "multi-objective GHS: one universal heuristic V(d, w) over sampled preferences")
class MOGHS(LearningAlgorithm):
    config_class = MOGHSConfig

    @classmethod
    def check(cls, config, objectives):
        super().check(config, objectives)
        if config.weight is not None:
            raise ConfigError("moghs samples a preference weight every episode; 'weight' is for ghs")

    def __init__(self, config, objectives, space, encoder=None):
        super().__init__(config, objectives, space)
        from moghs.heuristic import FeatureEncoder, UniversalHeuristic
        torch.manual_seed(config.seed)
        self.encoder = encoder or FeatureEncoder(space.grammar)
        self.learner = Learner(UniversalHeuristic(self.encoder, self.m, config.max_nodes), config.lr)
        self.dag = DesignDAG(self.m, space.initial)
        self.counts: dict = {}
        self._eps = (1.0, 1.0)
        self._w = None

    # -- design phase --------------------------------------------------------
    def _score_under(self, w):
        net = self.learner.net

        def score(keys):
            net.eval()
            return net.scores(encodings(self.space, self.encoder, keys), w)
        return score

    def _hooks(self) -> RolloutHooks:
        dag = self.dag

        def child_filter(key, kids):
            return {a: kg for a, kg in kids.items() if not dag.is_invalid(kg[0])}

        def on_expand(key, kids):
            dag.expand(key, tuple(k for k, _ in kids.values()))

        space = self.space

        def on_transition(parent, child, depth):
            dag.add_edge(parent, child, depth, space.derivation(child))

        def on_fail(key, reason):
            dag.mark_invalid(key, reason)

        return RolloutHooks(child_filter, on_expand, on_transition, on_fail, lambda: dag.exhausted)

    def propose_batch(self, episode: int) -> list[Proposal]:
        c = self.config
        eps, eps_sample = self._eps = schedules(c, episode)
        out: list[Proposal] = []
        memo = EpisodeMemo()
        for _ in range(c.batch):
            out.append(self._propose_slot(episode, eps, eps_sample, {p.request.key for p in out},
                                          memo))
        return out

    def _propose_slot(self, episode, eps, eps_sample, taken, memo) -> Proposal:
        """B = 1's design phase under a fresh weight; the best candidate not in ``taken``."""
        c = self.config
        w = sample_weights(self.rng, self.m, norm=c.weight_norm).astype(np.float32)
        self._w = w
        k = 1 if self.rng.random() < eps_sample else c.num_samples
        score = self._score_under(w)
        values: dict[str, float] = {}  # this slot's scores, for its further rounds
        cands, rounds = [], 0
        while not any(cd.key not in taken for cd in cands):
            if rounds == c.max_trials:
                raise SearchError(f"episode {episode}: {rounds} rounds of rollouts found no design "
                                  f"that is not already in the batch of {c.batch} (lower --batch)")
            rounds += 1
            cands += lockstep_rollouts(self.space, self.rng, k, c.depth, eps, score, c.max_trials,
                                       self._hooks(), self.counts, memo, values)
        encs = encodings(self.space, self.encoder, [cd.key for cd in cands])
        self.learner.net.eval()
        values = self.learner.net.predict(encs, w)
        scores = values @ w
        left = np.flatnonzero([cd.key not in taken for cd in cands])
        best = int(left[np.argmax(scores[left])])  # first wins ties
        chosen = cands[best]
        info = {"weight": w.tolist(), "eps": eps, "eps_sample": eps_sample, "num_samples": k,
                "predicted": values[best].tolist(),
                "repeated": self.dag.front(chosen.key) is not None}
        if c.batch > 1:
            info["rollouts"] = len(cands)
        return Proposal(EvalRequest(chosen.key, tuple(chosen.rules), self.draw_seeds()), info,
                        chosen.path)

    # -- after evaluation ----------------------------------------------------
    def observe_batch(self, episode, proposals, outcomes) -> dict:
        for proposal, outcome in zip(proposals, outcomes):
            self.dag.evaluated(proposal.request.key, outcome.vector(self.config.invalid_reward))
        record = {"dag": self.dag.take_log()}
        record["loss"] = self.learn()
        return record

    def replay(self, episode, record) -> None:
        self.dag.replay(record["dag"], self.space.register)

    @property
    def pool(self) -> list[str]:
        return self.dag.pool

    def batch_loss(self, keys):
        c = self.config
        weights = sample_weights(self.rng, self.m, c.num_weights, c.weight_norm)
        targets = self.dag.targets(keys, weights)  # [n, n_w, m]
        return self.learner.net.loss_grid(encodings(self.space, self.encoder, keys),
                                          weights.astype(np.float32), targets.astype(np.float32))

    def progress(self) -> dict:
        return {"eps": self._eps[0], "dag_states": len(self.dag.nodes), "pool": len(self.dag.pool)}
