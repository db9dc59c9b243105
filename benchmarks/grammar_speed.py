"""Rule applications per second on random derivations of a grammar.

One "application" is one ``Grammar.try_apply`` plus ``design_key`` of its result,
which is what a search does for every expanded child. ``applicable()`` calls are
timed separately (a search calls it once per visited state). Derivations choose
uniformly among the applicable rules, start from the initial graph and stop at
a complete design, a dead end or the depth limit. Seeded, so runs are
comparable; the rate depends on the machine, so the core count is printed too.

    python benchmarks/grammar_speed.py [--seconds S] [--grammar NAME_OR_PATH]
                                       [--depth D] [--seed N] [--profile]

Target: >= 10,000 applications/s for the built-in grammar.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import platform
import pstats
import random
import sys
import time
from pathlib import Path

try:
    import moghs  # noqa: F401
except ImportError:  # running from a checkout without PYTHONPATH=src
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from moghs.grammar import design_key, initial_graph, load_grammar  # noqa: E402

TARGET = 10_000


def run(grammar, seconds: float, depth: int, seed: int) -> dict:
    rng = random.Random(seed)
    clock = time.perf_counter
    n_apply = n_applicable = n_derivations = n_terminal = n_steps_total = 0
    t_apply = t_applicable = 0.0
    start = clock()
    while clock() - start < seconds:
        g = initial_graph()
        n_derivations += 1
        for _ in range(depth):
            t0 = clock()
            app = grammar.applicable(g)
            t1 = clock()
            t_applicable += t1 - t0
            n_applicable += 1
            if not app:
                break
            index = rng.choice(app)
            t0 = clock()
            out = grammar.try_apply(g, index)
            design_key(out)
            t1 = clock()
            t_apply += t1 - t0
            n_apply += 1
            n_steps_total += 1
            g = out
        if g.is_terminal:
            n_terminal += 1
    wall = clock() - start
    return {
        "wall_s": wall, "derivations": n_derivations, "terminal": n_terminal,
        "applications": n_apply, "apply_s": t_apply,
        "applicable_calls": n_applicable, "applicable_s": t_applicable,
        "mean_depth": n_steps_total / max(n_derivations, 1),
    }


def report(r: dict, grammar, args) -> None:
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    apps_rate = r["applications"] / r["apply_s"] if r["apply_s"] else float("nan")
    app_rate = r["applicable_calls"] / r["applicable_s"] if r["applicable_s"] else float("nan")
    steps_rate = r["applications"] / r["wall_s"]
    from moghs.machine import describe as describe_machine
    print(f"machine           : {platform.machine()}, {describe_machine()}")
    print(f"cores             : os.cpu_count()={os.cpu_count()}, usable={affinity} "
          "(the benchmark is single-threaded)")
    print(f"python            : {platform.python_implementation()} {platform.python_version()}")
    print(f"grammar           : {grammar.name} ({len(grammar.rules)} rules), depth <= {args.depth}, "
          f"seed {args.seed}")
    print(f"derivations       : {r['derivations']} ({r['terminal']} complete), "
          f"mean length {r['mean_depth']:.1f}")
    print(f"applications      : {r['applications']} in {r['apply_s']:.2f} s "
          f"-> {apps_rate:,.0f} applications/s (try_apply + design_key)")
    print(f"  per application : {1e6 / apps_rate:.1f} us")
    print(f"applicable() calls: {r['applicable_calls']} in {r['applicable_s']:.2f} s "
          f"-> {app_rate:,.0f} calls/s ({1e6 / app_rate:.1f} us each)")
    print(f"derivation steps  : {steps_rate:,.0f} steps/s overall (applicable + apply + key, "
          f"{r['wall_s']:.2f} s wall)")
    verdict = "meets" if apps_rate >= TARGET else "BELOW"
    print(f"target            : {TARGET:,} applications/s -> {verdict} target")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="how long to run (default 5)")
    parser.add_argument("--grammar", default=None, help="built-in name or .dot path (default terrestrial)")
    parser.add_argument("--depth", type=int, default=40, help="maximum derivation length (default 40)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--profile", action="store_true", help="also print a cProfile summary")
    args = parser.parse_args(argv)

    grammar = load_grammar(args.grammar)
    run(grammar, min(0.3, args.seconds), args.depth, args.seed + 1)  # warm-up
    result = run(grammar, args.seconds, args.depth, args.seed)
    report(result, grammar, args)

    if args.profile:
        profiler = cProfile.Profile()
        profiler.enable()
        run(grammar, args.seconds, args.depth, args.seed)
        profiler.disable()
        out = io.StringIO()
        stats = pstats.Stats(profiler, stream=out).sort_stats("tottime")
        stats.print_stats(25)
        print("\ncProfile (sorted by own time; absolute times include profiler overhead):")
        print(out.getvalue())
    return 0


if __name__ == "__main__":
    sys.exit(main())
