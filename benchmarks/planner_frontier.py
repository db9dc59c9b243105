"""Planner frontier: mean reward against physics steps per evaluation.

Every configuration of a documented grid (``GRID`` below) plans the same
workload, and each is one point of the frontier:

* the four README designs (RoboGrammar's Ridged, Flat, Gap and FrozenLake
  designs) x seeds 0, 1, 2 on ``flat``, ``frozen``, ``wall`` (its own horizon,
  32), ``jump`` and ``spin``: 60 evaluations per configuration.

A configuration's reward is the mean over its 60 evaluations, an invalid one
(blow-up, above the task's bound) counting as the search's invalid score (-2);
its cost is the mean number of physics steps per evaluation, which the planner
counts exactly (no timing noise), and the mean seconds per evaluation, which
depend on the machine and on what else runs. The non-dominated configurations
(no other has at least the reward at no more steps, and one of them strictly
better) are marked in the table and the figure. Against ``paper`` each configuration
also gets its paired difference on the same cases with a standard error stratified by
task (``spin``'s rewards spread over units, so differences of the mean below about 0.2
are the seeds' luck), and its task gap, the RMS over the tasks of each task's paired
difference: how far it is from scoring what ``paper`` scores. A gap that comes from
scoring more than ``paper`` (the ``spin`` of noise 1.5) is a better planner there, not an
unfaithful one; a shortfall on a task is what a search preset should avoid.

Writes to ``--out`` (default ``results/planner-frontier``):

* ``evaluations.csv``: one row per evaluation, appended as each finishes; a
  rerun skips what is already there, so the benchmark resumes where it stopped;
* ``configs.json``: each configuration's planner fields (a rerun refuses to mix
  evaluations of a changed configuration, or of another world version);
* ``table.csv``, ``table.md``, ``frontier.png`` and ``frontier.svg``, rewritten
  after every configuration.

Evaluations run in ``--workers`` processes (default 2) with one planner thread
each, since the small batches of cheap configurations do not scale over
threads. Configurations run in grid order, so the reference (``paper``) comes
first and ``--configs`` picks a subset.

    python benchmarks/planner_frontier.py [--out DIR] [--workers 2] [--configs a,b]
                                          [--tasks t,u] [--seeds 0,1,2] [--list]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse  # noqa: E402
import collections  # noqa: E402
import concurrent.futures as cf  # noqa: E402
import csv  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import multiprocessing  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

try:
    import moghs  # noqa: F401
except ImportError:  # running from a checkout without PYTHONPATH=src
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import numpy as np  # noqa: E402

from moghs.control import PlannerConfig, planner_preset  # noqa: E402
from moghs.control.config import stored_fields, with_new_defaults  # noqa: E402
from moghs.machine import describe as describe_machine  # noqa: E402
from moghs.grammar.examples import README_DESIGNS  # noqa: E402
from moghs.sim.world import WORLD_VERSION  # noqa: E402

DESIGNS = README_DESIGNS
TASKS = ("flat", "frozen", "wall", "jump", "spin")
SEEDS = (0, 1, 2)
INVALID_REWARD = -2.0  # SearchConfig.invalid_reward: what the search scores an invalid design

# The grid. Each entry is a name and the fields that differ from the `paper` preset.
# Axes: sampler (MPPI, predictive sampling, CEM), samples per update (first update and
# later ones), replan interval (control steps between updates), control
# parameterisation (a knot per control step, or splines with few knots), horizon
# (as a fraction of each task's own: 0.5 gives 8 control steps, 16 on the wall), and the
# planning model's timestep (``pt2``/``pt4``: rollouts at 2 or 4 times the world's step,
# so at the same physics steps an update has 2 or 4 times the samples).
GRID: list[tuple[str, dict]] = [
    ("paper", {}),
    ("mppi-s16-r2", dict(first_samples=32, samples=16, replan=2)),
    ("mppi-s8-r1", dict(first_samples=32, samples=8)),  # the fast preset before plan_timestep
    ("mppi-s4-r1", dict(first_samples=16, samples=4)),  # the quick preset before plan_timestep
    ("mppi-s32-r4", dict(first_samples=32, samples=32, replan=4)),
    ("ps-s16-r2", dict(sampler="ps", first_samples=32, samples=16, replan=2)),
    ("cem-s16-e4-r2", dict(sampler="cem", elites=4, first_samples=32, samples=16, replan=2)),
    ("ps-k4-cubic-s16-r2", dict(sampler="ps", knots=4, interpolation="cubic", first_samples=32,
                                samples=16, replan=2)),
    ("mppi-s16-r4", dict(first_samples=32, samples=16, replan=4)),
    ("mppi-s16-h0.5-r2", dict(first_samples=32, samples=16, horizon_scale=0.5, replan=2)),
    ("mppi-s8-h0.5-r4", dict(first_samples=16, samples=8, horizon_scale=0.5, replan=4)),
    ("mppi-s16-h0.5-r1", dict(first_samples=32, samples=16, horizon_scale=0.5)),
    ("mppi-s8-h0.5-r1", dict(first_samples=16, samples=8, horizon_scale=0.5)),
    ("mppi-s16-pt2-r1", dict(first_samples=32, samples=16, plan_timestep=2)),  # fast until s9
    ("mppi-s32-pt4-r1", dict(first_samples=32, samples=32, plan_timestep=4)),
    ("mppi-s8-pt2-r1", dict(first_samples=16, samples=8, plan_timestep=2)),
    ("mppi-s4-pt2-r1", dict(first_samples=16, samples=4, plan_timestep=2)),  # quick until s9
    ("mppi-s16-pt4-h2-r1", dict(first_samples=32, samples=16, plan_timestep=4, horizon_scale=2.0)),
    ("ps-s32-pt4-r1", dict(sampler="ps", first_samples=32, samples=32, plan_timestep=4)),
    ("mppi-s64-pt4-r2", dict(first_samples=32, samples=64, plan_timestep=4, replan=2)),
    ("mppi-s8-pt4-h0.75-r1", dict(first_samples=16, samples=8, plan_timestep=4,
                                  horizon_scale=0.75)),  # quick until session 15
    ("mppi-s10-pt4-h0.75-r1", dict(first_samples=16, samples=10, plan_timestep=4,
                                   horizon_scale=0.75)),
    # the sampling noise of the warm-started plan (the original's warm_start_std is 0.25)
    ("mppi-s16-pt2-ws0.5-r1", dict(first_samples=32, samples=16, plan_timestep=2,
                                   warm_start_std=0.5)),  # fast
    ("mppi-s16-pt2-ws1-r1", dict(first_samples=32, samples=16, plan_timestep=2,
                                 warm_start_std=1.0)),  # fast in session 9 and 10
    ("mppi-s16-pt2-ws0.75-r1", dict(first_samples=32, samples=16, plan_timestep=2,
                                    warm_start_std=0.75)),
    ("mppi-s32-pt4-ws1-r1", dict(first_samples=32, samples=32, plan_timestep=4,
                                 warm_start_std=1.0)),
    ("mppi-s16-pt2-ws1.5-r1", dict(first_samples=32, samples=16, plan_timestep=2,
                                   warm_start_std=1.5)),
    ("mppi-s16-pt2-ws1-hs0.1-r1", dict(first_samples=32, samples=16, plan_timestep=2,
                                       warm_start_std=1.0, history_std=0.1)),
    # fast's first update with the steps left under 280,000 at horizon 16, and noise between
    ("mppi-s16-pt2-ws1-fs96-r1", dict(first_samples=96, samples=16, plan_timestep=2,
                                      warm_start_std=1.0)),
    ("mppi-s16-pt2-ws1.25-r1", dict(first_samples=32, samples=16, plan_timestep=2,
                                    warm_start_std=1.25)),
    # a range of noise in every update (warm_start_spread 2: stds 0.5 to 2.0), since flat
    # did best at 0.5 and spin at 1.5
    ("mppi-s16-pt2-ws1-sp2-r1", dict(first_samples=32, samples=16, plan_timestep=2,
                                     warm_start_std=1.0, warm_start_spread=2.0)),
    # predictive sampling keeps the current plan as sample 0: with fast's high noise an update
    # whose samples are all worse than the plan keeps it, where MPPI (kappa 1, nearly an
    # argmax over the noisy samples only) replaces it with the best of them
    ("ps-s16-pt2-ws1-r1", dict(sampler="ps", first_samples=32, samples=16, plan_timestep=2,
                               warm_start_std=1.0)),
    ("ps-s16-pt2-ws1.5-r1", dict(sampler="ps", first_samples=32, samples=16, plan_timestep=2,
                                 warm_start_std=1.5)),
    # around noise 0.5, the noise at which flat and spin score what paper's do (paired
    # differences -0.07 +- 0.11 and -0.10 +- 0.47)
    ("ps-s16-pt2-ws0.5-r1", dict(sampler="ps", first_samples=32, samples=16, plan_timestep=2,
                                 warm_start_std=0.5)),
    ("mppi-s16-pt2-ws0.5-sp2-r1", dict(first_samples=32, samples=16, plan_timestep=2,
                                       warm_start_std=0.5, warm_start_spread=2.0)),
    # quick with fast's noise, and on fast's planning model: quick makes the README Flat
    # design walk but not the walkers a search finds (benchmarks/searched_walkers.py)
    ("mppi-s8-pt4-h0.75-ws0.5-r1", dict(first_samples=16, samples=8, plan_timestep=4,
                                        horizon_scale=0.75, warm_start_std=0.5)),  # quick
    ("mppi-s8-pt2-h0.75-ws0.5-r1", dict(first_samples=16, samples=8, plan_timestep=2,
                                        horizon_scale=0.75, warm_start_std=0.5)),
    # a task's own noise (task_warm_start_std): fast's and quick's noise 0.5 on every task
    # but spin, which plans with 1.5 (spin's best noise in the ws rows above)
    ("mppi-s16-pt2-ws0.5-spin1.5-r1", dict(first_samples=32, samples=16, plan_timestep=2,
                                           warm_start_std=0.5, task_warm_start_std="spin:1.5")),
    ("mppi-s8-pt4-h0.75-ws0.5-spin1.5-r1", dict(first_samples=16, samples=8, plan_timestep=4,
                                                horizon_scale=0.75, warm_start_std=0.5,
                                                task_warm_start_std="spin:1.5")),
    # spin's noise beyond 1.5 (spin only: the other tasks plan as in the rows above)
    ("mppi-s16-pt2-ws0.5-spin2-r1", dict(first_samples=32, samples=16, plan_timestep=2,
                                         warm_start_std=0.5, task_warm_start_std="spin:2")),
    ("mppi-s8-pt4-h0.75-ws0.5-spin2-r1", dict(first_samples=16, samples=8, plan_timestep=4,
                                              horizon_scale=0.75, warm_start_std=0.5,
                                              task_warm_start_std="spin:2")),
]

FIELDS = ["config", "design", "task", "seed", "reward", "valid", "reason", "physics_steps",
          "seconds", "world_version"]


@dataclasses.dataclass(frozen=True)
class Point:
    """One configuration's outcome over the workload (complete or not)."""
    name: str
    evaluations: int
    invalid: int
    mean_reward: float
    steps: float
    seconds: float
    per_task: dict[str, float]
    complete: bool
    compared: float | None = None  # mean reward over the compared tasks (None: not all run)
    compared_steps: float | None = None
    non_dominated: bool = False
    vs_paper: float | None = None  # compared reward minus paper's, paired (same cases)
    vs_paper_se: float | None = None  # its standard error, stratified by task
    task_gap: float | None = None  # RMS over the tasks of each task's paired difference


