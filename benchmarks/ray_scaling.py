"""How well a batched MOGHS search keeps a Ray cluster busy, and what a full search would cost.

(1) Scaling. For each N (default 4, 16, 64) a Ray instance with N logical CPUs is started
on this machine, and MOGHS runs with B = N designs per episode (``--batch N``) through the
Ray executor. Each evaluation is one Ray task that sleeps a fixed time (default 2 s,
using no CPU: a stand-in for a planner task on a node of its own) and returns the mock
evaluator's rewards; the design and learning phases are MOGHS's own, at the paper's
hyper-parameters (as in search_overhead.py), on this machine. After an untimed warm-up
(rounds of N one-second sleeps at once until a round takes at most 1.1 s, so that Ray
has started its N worker processes, then one episode), the next episodes are timed:

    wall time per evaluation = wall time / (episodes x N)
    ideal                    = sleep / N
    parallel efficiency      = ideal / wall time per evaluation

with the design, evaluation (sleep + Ray's overhead) and learning seconds per episode.
Targets: efficiency >= 0.8 at N = 16 and >= 0.6 at N = 64. Since an episode waits for its
whole batch and then learns once, efficiency = sleep / (design + evaluation + learning
seconds of an episode), whatever N: two more columns split it into the executor's part,
``eval eff.`` = sleep / evaluation seconds (how close the cluster's batch comes to one
sleep; ``(driver)`` is the part of it spent here computing the mock's rewards before
the tasks go out), and ``needs s`` = the evaluation time from which the search's own design and
learning seconds leave the target efficiency (for N without a target: 0.8).

(2) Projection, from measured timings only: one evaluation of the README Flat design on
`flat` with each planner preset (as benchmarks/mpc_throughput.py measures it), at
``--project-threads`` threads (default 1: a unit reserves one core), and the design and
learning seconds per episode measured in (1) at B = 64. A flat,design search of the
paper's 2000 evaluations on a 64-core cluster, as 2000 / B episodes of B = 64 / threads
designs (one planner task each, all at once; `design` is scored on the driver), takes

    ceil(2000 / B) x (evaluation seconds + design + learning seconds of one episode)

next to the paper's 20 h (2000 evaluations one after another on a 64-core machine).

The mock search of (1) is a few episodes old, and a young search designs fast. A long
batched search does not: its design phase grows with the design DAG and with B (B slots,
each under its own preference, visit more states than the bounded graph and feature
caches hold). So a second table per run (``--design-from RUN [RUN ...]``, default the
three B = 32 runs of ``results/batch-quality-lr/b32``, which learn at the default lr x B,
where they exist; the fixed-rate runs of ``results/batch-quality/b32`` designed 10-20 times
longer) takes the design seconds per slot and the learning seconds per episode that a real
batched run recorded (medians over its episodes; design-height, the same MOGHS, one core
each with another search on the other core), and projects with B such design slots per
episode.

A third table (``--forked-from RUN``, a batched MOGHS run with a checkpoint: an unfinished
one) projects the same long search with its design phase forked on the driver's 64 cores
(MOGHS ``design_workers``): benchmarks/design_workers.py restores RUN, designs its next
episode's 64 slots (``--forked-passes`` times, default 2; the last, whose caches are warm,
is used) forked one at a time, each timed in its child, and a 64-core driver then takes the
longest slot plus everything the pass spent outside the slots' work (forks, results, the
merge in slot order, further rounds), counted as serial. Learning is the run's recorded
median, as in the second table. This takes minutes: 64 late slots one after another.

    python benchmarks/ray_scaling.py [--cpus 4,16,64] [--sleep 2] [--episodes 3]
                                     [--presets paper,fast,quick,tiny] [--no-projection]
                                     [--design-from RUN ...] [--design-workers W]
                                     [--overlap-learning] [--design-ahead]
                                     [--forked-from RUN]

``--design-workers W`` runs (1) with MOGHS's forked slots (``design_workers = W``; see
benchmarks/design_workers.py for what they save in a long search), ``--overlap-learning``
with each episode's learning beside the next episode (``overlap_learning``): then an
episode takes about design + max(evaluation, learning) instead of the sum, and the
``learn s`` column is what the driver still waits for; ``--design-ahead`` with each
episode's batch designed while the one before evaluates (``design_ahead``): the ``design
s`` column is then what the driver still waits for, and the thread's own seconds follow
the row. The second table's ``ahead`` columns project the same long search designed
ahead: an episode is the longer of the evaluation (+ Ray's part) and the B slots' design,
then the learning, since the driver designs on a core of its own while Ray evaluates.

A quick check: ``--cpus 4 --episodes 2 --presets tiny``. N = 64 starts 64 worker
processes; on a small machine run it for a few episodes only.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads (see search_overhead)
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")

import argparse  # noqa: E402
import logging  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

try:
    import moghs  # noqa: F401
except ImportError:  # running from a checkout without PYTHONPATH=src
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from moghs.search import MemoryRecorder, SearchSettings, build, run_search  # noqa: E402
from moghs.search.evaluator import EvalOutcome, Evaluator, MockEvaluator  # noqa: E402
from moghs.search.executors import RayExecutor, gather, import_ray, unit_key  # noqa: E402

PAPER = dict(num_samples=16, depth=40, opt_iter=25, batch_size=32, num_weights=10, lr=1e-4,
             eps_start=1.0, eps_end=0.1, eps_decay=0.3, eps_sample_start=1.0,
             eps_sample_end=0.1, eps_sample_decay=0.3, max_nodes=80)
PAPER_EPISODES = 2000
PAPER_HOURS = 20.0  # the paper's flat-design search on a 64-core machine
TARGETS = {16: 0.8, 64: 0.6}
# the B = 32 runs at the default linear rate (the fixed-rate ones: results/batch-quality/b32)
REAL_RUNS = [Path(f"results/batch-quality-lr/b32/runs/moghs-s{s}") for s in range(3)]


def recorded_phases(run: Path) -> tuple[float, float, int, int]:
    """(design seconds per slot, learning seconds per episode, B, episodes): the medians
    over every episode a run recorded, what a long batched search spends on its driver
    (medians, since a shared machine stalls now and then: one episode of the B = 32 run
    took 1,643 s of design where its neighbours took 240-330 s)."""
    from moghs.experiments.store import RunStore
    store = RunStore.open(run, readonly=True)  # RunError where it holds no run
    try:
        batch = int(store.settings.get("batch", 1))
        timings = [t for _, _, t in store.episode_infos()]
    finally:
        store.close()
    if not timings:
        raise SystemExit(f"{run}: no episodes recorded yet")
    # a run that designed ahead (design_ahead) recorded the thread's seconds apart from the
    # driver's wait: the work is the thread's
    return (statistics.median(t.get("design_ahead", t["design"]) for t in timings) / batch,
            statistics.median(t["learn"] for t in timings), batch, len(timings))


def sleep_unit(seconds: float, rewards: list) -> list:
    """The Ray task of one evaluation: wait, using no CPU, and hand the rewards back.
    Defined in this script (Ray ships it by value), so workers import nothing of moghs."""
    time.sleep(seconds)
    return rewards


class SleepingEvaluator(Evaluator):
    """The mock evaluator's rewards (computed here, microseconds), each evaluation a Ray task
    that takes ``sleep`` seconds, keyed (run, episode, slot) like every unit."""

    def __init__(self, objectives, executor, sleep: float, run: str):
        self.objectives = tuple(objectives)
        self.mock = MockEvaluator(objectives)
        self.executor, self.sleep, self.run = executor, sleep, run
        self.calls = 0
        self.driver_seconds: list[float] = []  # per batch: the mock rewards, computed here

    def evaluate(self, request):
        return self.evaluate_many([request])[0]

    def evaluate_many(self, requests, on_outcome=None, ids=None):
        self.calls += 1
        ids = ids or [(10 ** 6 + self.calls, i) for i in range(len(requests))]
        start = time.perf_counter()
        args = [(self.sleep, self.mock.evaluate(r).rewards) for r in requests]
        self.driver_seconds.append(time.perf_counter() - start)

        def done(i, rewards):
            if on_outcome is not None:
                on_outcome(i, self._outcome(rewards, start))

        got = gather(self.executor, [unit_key(self.run, e, s) for e, s in ids], sleep_unit,
                     args, done)
        return [self._outcome(r, start) for r in got]

    def _outcome(self, rewards, start):
        return EvalOutcome(list(rewards), [None] * len(rewards), time.perf_counter() - start)

    def close(self):
        pass


def warm_up(executor, n: int, sleep: float = 1.0, slack: float = 0.1, rounds: int = 20) -> int:
    """Rounds of N sleeps at once until one takes at most ``slack`` more than a sleep.

    Ray starts worker processes a few at a time (its startup concurrency is the core
    count), and a worker that is still starting makes its task wait: on 2 cores with
    N = 64 the first rounds take 2.3-2.5 sleeps. Timing before all N run would charge
    that one-off start to the search. Returns the rounds it took (at most ``rounds``).
    """
    for round_ in range(rounds):
        start = time.perf_counter()
        gather(executor, [unit_key("warm-up", round_, i) for i in range(n)], sleep_unit,
               [(sleep, [])] * n)
        if time.perf_counter() - start <= sleep + slack:
            return round_ + 1
    return rounds


def scaling(n: int, sleep: float, episodes: int, seed: int, design_workers: int = 0,
            overlap: bool = False, ahead: bool = False) -> dict:
    ray = import_ray()
    ray.init(num_cpus=n, include_dashboard=False, logging_level=logging.WARNING,
             log_to_driver=False)
    executor = RayExecutor("auto")
    try:
        warm_rounds = warm_up(executor, n)
        settings = SearchSettings(algo="moghs", tasks=["mock_a", "mock_b"], episodes=PAPER_EPISODES,
                                  seed=seed, evaluator="mock", batch=n,
                                  algo_overrides=dict(PAPER, design_workers=design_workers,
                                                      overlap_learning=overlap,
                                                      design_ahead=ahead))
        algo, _ = build(settings)
        evaluator = SleepingEvaluator(settings.tasks, executor, sleep, f"scaling-{n}")
        recorder = MemoryRecorder()
        ends = []  # when each episode ended; the first is the warm-up (Ray starts N workers)
        run_search(algo, evaluator, recorder, stop_after=1 + episodes,
                   on_progress=lambda _p: ends.append(time.perf_counter()))
        wall = ends[-1] - ends[0]
    finally:
        executor.close()
        ray.shutdown()
    timed = [recorder.timings[e] for e in sorted(recorder.timings)[1:]]
    driver = statistics.median(evaluator.driver_seconds[1:])
    evals = episodes * n
    per_eval = wall / evals
    return dict(n=n, wall=wall, per_eval=per_eval, ideal=sleep / n,
                efficiency=(sleep / n) / per_eval,
                design=statistics.median(t["design"] for t in timed),
                design_ahead=statistics.median(t.get("design_ahead", 0.0) for t in timed),
                evaluate=statistics.median(t["evaluate"] for t in timed),
                learn=statistics.median(t["learn"] for t in timed), driver=driver,
                warm_rounds=warm_rounds)


def measure_presets(presets: list[str], threads: int, seed: int) -> dict[str, tuple[float, int]]:
    """(seconds, physics steps) of one evaluation of the README Flat design on flat."""
    from moghs.control import planner_preset
    from moghs.grammar import load_grammar
    from moghs.grammar.examples import README_DESIGNS
    from moghs.robot import build_normalized_robot, presimulate
    from moghs.tasks import get_task
    robot = build_normalized_robot(load_grammar().derive(README_DESIGNS["Flat"]))
    pre = presimulate(robot)
    task = get_task("flat")
    out = {}
    for name in presets:
        cfg = planner_preset(name)
        start = time.perf_counter()
        result = task.evaluate(robot, pre, seed, cfg, threads)
        out[name] = (time.perf_counter() - start, result.physics_steps)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cpus", default="4,16,64", help="logical CPUs N of each Ray instance; B = N")
    p.add_argument("--sleep", type=float, default=2.0, help="seconds per evaluation (default 2)")
    p.add_argument("--episodes", type=int, default=3, help="timed episodes per N (default 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--presets", default=None, help="presets to project (default: all)")
    p.add_argument("--project-threads", type=int, default=1,
                   help="planner threads of one evaluation in the projection (default 1)")
    p.add_argument("--design-workers", type=int, default=0,
                   help="MOGHS design_workers: 0 designs the slots one after another (default), "
                        "W >= 1 in W forked processes")
    p.add_argument("--overlap-learning", action="store_true",
                   help="MOGHS overlap_learning: each episode learns while the next designs "
                        "and evaluates")
    p.add_argument("--design-ahead", action="store_true",
                   help="MOGHS design_ahead: each episode's batch is designed while the one "
                        "before evaluates")
    p.add_argument("--no-projection", action="store_true")
    p.add_argument("--design-from", type=Path, nargs="+", default=REAL_RUNS,
                   help="batched runs whose recorded design and learning seconds give the "
                        "second projection, one table each (default: the three B = 32 runs "
                        "of results/batch-quality-lr/b32, where they exist)")
    p.add_argument("--forked-from", type=Path, default=None,
                   help="a batched moghs run with a checkpoint: a third projection with its next "
                        "episode's 64 slots forked on the driver's 64 cores (minutes)")
    p.add_argument("--forked-passes", type=int, default=2,
                   help="design phases timed for --forked-from; the last is used (default 2)")
    args = p.parse_args(argv)
    if args.forked_passes < 1:
        p.error("--forked-passes must be at least 1")
    from moghs.control.config import PRESETS
    ray = import_ray()
    cpus = [int(c) for c in args.cpus.split(",") if c]
    from moghs.machine import describe as describe_machine
    print(f"machine: {describe_machine()}; "
          f"ray {ray.__version__}; MOGHS at the paper's hyper-parameters, design_workers "
          f"{args.design_workers}, overlap_learning {args.overlap_learning}, design_ahead "
          f"{args.design_ahead}; sleep {args.sleep} s "
          f"per evaluation; {args.episodes} timed episodes after 1 warm-up")
    print(f"{'N=B':>5} {'wall s':>8} {'s/eval':>8} {'ideal':>8} {'effic.':>7} {'target':>9} "
          f"{'design s':>9} {'evaluate s':>11} {'(driver)':>9} {'learn s':>8} {'eval eff.':>9} "
          f"{'needs s':>8}   (seconds per episode: medians)")
    rows = []
    for n in cpus:
        r = scaling(n, args.sleep, args.episodes, args.seed, args.design_workers,
                    args.overlap_learning, args.design_ahead)
        rows.append(r)
        target = TARGETS.get(n)
        mark = "" if target is None else f">={target}" + (" ok" if r["efficiency"] >= target
                                                          else " MISS")
        goal = target or 0.8
        needs = (r["design"] + r["learn"]) * goal / (1 - goal)
        print(f"{n:>5} {r['wall']:>8.2f} {r['per_eval']:>8.4f} {r['ideal']:>8.4f} "
              f"{r['efficiency']:>7.3f} {mark:>9} {r['design']:>9.3f} {r['evaluate']:>11.3f} "
              f"{r['driver']:>9.3f} {r['learn']:>8.3f} {args.sleep / r['evaluate']:>9.3f} "
              f"{needs:>8.1f}   (warm-up: {r['warm_rounds']} rounds"
              + (f"; designed ahead {r['design_ahead']:.3f} s" if args.design_ahead else "")
              + ")",
              flush=True)
    if args.no_projection:
        return 0
    big = max(rows, key=lambda r: r["n"]) if rows else None
    names = args.presets.split(",") if args.presets else list(PRESETS)
    timings = measure_presets(names, args.project_threads, args.seed)
    cores, threads = 64, args.project_threads
    b = cores // threads
    ray_part = max(0.0, big["evaluate"] - args.sleep) if big else 0.0
    search = (big["design"] + big["learn"]) if big else 0.0
    print()
    print(f"projection: flat,design on a {cores}-core cluster, B = {b} designs per episode "
          f"({threads} planner thread each; design is scored on the driver). Per episode: "
          f"one evaluation (measured here, {threads} thread(s)) + Ray's part {ray_part:.2f} s "
          f"+ design and learning {search:.2f} s (both measured above at B = "
          f"{big['n'] if big else 0}, on this machine)")
    episodes = -(-PAPER_EPISODES // b)
    print(f"{'preset':>8} {'steps':>10} {'eval s':>8} {'episode s':>10} "
          f"{f'{PAPER_EPISODES} evals':>12} {f'{PAPER_EPISODES} episodes':>14} {'paper':>6}")
    for name, (seconds, steps) in timings.items():
        episode = seconds + ray_part + search
        print(f"{name:>8} {steps:>10} {seconds:>8.2f} {episode:>10.2f} "
              f"{episodes * episode / 3600:>10.3f} h {PAPER_EPISODES * episode / 3600:>12.2f} h "
              f"{PAPER_HOURS:>5.0f} h")
    print(f"({PAPER_EPISODES} evals: the paper's budget, {episodes} episodes of {b}; "
          f"{PAPER_EPISODES} episodes: {PAPER_EPISODES * b} evaluations)")
    from moghs.experiments.store import RunError
    learn = None
    for run in args.design_from:
        try:
            slot, learn, run_b, run_episodes = recorded_phases(run)
        except RunError as exc:
            print(f"(no second projection from {run}: {exc})")
            continue
        second_projection(run, timings, b, episodes, ray_part, slot, learn, run_b, run_episodes)
    if args.forked_from is not None:
        if learn is None:
            raise SystemExit("--forked-from takes its learning seconds from a --design-from run")
        forked_projection(args, timings, cores, b, episodes, ray_part, learn)
    return 0


def forked_design(run: Path, slots: int, passes: int, cores: int) -> tuple[dict, list[dict]]:
    """benchmarks/design_workers.py's measurement of ``run``'s next design phase, forked
    one slot at a time, and its projection onto ``cores`` cores, per pass."""
    import json
    import subprocess
    here = Path(__file__).resolve().parent
    out = subprocess.run([sys.executable, str(here / "design_workers.py"), str(run), "--workers",
                          "1", "--passes", str(passes), "--slots", str(slots), "--child"],
                         capture_output=True, text=True)
    if out.returncode != 0:  # the child's own last line says why
        raise SystemExit((out.stderr.strip().splitlines() or ["design_workers.py failed"])[-1])
    r = json.loads(out.stdout.strip().splitlines()[-1])
    sys.path.insert(0, str(here))
    from design_workers import project
    return r, project(r, cores)


def forked_projection(args, timings, cores, b, episodes, ray_part, learn) -> None:
    r, passes = forked_design(args.forked_from, b, args.forked_passes, cores)
    q = passes[-1]
    print()
    print(f"projection with forked design on the driver's {cores} cores: {args.forked_from} "
          f"restored at episode {r['episode']} ({r['states']} DAG states); its next {b} slots "
          f"forked one at a time took " + ", ".join(f"{p['work']:.0f} s" for p in passes)
          + f" of slot work per pass (longest slot {q['longest']:.1f} s) and {q['outside']:.1f} s "
          f"outside them; on {cores} cores the last pass is {q['projected']:.1f} s; per "
          f"episode: one evaluation + Ray's part {ray_part:.2f} s + design {q['projected']:.1f} s "
          f"+ learning {learn:.2f} s (recorded)")
    driver_table(timings, episodes, ray_part, q["projected"] + learn)


def second_projection(run, timings, b, episodes, ray_part, slot, learn, run_b,
                      run_episodes) -> None:
    design = slot * b
    print()
    print(f"projection with a long search's driver: {run} (B = {run_b}, "
          f"{run_episodes} episodes) recorded (medians) {slot:.2f} s of design per "
          f"slot and {learn:.2f} s of learning per episode; per episode: one evaluation + Ray's part "
          f"{ray_part:.2f} s + {b} design slots {design:.1f} s + learning {learn:.2f} s; "
          f"designed ahead (design_ahead): the longer of the evaluation + Ray's part and the "
          f"design, + learning")
    driver_table(timings, episodes, ray_part, design + learn, design, learn)


def driver_table(timings, episodes, ray_part, driver, design=None, learn=None) -> None:
    """Per preset: an episode is one evaluation + Ray's part + the driver's seconds; with
    ``design`` and ``learn`` also designed ahead (MOGHS ``design_ahead``: the next batch's
    design phase beside this one's evaluation, on a driver core of its own)."""
    ahead = design is not None
    print(f"{'preset':>8} {'eval s':>8} {'episode s':>10} {f'{PAPER_EPISODES} evals':>12} "
          f"{'driver share':>13}" + (f" {'ahead s':>8} {'ahead':>9}" if ahead else "")
          + f" {'paper':>6}")
    for name, (seconds, _) in timings.items():
        episode = seconds + ray_part + driver
        row = (f"{name:>8} {seconds:>8.2f} {episode:>10.2f} {episodes * episode / 3600:>10.3f} h "
               f"{driver / episode:>12.1%}")
        if ahead:
            overlapped = max(seconds + ray_part, design) + learn
            row += f" {overlapped:>8.2f} {episodes * overlapped / 3600:>7.3f} h"
        print(row + f" {PAPER_HOURS:>5.0f} h")


if __name__ == "__main__":
    raise SystemExit(main())
