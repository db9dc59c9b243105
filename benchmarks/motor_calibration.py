"""Motor stiffness against the original controller's rewards, and its cost in physics speed.

World version 2 chose the joint motors' stiffness factor c = 1/(1 - kd) (moghs.sim.motors),
which takes Bullet's unloaded servo step exactly; version 1 had c = 30. This plans the README
designs on `flat` with the `paper` planner for each c given, seeds 0-2, and prints the
rewards (the original RoboGrammar scores the Flat design 5.7125 / 5.8942 / 5.7503), then
the physics steps per second of the `fast` planner on two designs for c = 30 and the
default, alternating in one process so that both see the same machine.

    python benchmarks/motor_calibration.py [--stiffness 30,2] [--designs Flat] [--seeds 0,1,2]
                                           [--threads N] [--no-rewards] [--no-speed]

`--stiffness` takes numbers or `matched` (the default, c = 1/(1 - kd)). A `paper`
evaluation is 2.2 M physics steps: 15-40 s on 2 cores.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

try:
    import moghs  # noqa: F401
except ImportError:  # running from a checkout without PYTHONPATH=src
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from moghs.control import planner_preset  # noqa: E402
from moghs.control.planner import plan_episode  # noqa: E402
from moghs.grammar import load_grammar  # noqa: E402
from moghs.grammar.examples import README_DESIGNS  # noqa: E402
from moghs.robot import build_normalized_robot, presimulate  # noqa: E402
from moghs.sim.world import build_world  # noqa: E402
from moghs.tasks import get_task  # noqa: E402

ORIGINAL_FLAT = (5.7125, 5.8942, 5.7503)  # the original's Flat design on flat, seeds 0-2


def stiffness(text: str) -> float | None:
    return None if text == "matched" else float(text)


def evaluate(robot, pre, c, preset: str, seed: int, threads: int):
    task = get_task("flat")
    world = build_world(robot, "flat", dataclasses.replace(task.motors(), stiffness=c), presim=pre)
    cfg = planner_preset(preset)
    start = time.perf_counter()
    ep = plan_episode(world, task.reward_fn(world), cfg, cfg.horizon_for(task.config.horizon),
                      seed=seed, threads=threads)
    return ep, time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stiffness", default="30,matched")
    ap.add_argument("--designs", default=",".join(README_DESIGNS))
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--no-rewards", action="store_true")
    ap.add_argument("--no-speed", action="store_true")
    args = ap.parse_args()
    values = [stiffness(v) for v in args.stiffness.split(",")]
    seeds = [int(s) for s in args.seeds.split(",")]
    grammar = load_grammar()

    def design(name):
        robot = build_normalized_robot(grammar.derive(README_DESIGNS[name]))
        return robot, presimulate(robot)

    from moghs.machine import describe as describe_machine
    print(f"machine: {describe_machine()}")
    if not args.no_rewards:
        print(f"paper planner on flat; the original's Flat design: {ORIGINAL_FLAT}")
        for c in values:
            for name in args.designs.split(","):
                robot, pre = design(name)
                rewards = [evaluate(robot, pre, c, "paper", s, args.threads)[0].result for s in seeds]
                print(f"  c = {'1/(1-kd)' if c is None else c}: {name:10s} "
                      + " / ".join(f"{r:.4f}" for r in rewards)
                      + f"   mean {sum(rewards) / len(rewards):.4f}", flush=True)
    if not args.no_speed:
        print("physics steps per second, fast planner, c = 30 against the default:")
        for name in ("Flat", "Ridged"):
            robot, pre = design(name)
            rates = {30.0: [], None: []}
            for seed in (0, 1):
                for c in rates:
                    ep, seconds = evaluate(robot, pre, c, "fast", seed, args.threads)
                    rates[c].append(ep.physics_steps / seconds)
            v1, v2 = (sum(rates[c]) / len(rates[c]) for c in (30.0, None))
            print(f"  {name:10s} c = 30: {v1:8.0f}   default: {v2:8.0f}   ratio {v2 / v1:.2f}")


if __name__ == "__main__":
    main()
