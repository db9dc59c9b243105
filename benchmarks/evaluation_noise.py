"""How noisy a planner reward is: designs of an experiment's front re-evaluated with several seeds.

A search scores each design once, with one planner seed; if another seed would score it
very differently, the fronts (and the algorithms' ranking on them) partly measure luck.
For an experiment written by ``moghs compare`` this takes the union front of its runs
(the designs no run's design dominates), picks up to ``--designs`` of them spread evenly
along it (sorted by the first planner task's recorded reward, both ends included); when
the union front holds fewer, the rest come from the next non-dominated layers of the
runs' front designs (``moocore.pareto_rank`` over them all), spread the same way, so that
a strong run that shrinks the union front does not shrink the sample. It then
evaluates each on the experiment's planner tasks with seeds 0 .. ``--seeds`` - 1, with
the experiment's planner preset and overrides as this moghs defines them, one thread per
evaluation. It writes to ``--out`` (default EXP/noise):

- ``evaluations.csv``: one row per (design, task, seed);
- ``table.md``: per design and task the reward the search recorded, then the mean, standard
  deviation (n - 1) and range over the seeds; and per task the median of the standard
  deviations and ranges next to the span of the front itself (max - min of the recorded
  rewards of the chosen designs), which is what the noise has to be small against.

The recorded rewards come from the run's world version and planner; the table says when
either differs from what this moghs evaluates with, as then recorded and re-evaluated
rewards are not comparable (the spread over seeds still is).

    python benchmarks/evaluation_noise.py EXP [--designs 10] [--seeds 5] [--workers 2]
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import statistics
import sys
from multiprocessing import Pool
from pathlib import Path

import moocore
import numpy as np

try:
    import moghs  # noqa: F401
except ImportError:  # running from a checkout without PYTHONPATH=src
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from moghs.control import planner_preset  # noqa: E402
from moghs.control.config import stored_fields  # noqa: E402
from moghs.experiments.runs import planner_fields, recorded_planner  # noqa: E402
from moghs.experiments.store import RunStore, current_world_version  # noqa: E402
from moghs.search import SearchSettings  # noqa: E402
from moghs.tasks import TASKS  # noqa: E402

FIELDS = ["design", "rules", "task", "recorded", "seed", "reward", "valid", "reason", "seconds",
          "world_version", "planner"]


@dataclasses.dataclass(frozen=True)
class FrontDesign:
    key: str
    rules: tuple[int, ...]
    rewards: dict[str, float]  # as the search recorded them, by task


def front_layers(exp: Path, tasks: list[str]
                 ) -> tuple[list[list[FrontDesign]], set[int], list[dict]]:
    """The runs' front designs in non-dominated layers (layer 0: the union front); the runs'
    world versions; their planner records (None where a run has none)."""
    seen: dict[str, FrontDesign] = {}
    versions, planners = set(), []
    runs = sorted(p.parent for p in (exp / "runs").glob("*/run.sqlite"))
    if not runs:
        sys.exit(f"{exp}: no runs under runs/ (is it an experiment written by moghs compare?)")
    for run in runs:
        store = RunStore.open(run, readonly=True)
        try:
            versions.add(store.world_version)
            planners.append(recorded_planner(store))
            for key, rules, vector in store.pareto_members():
                seen.setdefault(key, FrontDesign(key, tuple(rules), dict(zip(tasks, vector))))
        finally:
            store.close()
    designs = list(seen.values())
    if not designs:
        sys.exit(f"{exp}: its runs have no Pareto front yet (no episode recorded)")
    points = np.array([[d.rewards[t] for t in tasks] for d in designs], dtype=float)
    rank = moocore.pareto_rank(points, maximise=True)
    layers = [[d for d, r in zip(designs, rank) if r == k] for k in range(int(rank.max()) + 1)]
    return [layer for layer in layers if layer], versions, planners


def choose(layers: list[list[FrontDesign]], task: str, n: int) -> list[tuple[int, FrontDesign]]:
    """Up to n designs with their layer: spread along the union front, then, while fewer
    than n, spread along each next layer in turn."""
    out: list[tuple[int, FrontDesign]] = []
    for k, layer in enumerate(layers):
        if len(out) >= n:
            break
        out += [(k, d) for d in spread_along(layer, task, n - len(out))]
    return out


def spread_along(front: list[FrontDesign], task: str, n: int) -> list[FrontDesign]:
    """n designs evenly spaced in the order of ``task``'s reward (best first), ends included."""
    ranked = sorted(front, key=lambda d: (-d.rewards[task], d.key))
    if len(ranked) <= n:
        return ranked
    picks = np.unique(np.round(np.linspace(0, len(ranked) - 1, n)).astype(int))
    return [ranked[i] for i in picks]


