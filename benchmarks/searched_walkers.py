"""Do the cheap planners make the walkers a search finds walk?

The planner presets were chosen on the four README designs (benchmarks/planner_frontier.py).
The walkers a search finds are other robots, smaller ones, found because the search's planner
made them walk. A preset that makes the README designs walk but not these cannot show a
search's result, which is what the demo has to do. This takes the distinct designs of a run
whose best recorded reward on ``--task`` is at least ``--min`` (default 5.0), picks
``--designs`` of them spread evenly along that reward (both ends included), and plans each with
every configuration given by ``--config`` (a preset name, or ``preset:field=value,...``; the
default is ``fast`` and ``quick``) with seeds ``--seeds``, one thread per evaluation in
``--workers`` processes. It writes to ``--out`` (default results/searched-walkers):

- ``evaluations.csv``: one row per (configuration, design, seed), appended as each finishes;
  a rerun skips what is there, and refuses a configuration whose fields changed;
- ``table.md``: per configuration the mean reward over the designs and seeds, how many designs
  reach ``--min`` (their mean over the seeds), the mean physics steps and seconds per
  evaluation; then every design's mean per configuration next to its recorded reward.

The recorded rewards are the run's own (its planner, its world version); the table says when
the world version differs from this moghs's.

    python benchmarks/searched_walkers.py [RUN] [--task flat] [--min 5.0] [--designs 12]
        [--seeds 0] [--config quick --config fast --config quick:warm_start_std=0.5]
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
import time
from multiprocessing import get_context
from pathlib import Path

import numpy as np

try:
    import moghs  # noqa: F401
except ImportError:  # running from a checkout without PYTHONPATH=src
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from moghs.config import ConfigError, parse_overrides  # noqa: E402
from moghs.control import planner_preset  # noqa: E402
from moghs.control.config import stored_fields, with_new_defaults  # noqa: E402
from moghs.machine import cpu_model  # noqa: E402
from moghs.experiments.store import RunStore, current_world_version  # noqa: E402

DEFAULT_RUN = "results/flat-design-fast1000-scales/runs/moghs-s0"
FIELDS = ["config", "planner", "design", "rules", "recorded", "seed", "reward", "valid",
          "physics_steps", "seconds", "world_version"]


def parse_config(text: str) -> tuple[str, dict]:
    """``quick`` or ``quick:warm_start_std=0.5,samples=10`` -> (preset, overrides)."""
    preset, _, rest = text.partition(":")
    try:
        overrides = parse_overrides([item for item in rest.split(",") if item])
        planner_preset(preset, overrides)  # a bad name or value fails here, before any work
    except ConfigError as exc:
        raise ConfigError(f"--config {text}: {exc}") from None
    return preset, overrides


def planner_json(preset: str, overrides: dict, task: str) -> str:
    """The planner's resolved fields for ``task``, so a rerun notices a preset that changed
    since (a setting of another task's own, such as ``fast``'s spin noise, is not one)."""
    config = planner_preset(preset, overrides).for_task(task)
    return json.dumps(stored_fields(config), sort_keys=True)


def same_planner(recorded: str, now: str) -> bool:
    """Whether a row's planner is ``now``'s; a field added to PlannerConfig since the row
    was written, at its default, is what that moghs planned with."""
    return with_new_defaults(json.loads(recorded)) == with_new_defaults(json.loads(now))


def walkers(run: Path, task: str, least: float, n: int) -> tuple[list[tuple], int]:
    """Up to n (key, rules, best recorded reward) spread along the reward; the run's world."""
    store = RunStore.open(run, readonly=True)
    try:
        tasks = list(store.settings["tasks"])
        if task not in tasks:
            sys.exit(f"{run}: the run's tasks are {','.join(tasks)}; --task {task} is not one")
        i = tasks.index(task)
        best: dict[str, tuple] = {}
        for e in store.evaluations():
            r = e.outcome.rewards[i]
            if r is not None and (e.key not in best or r > best[e.key][1]):
                best[e.key] = (tuple(e.rules), float(r))
        version = store.world_version
    finally:
        store.close()
    ranked = sorted(((k, rules, r) for k, (rules, r) in best.items() if r >= least),
                    key=lambda d: (-d[2], d[0]))
    if not ranked:
        sys.exit(f"{run}: no design recorded {task} >= {least}")
    if len(ranked) > n:
        ranked = [ranked[j] for j in np.unique(np.round(np.linspace(0, len(ranked) - 1, n)).astype(int))]
    return ranked, version


