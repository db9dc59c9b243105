"""NSGA-II over rule sequences, driven through pymoo's ask/tell loop (NSGA-III at m >= 4).

The genotype is a vector of random keys, one gene in [0, 1] per derivation step
(``depth`` genes). Gene t picks among the rules that can still lead to a complete
design at step t: the children of the current graph (``DesignSpace.children``)
less those whose lower bound on the remaining steps exceeds the depth left, the
filter the GHS/MOGHS rollouts apply. Every genotype therefore decodes to a
derivation, so pymoo's real-valued SBX and polynomial mutation work unchanged and
nothing has to repair a rule sequence. A decode that ends incomplete or
self-colliding scores ``invalid_reward`` on every objective without an episode, as
does a repeat of a design already evaluated (its stored vector, so the planner is
not run twice on one design). An episode is the next individual of the current
offspring that needs an evaluation; once every individual has its fitness the
generation is told to pymoo and the next one asked for, inside ``propose``.

Randomness. pymoo >= 0.6.2 draws every random number of an algorithm from that
algorithm's own ``numpy.random.Generator`` (``random_state``, made in ``setup``
from the seed given there); earlier releases seeded numpy's global state (pymoo
issue #469), which is why pyproject requires 0.6.2. The global state is then
neither read nor written, so there is nothing to swap in and out around pymoo
calls (the tests perturb it mid-run to hold pymoo to that). pymoo's stream is seeded from
``(seed, 1)`` so that it is not the stream of the planner seeds (``self.rng``).

Resume. The pymoo object (operators, populations) could only be saved as a pickle,
and checkpoints are loaded with ``weights_only``; so it is never checkpointed. Each
episode record carries the evaluated key and vector instead, and :meth:`replay`
re-drives the very same ask/decode/tell sequence with the recorded vectors in
place of evaluations. The checkpoint holds the two RNG states and the loop's
position, which :meth:`load_state` checks against the replayed loop.

Batches. NSGA-II takes no ``--batch`` above 1 (:meth:`NSGA2Search.check` says so):
it already works on a population, and its episodes cannot be batched into equal
sizes. An episode is one individual that needs an evaluation, and the next
generation is asked for only once every individual of this one has its fitness,
so a batch of B could not run past the end of a generation, where fewer than B may
be left, and repeats and invalid decodes (no episode) make that count unknown in
advance. The population is the knob for how many designs a step decides on:
``--set pop_size=N``.
"""

from __future__ import annotations

import dataclasses
import math
from collections import OrderedDict

import numpy as np

from moghs.config import ConfigError

from ..config import RandomConfig, _need
from ..evaluator import EvalOutcome, EvalRequest
from .base import Algorithm, Proposal, SearchError, register_algorithm

VARIANTS = ("auto", "nsga2", "nsga3")
PYMOO_STREAM = 1  # pymoo's generator is seeded from (seed, PYMOO_STREAM)
OPTION_CACHE = 50_000  # derivation prefixes whose rule options are remembered


@dataclasses.dataclass(frozen=True)
class NSGA2Config(RandomConfig):
    """NSGA-II/III settings. ``depth`` is the genotype length; ``max_tries`` caps the genotypes
    one episode may decode without meeting a new valid design (invalid or already evaluated),
    so a converged or exhausted population fails with a message instead of looping.

    pop_size 40: the runs here have 1000-2000 evaluations, so 40 gives at least 25-50
    generations (more, counting repeats that cost no episode); NSGA-II's usual 100 would
    leave 10-20, too few for selection to act. pymoo's operator defaults are kept (SBX
    eta 15, p 0.9, polynomial mutation eta 20, one gene in ``depth`` mutated on average).
    variant "auto": NSGA-II up to three objectives; from four on, most of a population is
    mutually non-dominated and crowding distance stops discriminating, which NSGA-III's
    reference directions (Deb and Jain 2014) address. Its das-dennis directions use the
    most partitions whose count fits in ``pop_size``.
    """
    pop_size: int = 40
    variant: str = "auto"

    def __post_init__(self):
        super().__post_init__()
        # below 4 there is nothing to select: binary tournaments and SBX pairs would keep
        # meeting the same two or three individuals; above 10,000 one generation alone would
        # outlast the episode budgets this is made for
        _need(isinstance(self.pop_size, int) and not isinstance(self.pop_size, bool)
              and 4 <= self.pop_size <= 10_000, "pop_size", "an integer from 4 to 10000",
              self.pop_size)
        _need(self.variant in VARIANTS, "variant", f"one of {', '.join(VARIANTS)}", self.variant)