def planner(overrides: dict) -> PlannerConfig:
    return planner_preset("paper", overrides)


def workload() -> list[tuple[str, str, int]]:
    return [(d, t, s) for d in DESIGNS for t in TASKS for s in SEEDS]


def _evaluate(job):
    """Worker: plan one (design, task, seed) with one configuration."""
    from moghs.grammar import load_grammar
    from moghs.robot import build_normalized_robot, presimulate
    from moghs.tasks import get_task

    name, overrides, design, task, seed = job
    robot = build_normalized_robot(load_grammar().derive(DESIGNS[design]))
    pre = presimulate(robot)
    start = time.perf_counter()
    if pre.self_collision:
        return dict(config=name, design=design, task=task, seed=seed, reward="", valid=False,
                    reason="self-collision", physics_steps=0, seconds=0.0)
    res = get_task(task).evaluate(robot, pre, seed, planner(overrides), threads=1)
    return dict(config=name, design=design, task=task, seed=seed,
                reward="" if res.reward is None else repr(float(res.reward)), valid=res.valid,
                reason=res.reason or "", physics_steps=res.physics_steps,
                seconds=round(time.perf_counter() - start, 3))


def read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def check_configs(out: Path, grid: list[tuple[str, dict]]) -> None:
    """Refuse to mix evaluations of different settings under one name."""
    path = out / "configs.json"
    stored = json.loads(path.read_text()) if path.exists() else {}
    now = {name: stored_fields(planner(o)) for name, o in grid}
    if stored.get("world_version", WORLD_VERSION) != WORLD_VERSION:
        sys.exit(f"{out} holds evaluations of world version {stored['world_version']}, this is "
                 f"version {WORLD_VERSION}; use another --out")
    if stored and stored.get("seeds", [0, 1, 2]) != list(SEEDS):  # before --seeds: 0, 1, 2
        sys.exit(f"{out} holds the workload of seeds {stored.get('seeds', [0, 1, 2])}, not "
                 f"{list(SEEDS)}; use another --out")
    for name, fields in now.items():
        old = stored.get("configs", {}).get(name)
        # a field added to PlannerConfig since then, at its default, is the same planner
        if old is not None and with_new_defaults(old) != fields:
            sys.exit(f"{out}: configuration '{name}' changed since its evaluations were made "
                     f"({old} -> {fields}); rename it or use another --out")
    merged = {**stored.get("configs", {}), **now}
    path.write_text(json.dumps({"world_version": WORLD_VERSION, "seeds": list(SEEDS),
                                "configs": merged}, indent=1, sort_keys=True) + "\n")


