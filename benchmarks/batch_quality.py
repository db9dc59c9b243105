"""What batching costs the search: hypervolume against evaluations for several ``--batch`` B.

Each B is one ``moghs compare`` experiment of the same combination, algorithm and seeds at
the same number of evaluations (episodes x B), for example (design-height, MOGHS, seeds
0-2, 1000 evaluations)::

    moghs compare --combo design-height --algos moghs --episodes 1000 --seeds 3 \\
        --set torch_threads=1 --out results/batch-quality/b1
    moghs compare --combo design-height --algos moghs --episodes 125 --batch 8 --seeds 3 \\
        --set torch_threads=1 --out results/batch-quality/b8
    moghs compare --combo design-height --algos moghs --episodes 32 --batch 32 --seeds 3 \\
        --set torch_threads=1 --out results/batch-quality/b32

This script reads those experiments' runs (finished or not: a run still going counts up
to the evaluations it has) and writes, into ``--out`` (default ``results/batch-quality``):

* ``hypervolume.png|svg``: the hypervolume (reference point: the origin, the same for
  every B, so the curves are comparable) of each run's front after each evaluation,
  the mean over seeds with a min-max band, one line per B;
* ``table.md`` and ``table.csv``: per B the mean hypervolume at a few evaluation counts
  (only where every seed of that B has got that far) and its ratio to B = 1's at the same
  count. Target (issue 13): B = 8 within 2 % of B = 1's mean at equal evaluations.

    python benchmarks/batch_quality.py [--out results/batch-quality] [--at 250,500,1000]
                                       [B=DIR ...]

Without ``B=DIR`` arguments, every ``--out``/b* directory is read (its B from its name).
Each experiment is labelled with the rate its runs' Adam learns at (``batch_lr``: lr x B
for a batched run made under the linear rule, lr for one made before it), so one B may
be given twice, at two rates (``8=results/batch-quality/b8 8=results/batch-quality-lr/b8``),
or with and without MOGHS's ``design_ahead`` or ``overlap_learning`` (also in the label).
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from pathlib import Path

import numpy as np

try:
    import moghs  # noqa: F401
except ImportError:  # running from a checkout without PYTHONPATH=src
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from moghs.experiments.compare import Experiment, compute_metrics  # noqa: E402
from moghs.experiments.plots import HV_LABEL, plot_hypervolume  # noqa: E402

TARGET = 0.02  # B = 8 within 2 % of B = 1


def curves_of(directory: Path) -> tuple[dict[int, np.ndarray], str]:
    """Seed -> HV after each evaluation, of the experiment's only algorithm."""
    exp = Experiment.open(directory)
    res = compute_metrics(exp)
    if len(res.hv_curves) != 1:
        raise SystemExit(f"{directory}: expected one algorithm, found {sorted(res.hv_curves)}")
    (algo, per_seed), = res.hv_curves.items()
    return per_seed, f"{res.combo}, {algo}, planner preset `{res.preset}`, world version " \
                     f"{'/'.join(map(str, res.world_versions)) or '-'}"


def run_config(directory: Path):
    """The algorithm config of the experiment's first run, as that run continues (its made
    defaults pinned: experiments/runs.with_made_defaults)."""
    from moghs.experiments.runs import with_made_defaults
    from moghs.experiments.store import RunStore
    from moghs.search import SearchSettings
    exp = Experiment.open(directory)
    algo, seed = exp.spec.planned()[0]
    store = RunStore.open(exp.run_dir(algo, seed), readonly=True)
    try:
        config = with_made_defaults(store, SearchSettings.from_json(store.settings)).algorithm_config()
    finally:
        store.close()
    return config


def label_of(b: int, config) -> str:
    """B, the rate Adam learns at, and the schedule options that change the search."""
    extra = [name for name, on in (("designed ahead", getattr(config, "design_ahead", False)),
                                   ("learning overlapped",
                                    getattr(config, "overlap_learning", False))) if on]
    return ", ".join([f"B = {b}", f"Adam {config.adam_lr:g}", *extra])


