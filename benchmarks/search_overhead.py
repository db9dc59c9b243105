"""Search overhead of MOGHS per episode: the design phase and the learning phase.

Runs MOGHS with the mock evaluator (evaluation costs nothing, so what is left is
the search's own cost) at the paper's hyper-parameters: K = 16 candidates, depth
40, 25 Adam steps on batches of 32 states x N_w = 10 weights, and a 2000-episode
epsilon schedule. The first ``--episodes-before`` episodes (default 200) warm the
search up: epsilon decays, the DAG and training pool grow, so the design phase is
mostly greedy and the learning batches are full. The next ``--measure`` episodes
(default 20) are timed and the medians printed.

    python benchmarks/search_overhead.py [--episodes-before N] [--measure M]
                                         [--tasks a,b] [--seed S] [--threads T]

Targets (spec search.md §7): design phase <= 0.5 s and learning phase <= 2.5 s per
episode. Both depend on the machine, so the core count is printed with them.
The default run takes a while (200 episodes of ~2 s learning each); for a quick
check use ``--episodes-before 20 --measure 5``.

``--padding R`` then times one more learning phase of the final search state R times
each way, alternating, on the same batches from the same weights: with the designs
padded in size groups (``moghs.heuristic.features.size_groups``, what learning does) and
padded as one batch to its largest graph (what it did before). It prints both medians
and their ratio, measured in the same process, so that a shared machine's drift cancels.
"""

from __future__ import annotations

import os

# Busy-waiting OpenMP threads slow torch down many times over on a machine whose
# cores are shared; moghs.heuristic sets this too, but only takes effect if it
# happens before torch is first imported (which importing moghs.search does).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

try:
    import moghs  # noqa: F401
except ImportError:  # running from a checkout without PYTHONPATH=src
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from moghs.search import MemoryRecorder, SearchSettings, build, run_search  # noqa: E402

DESIGN_TARGET = 0.5  # seconds per episode
LEARN_TARGET = 2.5

# The paper's hyper-parameters (GHS's run values plus N_w = 10), written out so that a
# change of the defaults in moghs.search.config does not silently change the benchmark.
PAPER = dict(num_samples=16, depth=40, opt_iter=25, batch_size=32, num_weights=10, lr=1e-4,
             eps_start=1.0, eps_end=0.1, eps_decay=0.3, eps_sample_start=1.0,
             eps_sample_end=0.1, eps_sample_decay=0.3, max_nodes=80)
