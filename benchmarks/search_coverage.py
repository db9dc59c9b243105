"""Where a search's evaluations went: how many distinct designs, how often it re-evaluated
one, and which preferences make the design it re-evaluated most the best choice.

Why it exists: on flat-design (issue 12, item 6) MOGHS trailed random search and discrete
weights on hypervolume, and the first question is whether it explored at all. A preference
search scalarises raw rewards (w . r, as the paper), so an objective whose rewards span ten
times another's takes most preferences: `design` (10 / links) runs from 0.4 to 10, while a
walker's `flat` reward is a few tenths above the 4.0 of a robot standing still, and the
single-link robot (flat 4.0, design 10) then maximises w . r for nearly every w.

For each run of an experiment written by ``moghs compare`` it prints:

- evaluations, distinct designs, and the new designs in each tenth of the budget;
- the most evaluated design: its share of the evaluations, its reward vector, and (for a run
  whose episodes record their preference, MOGHS) how often it was chosen after the first
  30 % of the episodes, when ε has decayed;
- ``w-share``: the share of preferences w, uniform on the simplex (the distribution MOGHS
  samples from with ``weight_norm=l1``), under which that design maximises w . (r / s) over
  the run's Pareto front, s the ``--scales`` (default: none, the raw rewards the search
  compared); with ``--scales`` the same share as it would be under those ``objective_scales``;
- the best reward per objective, and the hypervolume (origin reference, as the tables) after
  each fifth of the evaluations, comparable across experiments at equal evaluations.

    python benchmarks/search_coverage.py EXP [--scales 1,10] [--samples 100000] [--out FILE]

It reads the runs only (read-only); nothing is evaluated.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

import numpy as np

try:
    import moghs  # noqa: F401
except ImportError:  # running from a checkout without PYTHONPATH=src
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from moghs.experiments.runs import hypervolume_after_each, read_run  # noqa: E402
from moghs.experiments.store import RunStore  # noqa: E402
from moghs.search.run import slot_info  # noqa: E402

SETTLED = 0.3  # the share of episodes after which ε is near its floor (eps_decay = 0.3)


def uniform_simplex(m: int, n: int, seed: int = 0) -> np.ndarray:
    """n preferences uniform on the simplex (Dirichlet(1, ..., 1))."""
    return np.random.default_rng(seed).dirichlet(np.ones(m), size=n)


def winning_share(front: np.ndarray, target: np.ndarray, weights: np.ndarray,
                  scales: np.ndarray) -> float:
    """The share of ``weights`` under which ``target`` maximises w . (r / s) over ``front``
    (``target`` included; a tie counts as a win)."""
    scaled = np.vstack([front, target]) / scales
    values = weights @ scaled.T
    return float(np.mean(values[:, -1] >= values.max(axis=1) - 1e-12))


def coverage(run: Path, summary, weights: np.ndarray, scales: np.ndarray | None) -> dict:
    """``summary``: the run's :func:`read_run`."""
    if not summary.keys:
        raise SystemExit(f"{run}: no evaluations recorded yet")
    store = RunStore.open(run, readonly=True)
    try:
        infos = {e: info for e, info, _ in store.episode_infos()}
    finally:
        store.close()
    keys, vectors, batch = summary.keys, summary.vectors, summary.batch
    seen: set[str] = set()
    fresh = []
    for k in keys:
        fresh.append(k not in seen)
        seen.add(k)
    tenth = max(1, len(keys) // 10)
    top, top_n = collections.Counter(keys).most_common(1)[0]
    top_vector = vectors[keys.index(top)]
    # evaluation i is slot i % B of episode i // B (episode, then slot: RunStore.evaluations)
    settled = [i for i in range(len(keys)) if i // batch >= SETTLED * summary.episodes_done]
    weighted = [i for i in settled if "weight" in slot_info(infos.get(i // batch, {}), i % batch)]
    s = np.ones(vectors.shape[1]) if scales is None else scales
    hv = hypervolume_after_each(summary)
    fifths = sorted({max(1, round(len(hv) * f / 5)) for f in range(1, 6)})
    return dict(run=run.name, evaluations=len(keys), distinct=len(seen),
                new_per_tenth=[int(sum(fresh[i:i + tenth])) for i in range(0, len(keys), tenth)],
                top_share=top_n / len(keys), top_vector=top_vector.tolist(),
                top_settled=(sum(keys[i] == top for i in weighted) / len(weighted)
                             if weighted else None),
                w_share=winning_share(summary.front, top_vector, weights, s),
                best=vectors.max(axis=0).tolist(),
                hv=[(n, hv[n - 1]) for n in fifths])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("experiment", type=Path)
    ap.add_argument("--scales", help="objective scales s (numbers separated by commas) under "
                    "which to compute the w-share; default: the raw rewards")
    ap.add_argument("--samples", type=int, default=100_000, help="preferences drawn")
    ap.add_argument("--out", type=Path, help="also write the table (markdown) here")
    ap.add_argument("--complete-only", action="store_true",
                    help="leave out the runs that have not finished (as moghs metrics does)")
    args = ap.parse_args(argv)
    runs = sorted(p.parent for p in (args.experiment / "runs").glob("*/run.sqlite"))
    if not runs:
        sys.exit(f"{args.experiment}: no runs under runs/ (is it an experiment written by "
                 "moghs compare?)")
    summaries = {r: read_run(r) for r in runs}
    left_out = []
    if args.complete_only:
        left_out = [r for r in runs if not summaries[r].complete]
        runs = [r for r in runs if r not in left_out]
        if not runs:
            sys.exit(f"{args.experiment}: no run is complete yet")
    if args.samples < 1:
        sys.exit("--samples must be at least 1")
    tasks = json.loads((args.experiment / "compare.json").read_text())["tasks"]
    scales = None
    if args.scales:
        try:
            scales = np.array([float(x) for x in args.scales.split(",")])
        except ValueError:
            sys.exit(f"--scales: expected numbers separated by commas, got {args.scales!r}")
        if len(scales) != len(tasks) or np.any(scales <= 0):
            sys.exit(f"--scales: expected {len(tasks)} numbers above 0 ({', '.join(tasks)})")
    weights = uniform_simplex(len(tasks), args.samples)
    rows = [coverage(run, summaries[run], weights, scales) for run in runs]
    unit = "raw rewards" if scales is None else f"objective scales {args.scales}"
    lines = [f"# Search coverage: {args.experiment}", "",
             f"w-share: the share of {args.samples:,} uniform preferences under which the most "
             f"evaluated design maximises w . (r / s) over the run's front ({unit}). "
             f"Settled: episodes after the first {SETTLED:.0%}."
             + (f" Unfinished runs left out: {', '.join(r.name for r in left_out)}."
                if left_out else ""), "",
             "| run | evals | distinct | new per tenth | most evaluated: share | its rewards "
             "| chosen when settled | w-share | best per objective | HV after (evaluations) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        settled = "" if r["top_settled"] is None else f"{r['top_settled']:.2f}"
        lines.append(
            f"| {r['run']} | {r['evaluations']} | {r['distinct']} | "
            f"{' '.join(map(str, r['new_per_tenth']))} | {r['top_share']:.3f} | "
            f"{', '.join(f'{v:.3f}' for v in r['top_vector'])} | {settled} | "
            f"{r['w_share']:.3f} | {', '.join(f'{v:.3f}' for v in r['best'])} | "
            f"{' '.join(f'{h:.2f} ({n})' for n, h in r['hv'])} |")
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