def resolve_variant(config: NSGA2Config, m: int) -> str:
    if config.variant == "auto":
        return "nsga3" if m >= 4 else "nsga2"
    return config.variant


def das_dennis_partitions(m: int, pop_size: int) -> int:
    """The most partitions whose C(p + m - 1, m - 1) directions fit in the population (0: none)."""
    p = 0
    while math.comb(p + m, m - 1) <= pop_size:
        p += 1
    return p


@register_algorithm("nsga2", "NSGA-II (pymoo) over random-key rule sequences; NSGA-III from four "
                             "objectives on (variant=auto)")
class NSGA2Search(Algorithm):
    config_class = NSGA2Config
    min_objectives = 2  # one objective has no front: GHS or random search fit it

    @classmethod
    def check(cls, config, objectives):
        if config.batch > 1:
            raise ConfigError(f"{cls.name} takes no batch (got {config.batch}): it evaluates a "
                              "population one individual per episode, and a generation's "
                              "individuals that need an evaluation do not split into equal "
                              "batches; set the population with --set pop_size=N instead")
        super().check(config, objectives)
        m = len(objectives)
        if resolve_variant(config, m) == "nsga3" and config.pop_size < m:
            raise ConfigError(f"nsga3 needs a population of at least one per objective for its "
                              f"reference directions: pop_size {config.pop_size} < {m} objectives")

    def __init__(self, config: NSGA2Config, objectives, space):
        super().__init__(config, objectives, space)
        self.variant = resolve_variant(config, self.m)
        self._ga = self._make_pymoo()
        self._invalid = np.full(self.m, float(config.invalid_reward))
        self._pop = None  # the offspring being evaluated (a pymoo Population)
        self._X: np.ndarray | None = None
        self._F: np.ndarray | None = None  # minimised: minus the reward vectors
        self._cursor = 0  # the next individual of _pop to decode
        self._generation = 0  # populations asked for so far (1: the initial sample)
        self._pending: tuple[int, str] | None = None  # (index, key) proposed, not yet observed
        self._known: dict[str, np.ndarray] = {}  # evaluated key -> its reward vector
        self._options: OrderedDict[tuple[int, ...], tuple[tuple[int, str], ...]] = OrderedDict()
        self.counts = {"lookups": 0, "invalid": 0}

    def _make_pymoo(self):
        from pymoo.algorithms.moo.nsga2 import NSGA2
        from pymoo.algorithms.moo.nsga3 import NSGA3
        from pymoo.core.problem import Problem
        from pymoo.core.termination import NoTermination
        from pymoo.util.ref_dirs import get_reference_directions
        c = self.config
        problem = Problem(n_var=c.depth, n_obj=self.m, xl=0.0, xu=1.0)
        if self.variant == "nsga3":
            ref_dirs = get_reference_directions(
                "das-dennis", self.m, n_partitions=das_dennis_partitions(self.m, c.pop_size))
            ga = NSGA3(ref_dirs=ref_dirs, pop_size=c.pop_size)
        else:
            ga = NSGA2(pop_size=c.pop_size)
        # the episode budget ends the run, not pymoo
        ga.setup(problem, termination=NoTermination(), seed=[c.seed, PYMOO_STREAM], verbose=False)
        return ga

    # -- decoding ----------------------------------------------------------------
    def _options_at(self, rules: tuple[int, ...], key: str, g, left: int):
        """(rule, child key) pairs open at this prefix, and the child graphs when just built.

        Keyed by the rule prefix, not the state key: the prefix fixes the graph and its node
        order, hence its children (a key alone does not, see space.py). A hit saves building
        every child; the chosen one is then rebuilt alone."""
        options = self._options.get(rules)
        if options is not None:
            self._options.move_to_end(rules)
            return options, None
        kids = self.space.children(g, rules, key)
        kids = {a: c for a, c in kids.items() if self.space.steps_to_complete(*c) <= left}
        options = tuple((a, c[0]) for a, c in kids.items())
        self._options[rules] = options
        if len(self._options) > OPTION_CACHE:
            self._options.popitem(last=False)
        return options, kids

    def decode(self, x) -> tuple[str, tuple[int, ...], list[str]]:
        """(design key, rules, path of state keys) of a genotype; the design may be invalid."""
        space, depth = self.space, self.config.depth
        key, g, rules, path = space.initial, space.initial_graph, (), [space.initial]
        for t in range(depth):
            if space.is_terminal(key):
                break
            options, kids = self._options_at(rules, key, g, depth - t - 1)
            if not options:
                break
            rule, child = options[min(int(x[t] * len(options)), len(options) - 1)]
            g = kids[rule][1] if kids is not None else space.grammar.try_apply(g, rule)
            rules += (rule,)
            key = child
            path.append(key)
        return key, rules, path

    # -- the pymoo loop ----------------------------------------------------------
    def _next_generation(self) -> None:
        if self._pop is not None:
            self._pop.set("F", self._F)
            self._ga.tell(infills=self._pop)
        pop = self._ga.ask()
        if pop is None or len(pop) == 0:
            raise SearchError(f"{self.variant}: generation {self._generation + 1} has no "
                              "offspring: pymoo's mating found no genotype that is not a "
                              "duplicate (the population has collapsed)")
        self._pop, self._X = pop, pop.get("X")
        self._F = np.full((len(pop), self.m), np.nan)
        self._cursor = 0
        self._generation += 1

    def _settle(self, vector: np.ndarray) -> None:
        self._F[self._cursor] = -vector
        self._cursor += 1

    def _walk(self) -> tuple[int, str, tuple[int, ...], list[str], int]:
        """Decode individuals up to the next one that needs an evaluation, giving the others
        their fitness on the way: (index, key, rules, path, individuals passed over)."""
        passed = 0
        while True:
            if self._pop is None or self._cursor == len(self._pop):
                self._next_generation()
            i = self._cursor
            key, rules, path = self.decode(self._X[i])
            if not self.space.is_valid_design(key):
                self.counts["invalid"] += 1
                self._settle(self._invalid)
            elif key in self._known:
                self.counts["lookups"] += 1
                self._settle(self._known[key])
            else:
                self._pending = (i, key)
                return i, key, rules, path, passed
            passed += 1
            if passed >= self.config.max_tries:
                raise SearchError(
                    f"{self.variant}: {passed} genotypes in a row (up to generation "
                    f"{self._generation}) decoded to invalid or already evaluated designs; the "
                    "population has converged or the reachable designs are used up (raise "
                    "max_tries or pop_size)")

    def propose(self, episode: int) -> Proposal:
        i, key, rules, path, passed = self._walk()
        info = {"variant": self.variant, "generation": self._generation, "index": i,
                "passed_over": passed}
        return Proposal(EvalRequest(key, rules, self.draw_seeds()), info, path)

    def _record(self, episode: int, key: str, vector: np.ndarray) -> dict:
        if self._pending is None or self._pending[1] != key:
            raise SearchError(f"episode {episode}: design {key} was not the one proposed")
        index = self._pending[0]
        self._pending = None
        self._known[key] = vector
        self._settle(vector)
        return {"key": key, "generation": self._generation, "index": index,
                "vector": [float(v) for v in vector]}

    def observe(self, episode: int, proposal: Proposal, outcome: EvalOutcome) -> dict:
        vector = outcome.vector(self.config.invalid_reward)
        return self._record(episode, proposal.request.key, vector)

    def replay(self, episode: int, record: dict) -> None:
        i, key, _, _, _ = self._walk()
        if (key, i, self._generation) != (record["key"], record["index"], record["generation"]):
            raise SearchError(
                f"episode {episode}: the replayed {self.variant} loop reached design {key} "
                f"(generation {self._generation}, individual {i}) where the run evaluated "
                f"{record['key']} (generation {record['generation']}, individual "
                f"{record['index']}); the run is not reproducible here (another pymoo version?)")
        self._record(episode, key, np.asarray(record["vector"], dtype=float))

    # -- checkpoints -------------------------------------------------------------
    def _position(self) -> dict:
        return {"generation": self._generation, "cursor": self._cursor,
                "evaluated": len(self._known)}

    def state(self):
        return {"rng": self.rng.bit_generator.state,
                "pymoo_rng": self._ga.random_state.bit_generator.state,
                "position": self._position()}

    def load_state(self, state):
        """Restore the planner-seed stream; the pymoo loop was rebuilt by :meth:`replay`, and
        must stand where the checkpoint says it stood."""
        if (state["position"] != self._position()
                or state["pymoo_rng"] != self._ga.random_state.bit_generator.state):
            raise SearchError(f"the checkpoint's {self.variant} loop ({state['position']}) is not "
                              f"where replaying the episodes led ({self._position()})")
        self.rng.bit_generator.state = state["rng"]

    def progress(self) -> dict:
        return {"generation": self._generation, "evaluated": len(self._known), **self.counts}