PAPER_EPISODES = 2000  # sets the epsilon schedule


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes-before", type=int, default=200, metavar="N",
                   help="untimed warm-up episodes (default 200)")
    p.add_argument("--measure", type=int, default=20, metavar="M",
                   help="timed episodes after the warm-up (default 20)")
    p.add_argument("--tasks", default="mock_a,mock_b", help="objective names for the mock evaluator")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=0, help="torch threads (default 0: all cores)")
    p.add_argument("--progress", action="store_true", help="print a line per episode")
    p.add_argument("--padding", type=int, default=0, metavar="R",
                   help="then time a learning phase R times with size-grouped and with "
                        "one-batch padding (default 0: not)")
    args = p.parse_args(argv)
    if args.episodes_before < 0 or args.measure < 1:
        p.error("--episodes-before must be >= 0 and --measure >= 1")
    total = args.episodes_before + args.measure
    if total > PAPER_EPISODES:
        p.error(f"at most {PAPER_EPISODES} episodes in all")

    tasks = [t for t in args.tasks.split(",") if t]
    settings = SearchSettings(algo="moghs", tasks=tasks, episodes=PAPER_EPISODES, seed=args.seed,
                              evaluator="mock",
                              algo_overrides=dict(PAPER, torch_threads=args.threads))
    settings.validate()
    algo, evaluator = build(settings)
    recorder = MemoryRecorder()
    start = time.perf_counter()
    last = [start]

    def progress(p):
        if args.progress:
            e = p.episode - 1
            t = recorder.timings[e]
            now = time.perf_counter()
            print(f"episode {e:4d}  K={recorder.infos[e]['num_samples']:2d}  "
                  f"design {t['design']:6.3f} s  learn {t['learn']:6.3f} s  "
                  f"pool {p.algorithm.get('pool', 0):5d}  wall {now - last[0]:6.2f} s", flush=True)
            last[0] = now

    try:
        run_search(algo, evaluator, recorder, on_progress=progress, stop_after=total)
    finally:
        evaluator.close()
    wall = time.perf_counter() - start

    measured = range(args.episodes_before, total)
    design = [recorder.timings[e]["design"] for e in measured]
    learn = [recorder.timings[e]["learn"] for e in measured]
    ks = [recorder.infos[e]["num_samples"] for e in measured]
    import torch
    med_design, med_learn = statistics.median(design), statistics.median(learn)
    from moghs.machine import describe as describe_machine
    from moghs.search.algorithms.learning import torch_threads
    with torch_threads(algo.torch_threads):  # the count the run learnt with
        threads = torch.get_num_threads()
    print(f"machine: {describe_machine()}, {platform.machine()}, torch {torch.__version__} "
          f"({threads} threads), OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}")
    print(f"settings: MOGHS K={PAPER['num_samples']} depth={PAPER['depth']} "
          f"opt_iter={PAPER['opt_iter']} batch={PAPER['batch_size']} N_w={PAPER['num_weights']} "
          f"episodes={PAPER_EPISODES} (epsilon schedule), mock evaluator, seed {args.seed}")
    print(f"ran {total} episodes in {wall:.1f} s; measured episodes {args.episodes_before}-{total - 1} "
          f"(K=16 in {sum(k == 16 for k in ks)} of {len(ks)}); DAG {len(algo.dag.nodes)} states, "
          f"pool {len(algo.dag.pool)}")
    ok_d, ok_l = med_design <= DESIGN_TARGET, med_learn <= LEARN_TARGET
    print(f"design phase   median {med_design:7.3f} s/episode  (min {min(design):.3f}, "
          f"max {max(design):.3f})  target <= {DESIGN_TARGET} s  {'OK' if ok_d else 'MISSED'}")
    print(f"learning phase median {med_learn:7.3f} s/episode  (min {min(learn):.3f}, "
          f"max {max(learn):.3f})  target <= {LEARN_TARGET} s  {'OK' if ok_l else 'MISSED'}")
    # Around episode 200 the outer epsilon is ~0.75, so most episodes sample K = 1
    # candidate; the K = 16 episodes are the expensive design phases.
    for k in sorted(set(ks)):
        dk = [d for d, kk in zip(design, ks) if kk == k]
        print(f"  design phase with K={k:2d}: median {statistics.median(dk):7.3f} s over "
              f"{len(dk)} episodes")
    if 16 not in ks:
        print("  (no K=16 episode measured: epsilon is still near 1; measure after more "
              "warm-up episodes)")
    if args.padding:
        padding_comparison(algo, args.padding)
    return 0


def padding_comparison(algo, repeats: int) -> None:
    """One learning phase on the same batches from the same weights, with designs padded in
    size groups and as one batch, alternating; medians and their ratio."""
    import copy

    import numpy as np

    import moghs.heuristic.universal as universal
    from moghs.search.algorithms.learning import torch_threads
    net, opt = algo.learner.net, algo.learner.opt
    weights, moments = copy.deepcopy(net.state_dict()), copy.deepcopy(opt.state_dict())
    batches = algo.learning_batches()
    grouped = universal.size_groups
    ways = {"size groups": grouped, "one batch": lambda sizes, *a, **k: [np.arange(len(sizes))]}
    seconds = {name: [] for name in ways}
    try:
        with torch_threads(algo.torch_threads):  # the run's count, as its learning had
            for _ in range(repeats):
                for name, groups in ways.items():
                    universal.size_groups = groups
                    net.load_state_dict(weights)
                    opt.load_state_dict(moments)
                    start = time.perf_counter()
                    algo.train(batches)
                    seconds[name].append(time.perf_counter() - start)
    finally:
        universal.size_groups = grouped
        net.load_state_dict(weights)
        opt.load_state_dict(moments)
    sizes = sorted(len(e[0]) for e in batches[0][0]) if batches else []
    print(f"padding: {len(batches)} steps of {len(sizes)} designs of {sizes[:1]}-{sizes[-1:]} "
          f"links, {repeats} times each way")
    med = {name: statistics.median(t) for name, t in seconds.items()}
    for name, t in seconds.items():
        print(f"  {name:11s} median {med[name]:7.3f} s per learning phase "
              f"({', '.join(f'{x:.2f}' for x in t)})")
    print(f"  one batch / size groups: {med['one batch'] / med['size groups']:.3f}")


if __name__ == "__main__":
    sys.exit(main())
