"""Acceptance with the full ``paper`` planner (spec evaluation.md §6, §8; README Flat design).

Slow (about 20 s per planned task on 2 cores): marked ``slow``, excluded by default; run with
``pytest -m slow tests/tasks/test_acceptance_slow.py``.

- the README Flat design, seed 0, on flat: reward > 4.5, and replaying the returned inputs
  takes the root at least 1.5 m forward (+x) from its spawn; the replay repeats the reward;
- low power (τ_max × 0.2) scores less than flat for the same design and seed;
- the single link ``0, 7, 6, 3`` scores 4.0 ± 0.05.
"""

from __future__ import annotations

import numpy as np
import pytest

from moghs.control import planner_preset
from moghs.control.mppi import MainSimulation
from moghs.grammar import load_grammar
from moghs.grammar.examples import README_DESIGNS
from moghs.robot import build_normalized_robot, presimulate
from moghs.tasks import get_task

pytestmark = pytest.mark.slow

FLAT_DESIGN = README_DESIGNS["Flat"]
SINGLE_LINK = [0, 7, 6, 3]
PAPER = planner_preset("paper")


@pytest.fixture(scope="module")
def flat_design():
    robot = build_normalized_robot(load_grammar().derive(FLAT_DESIGN))
    return robot, presimulate(robot)


@pytest.fixture(scope="module")
def flat_result(flat_design):
    robot, pre = flat_design
    return get_task("flat").evaluate(robot, pre, seed=0, planner=PAPER)


@pytest.fixture(scope="module")
def lowpower_result(flat_design):
    robot, pre = flat_design
    return get_task("lowpower").evaluate(robot, pre, seed=0, planner=PAPER)


def test_flat_design_runs_forward(flat_design, flat_result):
    robot, pre = flat_design
    print(f"\nflat: reward {flat_result.reward}, {flat_result.seconds:.1f} s, "
          f"{flat_result.physics_steps} physics steps")
    assert flat_result.valid, flat_result.reason
    assert flat_result.physics_steps == 2_230_272
    assert flat_result.inputs.shape == (128, robot.dof)
    assert flat_result.reward > 4.5

    assert replay_advance(robot, pre, flat_result, PAPER) >= 1.5


def replay_advance(robot, pre, result, planner) -> float:
    """How far (m, +x) the root goes when the planned inputs are replayed on ``flat``; the
    replay must repeat the reward exactly."""
    task = get_task("flat")
    world = task.build_world(robot, pre)
    main = MainSimulation(world, task.reward_fn(world), planner.interval)
    start_x = float(world.root_qpos(main.state)[0])
    rewards = []
    for u in result.inputs:
        r, reason = main.step(u)
        assert reason is None
        rewards.append(r)
    end_x = float(world.root_qpos(main.state)[0])
    print(f"root x: {start_x:.3f} -> {end_x:.3f} (advance {end_x - start_x:.3f} m)")
    assert start_x == pytest.approx(pre.spawn[0])
    assert float(np.mean(np.concatenate(rewards))) == result.reward  # replay is exact
    return end_x - start_x


def test_lowpower_scores_less_than_flat(flat_result, lowpower_result):
    print(f"\nlowpower: reward {lowpower_result.reward} (flat {flat_result.reward}), "
          f"{lowpower_result.seconds:.1f} s")
    assert lowpower_result.valid, lowpower_result.reason
    assert lowpower_result.reward < flat_result.reward


def test_single_link_scores_four():
    robot = build_normalized_robot(load_grammar().derive(SINGLE_LINK))
    result = get_task("flat").evaluate(robot, presimulate(robot), seed=0, planner=PAPER)
    print(f"\nsingle link: reward {result.reward}")
    assert result.valid
    assert result.reward == pytest.approx(4.0, abs=0.05)
    assert result.physics_steps == 128 * 16  # zero DOF: nothing to plan
