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
                                            [--per-slot]

``--slots N`` designs only the first N slots of the batch (a quicker look);
``--per-slot`` (W = 0 only) prints, for each slot of the first pass, its seconds, the states
its rollouts scored and the rollouts that failed and restarted (a self-colliding design, no
action left), which is what a slot's time goes to late in a long search.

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
                slots=None if watched is None else watched[:algo.config.batch])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path, help="a batched moghs run with a checkpoint")
    p.add_argument("--workers", default="0,1,2", help="design workers to compare (default 0,1,2)")
    p.add_argument("--passes", type=int, default=2, help="design phases per W (default 2)")
    p.add_argument("--slots", type=int, default=None,
                   help="design only the first N slots of the batch (default: all)")
    p.add_argument("--per-slot", action="store_true",
                   help="with W = 0: each slot's seconds, scored states and restarts")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    counts = [int(w) for w in args.workers.split(",") if w]
    if args.slots is not None and args.slots < 2:
        p.error("--slots must be at least 2 (a batch)")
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