def planner_stamp(planner, task: str) -> str:
    """The planner a task's evaluations were made with, as JSON: rows of another planner
    are kept but not reused."""
    return json.dumps(stored_fields(planner.for_task(task)), sort_keys=True)


def _evaluate(job):
    key, rules, task, seed, grammar, planner = job
    import torch
    torch.set_num_threads(1)
    from moghs.grammar import load_grammar
    from moghs.tasks import evaluate_design
    (res,) = evaluate_design(list(rules), [task], load_grammar(grammar), seed=seed,
                             planner=planner, threads=1, parallel=False)
    reward = float("nan") if res.reward is None else float(res.reward)
    return key, task, seed, reward, bool(res.valid), res.reason or "", float(res.seconds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("experiment", type=Path)
    ap.add_argument("--designs", type=int, default=10)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    if args.designs < 1 or args.seeds < 2 or args.workers < 1:
        sys.exit("--designs and --workers must be at least 1 and --seeds at least 2")
    exp = args.experiment
    try:
        spec = json.loads((exp / "compare.json").read_text())
    except (OSError, ValueError) as e:
        sys.exit(f"{exp / 'compare.json'}: {e}")
    tasks = list(spec["tasks"])
    planned = [t for t in tasks if getattr(TASKS.get(t), "kind", None) == "mpc"]
    if not planned:
        sys.exit(f"{exp}: none of its tasks ({', '.join(tasks)}) plans; nothing is noisy")
    planner = planner_preset(spec["preset"], spec.get("planner_overrides"))
    settings = SearchSettings(algo="random", tasks=tasks, preset=spec["preset"],
                              planner_overrides=spec.get("planner_overrides") or {})
    now_planner = planner_fields(settings)

    layers, versions, planners = front_layers(exp, tasks)
    front = layers[0]
    picked = choose(layers, planned[0], args.designs)
    chosen = [d for _, d in picked]
    layer_of = {d.key: k for k, d in picked}
    from_front = sum(1 for k, _ in picked if k == 0)
    out = args.out or exp / "noise"
    out.mkdir(parents=True, exist_ok=True)
    # Earlier rows are kept, whatever they were measured with (a design that has left the
    # front, another planner or world): a rerun reuses those of this planner and world
    # and adds the rest, so it neither repeats work nor drops measurements.
    path = out / "evaluations.csv"
    rows = list(csv.DictReader(path.open(newline=""))) if path.exists() else []
    version = str(current_world_version())
    stamp = {t: planner_stamp(planner, t) for t in planned}
    done = {(r["design"], r["task"], int(r["seed"])): r for r in rows
            if r.get("world_version") == version and r.get("planner") == stamp.get(r["task"])}
    jobs = [(d.key, d.rules, t, s, spec.get("grammar", "terrestrial"), planner)
            for d in chosen for t in planned for s in range(args.seeds)
            if (d.key, t, s) not in done]
    print(f"{exp}: union front of {len(front)} designs; re-evaluating {len(chosen)} "
          f"({from_front} of it, {len(chosen) - from_front} of the next layers) on "
          f"{', '.join(planned)} with seeds 0-{args.seeds - 1} ({len(jobs)} evaluations to run, "
          f"{len(chosen) * len(planned) * args.seeds - len(jobs)} reused; preset "
          f"{spec['preset']})", flush=True)
    with Pool(args.workers) as pool:
        fresh = pool.map(_evaluate, jobs, chunksize=1)
    by_key = {d.key: d for d in chosen}
    for key, task, seed, reward, valid, reason, seconds in fresh:
        d = by_key[key]
        row = dict(design=key, rules=" ".join(map(str, d.rules)), task=task,
                   recorded=repr(d.rewards[task]), seed=str(seed),
                   reward="" if reward != reward else repr(reward), valid=str(valid),
                   reason=reason, seconds=str(round(seconds, 3)), world_version=version,
                   planner=stamp[task])
        rows.append(row)
        done[(key, task, seed)] = row
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, FIELDS, restval="")
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)
    results = [(k, t, s, float(r["reward"]) if r["reward"] else float("nan"), r["valid"] == "True",
                r["reason"], float(r["seconds"]))
               for (k, t, s), r in done.items() if k in by_key and s < args.seeds]

    notes = []
    if versions != {current_world_version()}:
        notes.append(f"the runs were made in world version(s) {sorted(versions)}, this moghs "
                     f"simulates {current_world_version()}")
    if any(p != now_planner for p in planners):
        notes.append(f"preset '{spec['preset']}' may have meant another planner when the runs "
                     "were made (some runs record none, or another)")
    sample = f"{len(chosen)} of the {len(front)} designs of the union front"
    if from_front < len(chosen):
        sample = (f"{len(chosen)} designs: the {from_front} of the union front and "
                  f"{len(chosen) - from_front} of the next non-dominated layers of the runs' "
                  "front designs (`layer` 1, 2, ...)")
    lines = [f"# Evaluation noise: {exp.name}", "",
             f"{sample}, spread along "
             f"`{planned[0]}`, each re-evaluated with seeds 0-{args.seeds - 1} (preset "
             f"`{spec['preset']}`, overrides {spec.get('planner_overrides') or {}}; world "
             f"version {current_world_version()}). `recorded`: the reward the search saw; "
             "std with n - 1.", ""]
    if notes:
        lines += ["**Recorded and re-evaluated rewards are not comparable here:** "
                  + "; ".join(notes) + ". The spread over seeds is.", ""]
    lines += ["| design | layer | task | recorded | mean | std | min | max | range | invalid |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    summary = {}
    for task in planned:
        stds, ranges = [], []
        for d in chosen:
            rs = [r for k, t, _, r, v, _, _ in results if k == d.key and t == task and v]
            bad = sum(1 for k, t, _, _, v, _, _ in results if k == d.key and t == task and not v)
            if len(rs) >= 2:
                sd, rg = statistics.stdev(rs), max(rs) - min(rs)
                stds.append(sd)
                ranges.append(rg)
                cells = [f"{statistics.fmean(rs):.3f}", f"{sd:.3f}", f"{min(rs):.3f}",
                         f"{max(rs):.3f}", f"{rg:.3f}"]
            else:
                cells = [""] * 5
            lines.append(f"| {d.key} | {layer_of[d.key]} | {task} | {d.rewards[task]:.3f} | "
                         + " | ".join(cells)
                         + f" | {bad} |")
        span = max(d.rewards[task] for d in chosen) - min(d.rewards[task] for d in chosen)
        summary[task] = (statistics.median(stds) if stds else float("nan"),
                         statistics.median(ranges) if ranges else float("nan"), span)
    lines += ["", "| task | median std over seeds | median range over seeds | span of the chosen "
              "designs' recorded rewards |", "|---|---|---|---|"]
    for task, (sd, rg, span) in summary.items():
        lines.append(f"| {task} | {sd:.3f} | {rg:.3f} | {span:.3f} |")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[-(len(summary) + 2):]))
    print(f"wrote {out / 'table.md'} and {out / 'evaluations.csv'}")


if __name__ == "__main__":
    main()
