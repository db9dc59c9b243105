"""What forked design workers (MOGHS ``design_workers``) save in a long batched search.

A batched MOGHS episode designs its B slots on the driver, and late in a long search that
is its longest phase (the B = 32 run of ``results/batch-quality``: a median 7.4 s per slot).
This restores a recorded batched MOGHS run at its latest checkpoint (an unfinished run
keeps one; a compacted finished run does not) and times the design phase of its next
episode under each ``--workers`` W: 0 is the slots one after another, W >= 1 each slot in a
forked copy of the driver, W at a time. Each W starts from a fresh restore in a process of
its own, so none profits from another's caches; two passes per W (the second on the state
the first left, closer to a running search whose caches are warm). Nothing is evaluated
and nothing is written to the run.

    python benchmarks/design_workers.py RUN [--workers 0,1,2] [--passes 2] [--slots N]
                                            [--per-slot] [--cores C]

``--slots N`` designs N slots instead of the run's B (fewer for a quicker look, or more: a
forked slot's work does not depend on B, since every slot starts from the episode's state);
``--per-slot`` prints, for each slot of the first pass, its seconds: with W = 0 also the
states its rollouts scored and the rollouts that failed and restarted (a self-colliding
design, no action left), which is what a slot's time goes to late in a long search; with
W >= 1 the seconds each forked child computed, timed in the child.

``--cores C`` (with W >= 1) projects each pass's design phase onto a driver with C cores
running C forked slots at once, from what was measured here: the slots' own seconds,
scheduled longest first onto C cores (so a driver with C >= B waits for its longest slot),
plus everything this pass spent outside the children's work (forking, sending the
results back, merging them in slot order, and the further rounds on the merged state
when a slot's candidates were all taken), all counted as serial. Use W = 1 for it: the
children then run one at a time, each on a core of its own, as they would on C cores.

Forked slots are a different search from W = 0 (each slot starts from the episode's state),
so the designs differ; between two W >= 1 they are the same (tests/search/test_forked.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path

try:
    import moghs  # noqa: F401
except ImportError:  # running from a checkout without PYTHONPATH=src
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))


def _watch_slots(algo) -> list[dict]:
    """Per-slot seconds, scored states and restarts of the W = 0 design phase."""
    slots: list[dict] = []
    score_under, propose_slot = algo._score_under, algo._propose_slot
    scored = [0]

    def counting_score(w):
        score = score_under(w)

        def run(keys):
            scored[0] += len(keys)
            return score(keys)
        return run

    def timed_slot(*args, **kwargs):
        before, n0, start = dict(algo.counts), scored[0], time.perf_counter()
        proposal = propose_slot(*args, **kwargs)
        slots.append(dict(seconds=time.perf_counter() - start, scored=scored[0] - n0,
                          restarts={k: v - before.get(k, 0) for k, v in algo.counts.items()
                                    if v != before.get(k, 0)}))
        return proposal

    algo._score_under, algo._propose_slot = counting_score, timed_slot
    return slots


def _watch_forked() -> dict:
    """The seconds each forked slot computed (timed in its child), and the seconds the
    forked phase took in the parent, per pass (appended by each ``propose_batch``)."""
    import moghs.search.algorithms.moghs as moghs_module
    forked_map = moghs_module.forked_map
    seen: dict = {"slots": [], "forked": []}

    def timed_map(fn, items, workers):
        def timed(item):  # runs in the child
            start = time.perf_counter()
            out = fn(item)
            return out, time.perf_counter() - start
        start = time.perf_counter()
        pairs = forked_map(timed, items, workers)
        seen["forked"].append(time.perf_counter() - start)
        seen["slots"].append([seconds for _, seconds in pairs])
        return [out for out, _ in pairs]

    moghs_module.forked_map = timed_map
    return seen


def makespan(seconds: list[float], cores: int) -> float:
    """The wall time of jobs of these lengths on ``cores`` cores, longest first, each to
    the core that frees first (at most 4/3 of the best schedule; exact for cores >= jobs)."""
    free = [0.0] * max(1, min(cores, len(seconds)))
    for s in sorted(seconds, reverse=True):
        i = free.index(min(free))
        free[i] += s
    return max(free)


def project(r: dict, cores: int) -> list[dict]:
    """Per pass: the design phase on a driver with ``cores`` cores (module docstring)."""
    out = []
    for total, forked, slots in zip(r["seconds"], r["forked"], r["forked_slots"]):
        outside = total - sum(slots)  # forks, results, merges, further rounds: all serial
        out.append(dict(total=total, work=sum(slots), longest=max(slots),
                        outside=outside, projected=makespan(slots, cores) + outside,
                        merge=total - forked))
    return out


def one(run: Path, workers: int, passes: int, slots: int | None = None,
        per_slot: bool = False) -> dict:
    """Restore ``run`` and time ``passes`` design phases with ``workers`` (this process)."""
    from moghs.experiments.store import RunStore
    from moghs.search.algorithms.learning import torch_threads
    from moghs.search.pareto import ParetoArchive
    from moghs.search.run import LongLivedHeap, restore
    from moghs.search.session import SearchSettings, build
    store = RunStore.open(run, readonly=True)
    try:
        settings = SearchSettings.from_json(dict(store.settings))
        if settings.algo != "moghs" or settings.batch < 2:
            raise SystemExit(f"{run}: a batched moghs run is needed (got {settings.algo}, "
                             f"B = {settings.batch})")
        algo, evaluator = build(settings)
        evaluator.close()
        heap = LongLivedHeap()
        start = time.perf_counter()
        episode = restore(algo, store, ParetoArchive(algo.m), algo.config.invalid_reward, heap)
        restored = time.perf_counter() - start
    finally:
        store.close()
    if episode == 0:
        raise SystemExit(f"{run}: no checkpoint to restore (a compacted finished run keeps none)")
    algo.config = dataclasses.replace(algo.config, design_workers=workers,
                                      batch=slots or algo.config.batch)
    watched = _watch_slots(algo) if per_slot and workers == 0 else None
    forked = _watch_forked() if workers >= 1 else None
    seconds = []
    try:
        with torch_threads(1):
            for _ in range(passes):
                start = time.perf_counter()
                algo.propose_batch(episode)
                seconds.append(time.perf_counter() - start)
                heap.settle()
    finally:
        heap.release()
    return dict(workers=workers, episode=episode, batch=algo.config.batch, restored=restored,
                seconds=seconds, states=len(algo.dag.nodes),
                slots=None if watched is None else watched[:algo.config.batch],
                forked=None if forked is None else forked["forked"],
                forked_slots=None if forked is None else forked["slots"])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path, help="a batched moghs run with a checkpoint")
    p.add_argument("--workers", default="0,1,2", help="design workers to compare (default 0,1,2)")
    p.add_argument("--passes", type=int, default=2, help="design phases per W (default 2)")
    p.add_argument("--slots", type=int, default=None,
                   help="design only the first N slots of the batch (default: all)")
    p.add_argument("--per-slot", action="store_true",
                   help="each slot's seconds (W = 0: with its scored states and restarts; "
                        "W >= 1: as its forked child computed it)")
    p.add_argument("--cores", type=int, default=None,
                   help="with W >= 1: project each pass's design phase onto a driver with C "
                        "cores (use W = 1)")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    counts = [int(w) for w in args.workers.split(",") if w]
    if args.slots is not None and args.slots < 2:
        p.error("--slots must be at least 2 (a batch)")
    if args.cores is not None and (args.cores < 1 or not any(counts)):
        p.error("--cores needs C >= 1 and a W >= 1 in --workers")
    if args.child:
        print(json.dumps(one(args.run, counts[0], args.passes, args.slots, args.per_slot)))
        return 0
    from moghs.machine import describe as describe_machine
    print(f"machine: {describe_machine()}; "
          f"{args.run}")
    print(f"{'W':>3} {'episode':>8} {'B':>4} {'restore s':>10} "
          + " ".join(f"{f'pass {i} s':>9}" for i in range(args.passes))
          + f" {'s/slot':>7} {'vs W=0':>7}")
    base = None
    for w in counts:
        extra = (["--slots", str(args.slots)] if args.slots else []) + \
            (["--per-slot"] if args.per_slot else [])
        out = subprocess.run([sys.executable, __file__, str(args.run), "--workers", str(w),
                              "--passes", str(args.passes), "--child", *extra],
                             capture_output=True, text=True)
        if out.returncode != 0:  # the child's own last line says why
            raise SystemExit((out.stderr.strip().splitlines() or ["failed"])[-1])
        r = json.loads(out.stdout.strip().splitlines()[-1])
        total = sum(r["seconds"])
        base = total if w == 0 else base
        ratio = f"{base / total:>7.2f}" if base else f"{'':>7}"
        print(f"{w:>3} {r['episode']:>8} {r['batch']:>4} {r['restored']:>10.1f} "
              + " ".join(f"{s:>9.1f}" for s in r["seconds"])
              + f" {total / (args.passes * r['batch']):>7.2f} {ratio}", flush=True)
        for i, slot in enumerate(r.get("slots") or []):
            restarts = ", ".join(f"{k} {v}" for k, v in sorted(slot["restarts"].items()))
            print(f"      slot {i:>3}: {slot['seconds']:>7.2f} s, {slot['scored']:>7} states "
                  f"scored, restarts: {restarts or 'none'}")
        if args.per_slot and r.get("forked_slots"):
            print("      forked slots of pass 0 (s): "
                  + " ".join(f"{s:.1f}" for s in r["forked_slots"][0]))
        if args.cores and r.get("forked_slots"):
            for i, q in enumerate(project(r, args.cores)):
                print(f"      pass {i} on {args.cores} cores: {q['projected']:.1f} s = slots "
                      f"scheduled {q['projected'] - q['outside']:.1f} s (longest {q['longest']:.1f} "
                      f"s; {q['work']:.1f} s of slot work) + outside the slots {q['outside']:.1f} "
                      f"s (of which merging and further rounds {q['merge']:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