def mean_at(per_seed: dict[int, np.ndarray], n: int) -> tuple[float, float] | None:
    """Mean and min..max half-range of the HV after n evaluations, if every seed got there."""
    if not per_seed or any(len(c) < n for c in per_seed.values()):
        return None
    vals = np.array([c[n - 1] for c in per_seed.values()])
    return float(vals.mean()), float(vals.max() - vals.min())


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("results/batch-quality"))
    p.add_argument("--at", default="100,250,500,750,1000",
                   help="evaluation counts of the table (default 100,250,500,750,1000)")
    p.add_argument("experiments", nargs="*", metavar="B=DIR")
    args = p.parse_args(argv)
    at = [int(x) for x in args.at.split(",") if x]
    entries: list[tuple[int, Path]] = []
    for item in args.experiments:
        b, _, d = item.partition("=")
        if not b.isdigit() or not d:
            p.error(f"expected B=DIR, got {item!r}")
        entries.append((int(b), Path(d)))
    if not entries:
        for d in sorted(args.out.glob("b*")):
            m = re.fullmatch(r"b(\d+)", d.name)
            if m and (d / "compare.json").exists():
                entries.append((int(m.group(1)), d))
    if not entries:
        p.error(f"no experiments given and none found as {args.out}/b<B>")
    entries.sort(key=lambda e: e[0])  # stable: one B's experiments in the order given
    curves, rates, what = [], [], set()
    for b, d in entries:
        per_seed, w = curves_of(d)
        curves.append((b, per_seed))
        rates.append(run_config(d))
        what.add(w)
    args.out.mkdir(parents=True, exist_ok=True)
    labels = [label_of(b, config) for (b, _), config in zip(curves, rates)]
    if len(set(labels)) != len(labels):
        p.error("two experiments of the same B learn at the same rate and schedule: "
                + ", ".join(labels))
    paths = plot_hypervolume({label: list(c.values()) for label, (_, c) in zip(labels, curves)},
                             args.out / "hypervolume",
                             "Hypervolume by designs per episode B",
                             HV_LABEL)
    rows = []
    base = next((c for b, c in curves if b == 1), None)
    for (b, per_seed), config, label in zip(curves, rates, labels):
        done = {s: len(c) for s, c in per_seed.items()}
        for n in at:
            got = mean_at(per_seed, n)
            ref = mean_at(base, n) if base is not None else None
            rows.append(dict(experiment=label, B=b, adam_lr=config.adam_lr, evaluations=n,
                             seeds=len(per_seed),
                             mean_hv=None if got is None else round(got[0], 4),
                             range_hv=None if got is None else round(got[1], 4),
                             vs_b1=None if got is None or ref is None else round(got[0] / ref[0], 4),
                             evaluations_done=" ".join(f"s{s}:{k}" for s, k in done.items())))
    with open(args.out / "table.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = [f"# What batching costs the search ({'; '.join(sorted(what))})", "",
             "Mean hypervolume (reference point: origin) over seeds after N evaluations; "
             "range = max - min over seeds; `vs B = 1` = the ratio of the means at the same N. "
             "Empty where a seed has not got that far yet. Target: B = 8 within "
             f"{TARGET:.0%} of B = 1.", "",
             "| experiment | evaluations | seeds | mean HV | range | vs B = 1 | evaluations per seed |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        cell = lambda v: "" if v is None else f"{v:g}"  # noqa: E731
        lines.append(f"| {r['experiment']} | {r['evaluations']} | {r['seeds']} | "
                     f"{cell(r['mean_hv'])} | "
                     f"{cell(r['range_hv'])} | {cell(r['vs_b1'])} | {r['evaluations_done']} |")
    (args.out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print("wrote", ", ".join(str(x) for x in [*paths, args.out / "table.md", args.out / "table.csv"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
