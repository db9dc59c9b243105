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

Objective scales (``objective_scales = s``, default none): the paper scalarises raw rewards,
so an objective with a wide range takes most preferences. On flat-design (fast planner,
seed 0 of ``results/flat-design-fast1000``) the single-link robot scores (flat 4.0, design 10)
and the best walker MOGHS found (4.35, 0.37): the single link maximises w·r for 96.5 % of
uniform preferences, and MOGHS evaluated it 854 times in 1000 episodes (81 distinct designs;
``benchmarks/search_coverage.py``). With ``s`` the search compares r_i / s_i everywhere: the
DAG's fronts, their argmax targets, and the rollouts' w·V, the network predicting scaled
vectors; records, the archive and every metric stay in raw rewards (predictions are recorded
rescaled). An argmax is unchanged by an offset, so only the scales matter; s = (1, 10), the
spans of flat and design on that front, leaves the single link 73.5 % of the preferences.

Forked slots (``design_workers = n``, n ≥ 1, for B > 1): the slots of a batch no longer
run one after another. Each starts from the state of the episode's start, with a random
stream of its own (seeded from the run's stream), in one of n forked copies of the driver
(:mod:`moghs.search.forked`); what each slot's rollouts add to the DAG and the design
space is then merged in slot order, and the slots take their designs in slot order, the
best candidate that no earlier slot took (another round, run on the merged state, when
none is left). The design phase of a large batch is the driver's longest phase (32 slots
at 7.4 s each in the B = 32 run of ``results/batch-quality``); forked, it takes the
longest slot's time on enough cores instead of the sum. A slot no longer sees what the
earlier slots of its batch found (an invalid state they marked, a key's first route), so
the search is a different one from ``design_workers = 0``'s; but it is one search for
every n ≥ 1: n says only how many cores compute it. That costs work: late in a long
search most of a slot's time goes to rollouts that end in self-colliding designs and
restart, and the marks of earlier slots prune those. Measured on episode 21 of the B = 32
run (benchmarks/design_workers.py, 2 cores): 8.65 s per slot with n = 0, 15.6 s with
n = 1 (1.8 times the work), 8.5 s with n = 2; so forked slots pay off from about three
cores on, and only where a slot takes seconds (in a young search a fork costs more than
its slot: a 64-slot mock episode designed in 1.63 s with n = 0, 4.00 s with n = 2).

Overlapped learning (``overlap_learning``): the episode's learning runs in a thread beside
the next episode's design and evaluation (:meth:`LearningAlgorithm.start_learning`, started
by the driver after the checkpoint), and the design phase asks :attr:`designer`, a copy of
the network that lags one learning phase behind. On a cluster an episode then takes about
design + max(evaluation, learning) instead of their sum.

Designing ahead (``design_ahead``): episode e + 1's batch is designed in a thread while e's
is evaluated (:meth:`LearningAlgorithm.start_design_ahead`), and e is observed once both
are done; so e + 1 sees neither e's results (its DAG values, its invalid marks) nor e's
learning, and e's checkpoint holds e + 1's batch. On a cluster an episode then takes about
max(evaluation, design) + learning. The design thread is pure Python and holds the GIL
most of the time, so beside ``overlap_learning``'s thread on a driver with few cores the
two slow each other down (measured on 2 cores in benchmarks/ray_scaling.py).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from moghs.config import ConfigError

from ..config import MOGHSConfig
from ..dag import DesignDAG
from ..evaluator import EvalRequest
from ..forked import forked_map
from ..weights import sample_weights
from .base import Proposal, SearchError, register_algorithm
from .learning import Learner, LearningAlgorithm, encodings, schedules
from .rollouts import Candidate, EpisodeMemo, RolloutHooks, lockstep_rollouts


