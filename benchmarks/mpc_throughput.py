"""How close the planner runs to the speed of the physics itself, per preset.

For each preset (all of them unless --preset names some), in one process:
  (a) a full evaluation of the README Flat design on `flat`, timed end to end;
  (b) raw `mujoco.rollout` of the same compiled model, same thread count, with
      the same batch shapes and the same total number of physics steps (the
      first update, then one batch per plan update, and the main simulation's
      control steps), and controls of the same scale as the planner's samples,
      each batch starting from the state the planner started that update from
      (the evaluation's own episode, replayed): a walking robot's states have
      more contacts, and so cost more per step, than its spawn pose.
Prints both throughputs (physics steps per second of wall time), their ratio
(target >= 0.9: the planner's own work is small next to the physics), the
seconds per evaluation, and how far the evaluated episode carried the robot's root
forward (+x, the direction the flat reward pays for; issue 12's `quick` target is
1.5 m).

    python benchmarks/mpc_throughput.py [--preset paper,fast,quick] [--threads N] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np
from mujoco import rollout

from moghs.control import planner_preset
from moghs.control.config import PRESETS
from moghs.control.mppi import default_threads
from moghs.control.planner import planning_model
from moghs.control.simulation import MainSimulation
from moghs.grammar import load_grammar
from moghs.grammar.examples import README_DESIGNS
from moghs.robot import build_normalized_robot, presimulate
from moghs.sim.world import WORLD_VERSION
from moghs.tasks import get_task



def episode_starts(world, reward_fn, inputs, interval: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(state, solver warm start) before each control step of the evaluated episode."""
    main = MainSimulation(world, reward_fn, interval)
    starts = [(main.state.copy(), main.data.qacc_warmstart.copy())]
    for u in inputs:
        main.step(u)
        starts.append((main.state.copy(), main.data.qacc_warmstart.copy()))
    return starts


def raw_rollouts(world, threads: int, cfg, horizon: int, seed: int,
                 starts: list[tuple[np.ndarray, np.ndarray]]) -> tuple[int, float]:
    """The planner's batch shapes with plain rollouts and no planner logic: its rollouts on
    its own planning model (``plan_timestep``), the main simulation's on the world's, each
    from the episode's state at that control step (``starts``)."""
    model = world.model
    plan_model = planning_model(model, cfg.plan_timestep)
    substeps = cfg.plan_substeps
    rng = np.random.default_rng(seed)
    steps = horizon * substeps
    last = len(starts) - 1  # an episode that ended early: its last state stands for the rest
    shapes = [(plan_model, cfg.first_samples, steps, substeps, 0)]
    for j in range(cfg.episode_len):
        if j % cfg.replan == 0:
            shapes.append((plan_model, cfg.samples, steps, substeps, min(j, last)))
        shapes.append((model, 1, cfg.interval, cfg.interval, min(j, last)))
    controls = {(n, s): np.repeat(rng.normal(0.0, 0.15, (n, s // k, model.nu)), k, axis=1)
                for _, n, s, k, _ in shapes}
    datas = {id(m): [mujoco.MjData(m) for _ in range(threads)] for m in (model, plan_model)}
    total = 0
    with rollout.Rollout(nthread=threads) as runner:
        start = time.perf_counter()
        for m, n, s, _, j in shapes:
            state, warm = starts[j]
            runner.rollout(m, datas[id(m)], state[None], controls[(n, s)],
                           initial_warmstart=warm[None])
            total += n * s
        seconds = time.perf_counter() - start
    return total, seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default=None, help="comma-separated presets (default: all)")
    ap.add_argument("--threads", type=int, default=0, help="default: all cores")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    threads = default_threads(args.threads)
    names = args.preset.split(",") if args.preset else list(PRESETS)
    robot = build_normalized_robot(load_grammar().derive(README_DESIGNS["Flat"]))
    pre = presimulate(robot)
    task = get_task("flat")
    from moghs.machine import describe as describe_machine
    print(f"machine: {describe_machine()}; "
          f"threads used: {threads}; mujoco {mujoco.__version__}; world version {WORLD_VERSION}")
    print(f"design: README Flat ({len(robot.links)} links, {robot.dof} DOF) on flat, seed {args.seed}")
    for name in names:
        cfg = planner_preset(name)
        horizon = cfg.horizon_for(task.config.horizon)
        start = time.perf_counter()
        result = task.evaluate(robot, pre, args.seed, cfg, threads)
        full_seconds = time.perf_counter() - start
        world = task.build_world(robot, pre)
        starts = episode_starts(world, task.reward_fn(world), result.inputs, cfg.interval)
        raw_steps, raw_seconds = raw_rollouts(world, threads, cfg, horizon, args.seed, starts)
        full_rate = result.physics_steps / full_seconds
        raw_rate = raw_steps / raw_seconds
        ends = world.root_qpos(np.stack([starts[0][0], starts[-1][0]]))[:, 0]
        print(f"[{name}] horizon {horizon}, reward {result.reward:.4f}, "
              f"{full_seconds:.2f} s per evaluation, walked {ends[1] - ends[0]:.2f} m forward")
        print(f"  (a) full evaluation : {result.physics_steps:>9} steps in {full_seconds:7.2f} s = "
              f"{full_rate:10.0f} steps/s")
        print(f"  (b) raw rollout     : {raw_steps:>9} steps in {raw_seconds:7.2f} s = "
              f"{raw_rate:10.0f} steps/s")
        print(f"  ratio (a)/(b)       : {full_rate / raw_rate:.3f}   (target >= 0.9)")


if __name__ == "__main__":
    main()