def summarise(rows: list[dict], grid: list[tuple[str, dict]],
              tasks: tuple[str, ...]) -> list[Point]:
    """Each configuration's point; ``tasks`` are those compared (:func:`compared_tasks`)."""
    total = len(workload())
    points = []
    for name, _ in grid:
        mine = [r for r in rows if r["config"] == name]
        if not mine:
            continue
        rewards = np.array([float(r["reward"]) if r["valid"] == "True" else INVALID_REWARD
                            for r in mine])
        per_task = {t: float(np.mean([rw for r, rw in zip(mine, rewards) if r["task"] == t]))
                    for t in TASKS if any(r["task"] == t for r in mine)}
        points.append(Point(name, len(mine), sum(r["valid"] != "True" for r in mine),
                            float(rewards.mean()),
                            float(np.mean([int(r["physics_steps"]) for r in mine])),
                            float(np.mean([float(r["seconds"]) for r in mine])), per_task,
                            len(mine) == total))
    per_cell = len(DESIGNS) * len(SEEDS)
    marked = []
    for p in points:
        mine = [r for r in rows if r["config"] == p.name and r["task"] in tasks]
        if tasks and len(mine) == per_cell * len(tasks):
            p = dataclasses.replace(
                p, compared=float(np.mean([float(r["reward"]) if r["valid"] == "True"
                                           else INVALID_REWARD for r in mine])),
                compared_steps=float(np.mean([int(r["physics_steps"]) for r in mine])))
        marked.append(p)
    shown = [p for p in marked if p.compared is not None]
    return [dataclasses.replace(p, non_dominated=p.compared is not None and not any(
        q.compared >= p.compared and q.compared_steps <= p.compared_steps
        and (q.compared > p.compared or q.compared_steps < p.compared_steps) for q in shown),
        **(dict(zip(("vs_paper", "vs_paper_se", "task_gap"),
                    paired_difference(rows, p.name, tasks)))
           if p.compared is not None else {}))
        for p in marked]


