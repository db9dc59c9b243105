"""How close the MPPI planner runs to the speed of the physics itself.

In one process and one run:
  (a) a full evaluation of the README Flat design on `flat` (planner preset
      `paper` unless --preset says otherwise), timed end to end;
  (b) raw `mujoco.rollout` of the same compiled model, same thread count, with
      the same batch shapes and the same total number of physics steps, and
      controls of the same scale as the planner's samples.
Prints both throughputs (physics steps per second of wall time) and their ratio.

    python benchmarks/mpc_throughput.py [--preset paper] [--threads N] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import time

import mujoco
import numpy as np
from mujoco import rollout

from moghs.control import planner_preset
from moghs.control.mppi import default_threads
from moghs.grammar import load_grammar, parse_rule_sequence
from moghs.robot import build_normalized_robot, presimulate
from moghs.tasks import get_task

FLAT_DESIGN = ("0, 12, 7, 1, 12, 3, 10, 1, 3, 1, 12, 12, 1, 3, 10, 2, 16, 8, 1, 3, 12, 4, 1, 3, "
               "2, 12, 18, 9, 18, 8, 5, 5, 1, 12, 6, 3")


def raw_rollouts(world, threads: int, cfg, horizon: int, seed: int) -> tuple[int, float]:
    """The planner's batch shapes with plain rollouts and no planner logic."""
    model = world.model
    data0 = world.initial_data()
    state = world.get_state(data0)
    rng = np.random.default_rng(seed)
    steps = horizon * cfg.interval
    shapes = [(cfg.first_samples, steps)] + [(cfg.samples, steps), (1, cfg.interval)] * cfg.episode_len
    controls = {(n, s): np.repeat(rng.normal(0.0, 0.15, (n, s // cfg.interval, model.nu)), cfg.interval, axis=1)
                for n, s in set(shapes)}
    datas = [mujoco.MjData(model) for _ in range(threads)]
    total = 0
    with rollout.Rollout(nthread=threads) as runner:
        start = time.perf_counter()
        for n, s in shapes:
            runner.rollout(model, datas, state[None], controls[(n, s)],
                           initial_warmstart=data0.qacc_warmstart[None])
            total += n * s
        seconds = time.perf_counter() - start
    return total, seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--threads", type=int, default=0, help="default: all cores")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    threads = default_threads(args.threads)
    cfg = planner_preset(args.preset)
    robot = build_normalized_robot(load_grammar().derive(parse_rule_sequence(FLAT_DESIGN)))
    pre = presimulate(robot)
    task = get_task("flat")
    horizon = cfg.horizon or task.config.horizon

    start = time.perf_counter()
    result = task.evaluate(robot, pre, args.seed, cfg, threads)
    full_seconds = time.perf_counter() - start

    world = task.build_world(robot, pre)
    raw_steps, raw_seconds = raw_rollouts(world, threads, cfg, horizon, args.seed)

    full_rate = result.physics_steps / full_seconds
    raw_rate = raw_steps / raw_seconds
    print(f"machine: {os.cpu_count()} cores; threads used: {threads}; mujoco {mujoco.__version__}")
    print(f"design: README Flat ({len(robot.links)} links, {robot.dof} DOF); preset {args.preset}, "
          f"horizon {horizon}")
    print(f"(a) full evaluation : {result.physics_steps:>9} steps in {full_seconds:7.2f} s = "
          f"{full_rate:10.0f} steps/s   reward {result.reward}")
    print(f"(b) raw rollout     : {raw_steps:>9} steps in {raw_seconds:7.2f} s = {raw_rate:10.0f} steps/s")
    print(f"ratio (a)/(b)       : {full_rate / raw_rate:.3f}   (target >= 0.85; full evaluation "
          f"target < 20 s on 2 cores)")


if __name__ == "__main__":
    main()
