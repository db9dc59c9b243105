"""Timing of the heuristic (not a test; pytest does not collect this file).

Run:  python tests/heuristic/bench_heuristic.py [--threads 2]

(a) ``FeatureEncoder.encode`` per new graph (cache miss) and per cache hit;
(b) forward (no grad) of 160 graphs of ~20 links (a lockstep design-phase step);
(c) forward + backward + Adam for 320 pairs = 32 designs x 10 weights of ~20
    links (one learning-phase step; the search does 25 per episode), with the
    factored first layer (designs padded once) and, for comparison, with w
    appended literally to 320 padded graphs.
"""

from __future__ import annotations

import argparse
import random
import statistics
import time

import numpy as np
import torch

from moghs.grammar import load_grammar
from moghs.heuristic import FeatureEncoder, ScalarHeuristic, UniversalHeuristic
from moghs.robot import build_robot


def random_designs(grammar, count: int, lo: int, hi: int, seed: int = 0, max_steps: int = 40):
    """States (partial or complete) with lo..hi links from random derivations."""
    rng = random.Random(seed)
    out, seen = [], set()
    while len(out) < count:
        g = grammar.initial()
        for _ in range(max_steps):
            acts = grammar.applicable(g)
            if not acts:
                break
            g = grammar.apply(g, rng.choice(acts))
            n = len(build_robot(g).links)
            if lo <= n <= hi and id(g) not in seen:
                seen.add(id(g))
                out.append(g)
                break
    return out


def best_of(fn, repeats: int) -> tuple[float, float]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--objectives", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    grammar = load_grammar()
    m = args.objectives

    designs = random_designs(grammar, 480, 18, 22)
    sizes = [len(build_robot(g).links) for g in designs]
    print(f"threads={torch.get_num_threads()} m={m}; {len(designs)} designs, links "
          f"{min(sizes)}..{max(sizes)} (mean {np.mean(sizes):.1f})")

    # (a) encode
    enc = FeatureEncoder(grammar)
    t0 = time.perf_counter()
    encs = [enc.encode(g) for g in designs]
    t_miss = (time.perf_counter() - t0) / len(designs)
    t0 = time.perf_counter()
    for g in designs:
        enc.encode(g)
    t_hit = (time.perf_counter() - t0) / len(designs)
    print(f"(a) encode: {t_miss * 1e6:.0f} us per new graph (incl. robot build), "
          f"{t_hit * 1e6:.1f} us per cache hit")

    V = UniversalHeuristic(enc, m)
    S = ScalarHeuristic(enc)
    w = np.random.default_rng(0).dirichlet(np.ones(m)).astype(np.float32)

    # (b) design-phase forward, 160 graphs
    batch = encs[:160]
    V.predict(batch, w)
    best, med = best_of(lambda: V.predict(batch, w), args.repeats)
    print(f"(b) forward 160 graphs, MOGHS V(d,w): best {best * 1e3:.1f} ms, median {med * 1e3:.1f} ms")
    best, med = best_of(lambda: S.predict(batch), args.repeats)
    print(f"    forward 160 graphs, GHS V(d):     best {best * 1e3:.1f} ms, median {med * 1e3:.1f} ms")
    gb = designs[:160]
    best, med = best_of(lambda: V.predict(gb, w), args.repeats)
    print(f"    same from graphs (cache hits + padding): best {best * 1e3:.1f} ms")

    # (c) learning step: 32 designs x 10 weights
    rng = np.random.default_rng(1)
    d_enc = encs[160:192]
    weights = rng.dirichlet(np.ones(m), size=10).astype(np.float32)  # [10, m]
    targets = rng.normal(size=(32, 10, m)).astype(np.float32)
    for factored in (True, False):
        V.factored = factored
        opt = torch.optim.Adam(V.parameters(), lr=1e-4)

        def step():
            opt.zero_grad(set_to_none=True)
            loss = V.loss_grid(d_enc, weights, targets)
            loss.backward()
            opt.step()

        step()
        best, med = best_of(step, args.repeats)
        name = "factored (32 padded designs)" if factored else "literal (320 padded graphs)"
        print(f"(c) train step 320 pairs, {name}: best {best * 1e3:.1f} ms, median {med * 1e3:.1f} ms"
              f" -> 25 steps = {25 * med:.2f} s/episode")
    V.factored = True

    # GHS learning step (32 designs, no weights)
    opt = torch.optim.Adam(S.parameters(), lr=1e-4)
    tgt = rng.normal(size=32).astype(np.float32)

    def ghs_step():
        S.train_step(opt, d_enc, tgt)

    ghs_step()
    best, med = best_of(ghs_step, args.repeats)
    print(f"    GHS train step 32 designs: median {med * 1e3:.1f} ms -> 25 steps = {25 * med:.2f} s")


if __name__ == "__main__":
    main()