def paired_difference(rows: list[dict], name: str, tasks: tuple[str, ...],
                      reference: str = "paper") -> tuple[float | None, ...]:
    """How far ``name``'s compared reward lies above the reference's, how sure that is, and
    how far its rewards lie from the reference's task by task.

    Both planned the same (design, task, seed) cases, so the difference is taken case by
    case; its standard error is stratified by task (each task is an equal part of the mean,
    and the tasks differ in spread by an order of magnitude: `spin`'s rewards range over
    several units where `jump`'s hardly move), sqrt(sum_t var_t / n_t) / T. A difference
    within about two standard errors cannot be told from the seeds' luck.

    The mean can match while the tasks do not: more sampling noise loses on the walking
    tasks what it gains on `spin`. The third value, the root mean square over the tasks
    of each task's mean paired difference, is 0 only for a planner that scores what the
    reference scores on every task: what a search preset needs, whose rewards rank
    designs in place of the reference's.
    """
    def by_case(config):
        return {(r["design"], r["task"], r["seed"]):
                float(r["reward"]) if r["valid"] == "True" else INVALID_REWARD
                for r in rows if r["config"] == config and r["task"] in tasks}
    mine, ref = by_case(name), by_case(reference)
    if not tasks or not ref or set(mine) != set(ref):
        return None, None, None
    per_task = [np.array([mine[c] - ref[c] for c in mine if c[1] == t]) for t in tasks]
    diff = float(np.mean([d.mean() for d in per_task]))
    var = sum(d.var(ddof=1) / len(d) for d in per_task if len(d) > 1)
    gap = float(np.sqrt(np.mean([d.mean() ** 2 for d in per_task])))
    return diff, float(np.sqrt(var)) / len(tasks), gap