def _evaluate(job):
    label, preset, overrides, planner, key, rules, recorded, task, seed = job
    import torch
    torch.set_num_threads(1)
    from moghs.grammar import load_grammar
    from moghs.tasks import evaluate_design
    start = time.perf_counter()
    (res,) = evaluate_design(list(rules), [task], load_grammar(), seed=seed,
                             planner=planner_preset(preset, overrides), threads=1, parallel=False)
    return dict(config=label, planner=planner, design=key,
                rules=" ".join(map(str, rules)), recorded=repr(recorded), seed=seed,
                reward="" if res.reward is None else repr(float(res.reward)), valid=res.valid,
                physics_steps=res.physics_steps, seconds=round(time.perf_counter() - start, 3),
                world_version=current_world_version())


def table(rows: list[dict], configs: list[str], designs: list[tuple], least: float,
          run: Path, run_version: int, task: str) -> str:
    by = {}
    for r in rows:
        by.setdefault((r["config"], r["design"]), []).append(
            float(r["reward"]) if r["reward"] else -2.0)
    lines = [f"# Searched walkers: {task} of {run}'s designs recorded >= {least}", "",
             f"{len(designs)} designs, spread along their recorded reward; CPU {cpu_model()}; one "
             "planner thread per evaluation, two at once (seconds depend on what else ran); an "
             "invalid evaluation counts -2.", ""]
    if run_version != current_world_version():
        lines += [f"The run was made in world version {run_version}, this moghs evaluates in "
                  f"{current_world_version()}: recorded and planned rewards are not comparable.", ""]
    lines += [f"| configuration | mean {task} | designs >= {least} | physics steps / evaluation "
              "| seconds / evaluation |", "|---|---|---|---|---|"]
    for c in configs:
        mine = [r for r in rows if r["config"] == c]
        means = [statistics.fmean(by[(c, k)]) for k, *_ in designs if (c, k) in by]
        if not mine:
            continue
        lines.append(f"| {c} | {statistics.fmean(means):.3f} | {sum(m >= least for m in means)} / "
                     f"{len(means)} | {statistics.fmean(int(r['physics_steps']) for r in mine):,.0f} | "
                     f"{statistics.fmean(float(r['seconds']) for r in mine):.2f} |")
    lines += ["", "| design | rules | recorded | " + " | ".join(configs) + " |",
              "|---|---|---|" + "---|" * len(configs)]
    for k, rules, rec in designs:
        cells = [f"{statistics.fmean(by[(c, k)]):.3f}" if (c, k) in by else "" for c in configs]
        lines.append(f"| {k[:12]} | {len(rules)} | {rec:.3f} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", nargs="?", default=DEFAULT_RUN, help=f"a run directory (default {DEFAULT_RUN})")
    ap.add_argument("--task", default="flat")
    ap.add_argument("--min", type=float, default=5.0, dest="least",
                    help="the recorded reward a design needs to count as a walker (default 5.0)")
    ap.add_argument("--designs", type=int, default=12)
    ap.add_argument("--seeds", default="0", help="comma-separated planner seeds (default 0)")
    ap.add_argument("--config", action="append", help="preset or preset:field=value,... "
                    "(repeatable; default: fast and quick)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="results/searched-walkers")
    args = ap.parse_args()
    if args.designs < 1 or args.workers < 1:
        sys.exit("--designs and --workers must be at least 1")
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
        configs = {c: parse_config(c) for c in (args.config or ["fast", "quick"])}
    except (ValueError, ConfigError) as exc:
        sys.exit(f"searched_walkers: {exc}")
    run = Path(args.run)
    designs, run_version = walkers(run, args.task, args.least, args.designs)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "evaluations.csv"
    rows = list(csv.DictReader(path.open())) if path.exists() else []
    planners = {c: planner_json(p, o, args.task) for c, (p, o) in configs.items()}
    for r in rows:
        c = r["config"]
        if c in planners and not same_planner(r["planner"], planners[c]):
            sys.exit(f"{path}: configuration {c} was planned with {r['planner']}; "
                     "use another --out or name")
    done = {(r["config"], r["design"], int(r["seed"])) for r in rows}
    jobs = [(c, p, o, planners[c], k, rules, rec, args.task, s) for c, (p, o) in configs.items()
            for k, rules, rec in designs for s in seeds if (c, k, s) not in done]
    new = not path.exists()
    with path.open("a", newline="") as f, get_context("spawn").Pool(args.workers) as pool:
        w = csv.DictWriter(f, FIELDS)
        if new:
            w.writeheader()
        for i, row in enumerate(pool.imap(_evaluate, jobs), 1):
            w.writerow(row)
            f.flush()
            rows.append(row)
            print(f"[{i}/{len(jobs)}] {row['config']} {row['design'][:12]} seed {row['seed']}: "
                  f"{row['reward'] or 'invalid'} ({row['seconds']} s)", flush=True)
    text = table(rows, list(configs), designs, args.least, run, run_version, args.task)
    (out / "table.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