@dataclasses.dataclass
class _SlotDesign:
    """What a forked slot's design phase sends back: its choices, and what its rollouts
    taught the DAG, the design space and the failure counts (to merge in slot order)."""
    weight: np.ndarray
    num_samples: int
    candidates: list[Candidate]
    values: dict[str, float]  # its scores, for another round on the merged state
    rng_state: dict
    dag_log: list
    space_log: list
    counts: dict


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
        import torch  # here, not at import: listing the algorithms (--help) needs no torch
        torch.manual_seed(config.seed)
        self.encoder = encoder or FeatureEncoder(space.grammar)
        self.learner = Learner(UniversalHeuristic(self.encoder, self.m, config.max_nodes),
                               config.adam_lr)
        self.dag = DesignDAG(self.m, space.initial)
        self.counts: dict = {}
        self._eps = (1.0, 1.0)

    # -- design phase --------------------------------------------------------
    def _score_under(self, w):
        net = self.designer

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
        ahead = self.designed_ahead(episode)
        return ahead if ahead is not None else self.design_batch(episode)

    def design_batch(self, episode: int) -> list[Proposal]:
        c = self.config
        eps, eps_sample = self._eps = schedules(c, episode)
        if c.design_workers:
            return self._propose_forked(episode, eps, eps_sample)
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
        k = 1 if self.rng.random() < eps_sample else c.num_samples
        values: dict[str, float] = {}  # this slot's scores, for its further rounds
        cands = self._more_rounds(episode, self.rng, w, k, eps, [], taken, memo, values)
        return self._choose(cands, taken, w, k, eps, eps_sample)

    def _more_rounds(self, episode, rng, w, k, eps, cands, taken, memo, values, rounds=0):
        """Rounds of K rollouts until a candidate is not in ``taken``."""
        c = self.config
        score = self._score_under(w)
        cands = list(cands)
        while not any(cd.key not in taken for cd in cands):
            if rounds == c.max_trials:
                raise SearchError(f"episode {episode}: {rounds} rounds of rollouts found no design "
                                  f"that is not already in the batch of {c.batch} (lower --batch)")
            rounds += 1
            cands += lockstep_rollouts(self.space, rng, k, c.depth, eps, score, c.max_trials,
                                       self._hooks(), self.counts, memo, values)
        return cands

    def _propose_forked(self, episode, eps, eps_sample) -> list[Proposal]:
        """The batch with every slot designed from the episode's starting state, in
        ``design_workers`` forked copies of this process (module docstring)."""
        c = self.config
        seeds = [int(s) for s in self.rng.integers(0, 2 ** 63 - 1, size=c.batch)]

        def design(seed: int) -> _SlotDesign:  # runs in a forked child
            self.dag.take_log()
            self.space.take_log()
            before = dict(self.counts)
            rng = np.random.default_rng(seed)
            w = sample_weights(rng, self.m, norm=c.weight_norm).astype(np.float32)
            k = 1 if rng.random() < eps_sample else c.num_samples
            values: dict[str, float] = {}
            cands = self._more_rounds(episode, rng, w, k, eps, [], set(), EpisodeMemo(), values)
            counts = {r: n - before.get(r, 0) for r, n in self.counts.items()
                      if n != before.get(r, 0)}
            return _SlotDesign(w, k, cands, values, rng.bit_generator.state,
                               self.dag.take_log(), self.space.take_log(), counts)

        slots = forked_map(design, seeds, c.design_workers)
        for sd in slots:  # what every slot learnt, in slot order
            self.space.merge_log(sd.space_log)
            self.dag.replay(sd.dag_log, self.space.register, keep_log=True)
            for reason, n in sd.counts.items():
                self.counts[reason] = self.counts.get(reason, 0) + n
        out: list[Proposal] = []
        memo = EpisodeMemo()
        for sd in slots:
            taken = {p.request.key for p in out}
            rng = np.random.default_rng()  # the slot's stream, for a round on the merged state
            rng.bit_generator.state = sd.rng_state
            cands = self._more_rounds(episode, rng, sd.weight, sd.num_samples, eps,
                                      sd.candidates, taken, memo, sd.values, rounds=1)
            out.append(self._choose(cands, taken, sd.weight, sd.num_samples, eps, eps_sample))
        return out

    def _choose(self, cands, taken, w, k, eps, eps_sample) -> Proposal:
        """The candidate not in ``taken`` that w·V(c, w) ranks first."""
        c = self.config
        encs = encodings(self.space, self.encoder, [cd.key for cd in cands])
        net = self.designer
        net.eval()
        values = net.predict(encs, w)
        scores = values @ w
        left = np.flatnonzero([cd.key not in taken for cd in cands])
        best = int(left[np.argmax(scores[left])])  # first wins ties
        chosen = cands[best]
        info = {"weight": w.tolist(), "eps": eps, "eps_sample": eps_sample, "num_samples": k,
                "predicted": self._raw_units(values[best]).tolist(),
                "repeated": self.dag.front(chosen.key) is not None}
        if c.batch > 1:
            info["rollouts"] = len(cands)
        return Proposal(EvalRequest(chosen.key, tuple(chosen.rules), self.draw_seeds()), info,
                        chosen.path)

    def _raw_units(self, v: np.ndarray) -> np.ndarray:
        """A prediction (in the search's units) in the rewards' units, as records keep them."""
        scales = self.config.objective_scales
        return v if scales is None else v * np.asarray(scales, dtype=v.dtype)

    # -- after evaluation ----------------------------------------------------
    def observe_batch(self, episode, proposals, outcomes) -> dict:
        for proposal, outcome in zip(proposals, outcomes):
            self.dag.evaluated(proposal.request.key,
                               self.search_units(outcome.vector(self.config.invalid_reward)))
        record = {"dag": self.dag.take_log()}
        # with overlap_learning the driver starts this episode's learning after its checkpoint
        # (start_learning), and the loss here is the previous episode's
        record["loss"] = self.finish_learning() if self.overlaps_learning else self.learn()
        return record

    def replay(self, episode, record) -> None:
        self.dag.replay(record["dag"], self.space.register)

    @property
    def pool(self) -> list[str]:
        return self.dag.pool

    def batch_inputs(self, keys):
        c = self.config
        weights = sample_weights(self.rng, self.m, c.num_weights, c.weight_norm)
        targets = self.dag.targets(keys, weights)  # [n, n_w, m]
        return (encodings(self.space, self.encoder, keys), weights.astype(np.float32),
                targets.astype(np.float32))

    def inputs_loss(self, inputs):
        return self.learner.net.loss_grid(*inputs)

    def progress(self) -> dict:
        return {"eps": self._eps[0], "dag_states": len(self.dag.nodes), "pool": len(self.dag.pool)}