def compared_tasks(rows: list[dict]) -> tuple[str, ...]:
    """The tasks the frontier compares on: the whole workload once two configurations have
    it; before that (a partial run), the tasks that the reference, ``paper``, has complete."""
    per_cell = len(DESIGNS) * len(SEEDS)
    count = collections.Counter((r["config"], r["task"]) for r in rows)
    full = {c for c in {r["config"] for r in rows} if all(count[(c, t)] == per_cell for t in TASKS)}
    if len(full) >= 2:
        return TASKS
    return tuple(t for t in TASKS if count[("paper", t)] == per_cell)


def write_tables(out: Path, points: list[Point], grid: list[tuple[str, dict]],
                 tasks: tuple[str, ...]) -> None:
    overrides = dict(grid)
    paper = next((p for p in points if p.name == "paper" and p.compared is not None), None)
    cols = ["config", "evaluations", "invalid", "mean_reward", "compared_reward", "compared_steps",
            "physics_steps", "seconds",
            "steps_vs_paper", "reward_vs_paper", "reward_vs_paper_se", "task_gap",
            *[f"reward_{t}" for t in TASKS], "non_dominated",
            "fields"]
    with (out / "table.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for p in points:
            w.writerow([p.name, p.evaluations, p.invalid, f"{p.mean_reward:.4f}",
                        "" if p.compared is None else f"{p.compared:.4f}",
                        "" if p.compared_steps is None else f"{p.compared_steps:.0f}",
                        f"{p.steps:.0f}",
                        f"{p.seconds:.2f}",
                        f"{p.compared_steps / paper.compared_steps:.4f}"
                        if paper and p.compared is not None else "",
                        f"{p.compared - paper.compared:+.4f}" if paper and p.compared is not None
                        else "",
                        "" if p.vs_paper_se is None else f"{p.vs_paper_se:.4f}",
                        "" if p.task_gap is None else f"{p.task_gap:.4f}",
                        *[f"{p.per_task[t]:.4f}" if t in p.per_task else "" for t in TASKS],
                        p.non_dominated, json.dumps(overrides[p.name], sort_keys=True)])
    lines = [f"# Planner frontier (world version {WORLD_VERSION})", "",
             f"Workload: {len(DESIGNS)} README designs x seeds {list(SEEDS)} x tasks "
             f"{', '.join(TASKS)} = {len(workload())} evaluations per configuration; invalid "
             f"evaluations count as {INVALID_REWARD:g}. Machine: {describe_machine()}; "
             "seconds are per evaluation with "
             "one planner thread, two evaluations running at once. `*`: non-dominated on the "
             f"compared tasks ({', '.join(tasks) or 'none yet'}"
             + ("" if tasks == TASKS else ": the workload is not complete yet, so configurations "
                "are compared on the tasks the reference `paper` has finished") + "). "
             "`vs paper`: the compared reward minus `paper`'s on the same cases, ± its "
             "standard error (stratified by task); within about two standard errors the "
             "difference is the seeds' luck. `task gap`: the root mean square over the tasks "
             "of each task's paired difference (0: `paper`'s rewards on every task).", "",
             "| config | evals | invalid | mean reward (all its evals) | compared reward | "
             "vs paper | task gap | steps/eval | s/eval | steps vs paper | " + " | ".join(TASKS)
             + " | fields |",
             "|---|---|---|---|---|---|---|---|---|---|" + "---|" * len(TASKS) + "---|"]
    for p in points:
        star = (" *" if p.non_dominated else "") + ("" if p.complete else " (partial)")
        lines.append(
            f"| {p.name}{star} | {p.evaluations} | {p.invalid} | {p.mean_reward:.3f} | "
            + ("" if p.compared is None else f"{p.compared:.3f}") + " | "
            + ("" if p.vs_paper is None or p.name == "paper"
               else f"{p.vs_paper:+.3f} ± {p.vs_paper_se:.3f}") + " | "
            + ("" if p.task_gap is None or p.name == "paper" else f"{p.task_gap:.3f}") + " | "
            f"{p.steps:,.0f} | {p.seconds:.2f} | "
            + (f"{p.compared_steps / paper.compared_steps:.3f}"
               if paper and p.compared is not None else "") + " | "
            + " | ".join(f"{p.per_task[t]:.3f}" if t in p.per_task else "" for t in TASKS)
            + f" | `{json.dumps(overrides[p.name], sort_keys=True)}` |")
    (out / "table.md").write_text("\n".join(lines) + "\n")


def plot(out: Path, points: list[Point], tasks: tuple[str, ...]) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 5.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    done = [p for p in points if p.compared is not None]
    for p in done:
        ax.scatter(p.compared_steps, p.compared, marker="o" if p.non_dominated else "x",
                   color="C3" if p.non_dominated else "C7", s=40, zorder=3)
        ax.annotate(p.name, (p.compared_steps, p.compared), fontsize=7, xytext=(4, 3),
                    textcoords="offset points")
    front = sorted((p for p in done if p.non_dominated), key=lambda p: p.compared_steps)
    if front:
        ax.plot([p.compared_steps for p in front], [p.compared for p in front], color="C3", lw=1,
                drawstyle="steps-post", label="non-dominated")
        ax.legend(loc="lower right")
    ax.set_xscale("log")
    ax.set_xlabel("physics steps per evaluation (log scale)")
    n = len(DESIGNS) * len(SEEDS) * len(tasks)
    ax.set_ylabel(f"mean reward, {', '.join(tasks)} ({n} evaluations per point)")
    ax.set_title(f"Planner frontier (world version {WORLD_VERSION})")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "frontier.png", dpi=120)
    fig.savefig(out / "frontier.svg")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="results/planner-frontier")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--configs", help="comma-separated names from the grid (default: all)")
    ap.add_argument("--tasks", help="comma-separated tasks of the workload to run now (default: "
                    "all); the rest can follow in a later call, the table marks configurations "
                    "whose workload is incomplete as partial")
    ap.add_argument("--seeds", default="0,1,2",
                    help="planner seeds of the workload (default 0,1,2; another set is another "
                         "workload: give it its own --out)")
    ap.add_argument("--list", action="store_true", help="print the grid and exit")
    args = ap.parse_args()
    global SEEDS
    try:
        SEEDS = tuple(int(x) for x in args.seeds.split(","))
    except ValueError:
        sys.exit(f"--seeds: expected comma-separated integers, got {args.seeds!r}")
    grid = GRID
    if args.configs:
        wanted = args.configs.split(",")
        unknown = set(wanted) - {n for n, _ in GRID}
        if unknown:
            sys.exit(f"unknown configurations: {', '.join(sorted(unknown))}; see --list")
        grid = [(n, o) for n, o in GRID if n in wanted]
    if args.list:
        from moghs.control.config import physics_steps_per_evaluation
        for name, o in GRID:
            cfg = planner(o)
            h = cfg.horizon_for(16)
            print(f"{name:22s} {physics_steps_per_evaluation(cfg, h):>10,} steps (flat, H {h})  {o}")
        return
    tasks = TASKS
    if args.tasks:
        tasks = tuple(args.tasks.split(","))
        unknown = set(tasks) - set(TASKS)
        if unknown:
            sys.exit(f"unknown workload tasks: {', '.join(sorted(unknown))}; the workload has "
                     f"{', '.join(TASKS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    check_configs(out, grid)
    path = out / "evaluations.csv"
    rows = read_rows(path)
    done = {(r["config"], r["design"], r["task"], int(r["seed"])) for r in rows}
    new_file = not path.exists()
    ctx = multiprocessing.get_context("spawn")
    with path.open("a", newline="") as f, cf.ProcessPoolExecutor(args.workers, mp_context=ctx) as pool:
        w = csv.DictWriter(f, FIELDS)
        if new_file:
            w.writeheader()
        from tqdm import tqdm
        for name, overrides in grid:
            jobs = [(name, overrides, d, t, s) for d, t, s in workload()
                    if t in tasks and (name, d, t, s) not in done]
            if jobs:
                for fut in tqdm(cf.as_completed([pool.submit(_evaluate, j) for j in jobs]),
                                total=len(jobs), desc=name, unit="eval"):
                    row = fut.result()
                    row["world_version"] = WORLD_VERSION
                    w.writerow(row)
                    f.flush()
                    rows.append({k: str(v) for k, v in row.items()})
            compared = compared_tasks(rows)
            points = summarise(rows, GRID, compared)
            write_tables(out, points, GRID, compared)
            plot(out, points, compared)
    for p in summarise(rows, GRID, compared_tasks(rows)):
        print(f"{p.name:24s} reward {p.mean_reward:7.3f}  steps {p.steps:12,.0f}  "
              f"{p.seconds:6.2f} s/eval  {'*' if p.non_dominated else ' '}"
              f"{'' if p.complete else f' (partial: {p.evaluations} evaluations)'}")


if __name__ == "__main__":
    main()
